"""Outputs: figures, the rerun recording and NC programs (written and read back), from arrays and results."""
