"""Outputs: figures and the rerun recording, pure functions of arrays and result objects."""
