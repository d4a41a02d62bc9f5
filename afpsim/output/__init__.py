"""Output files: recordings, figures, reports and NC programs (written and read back)."""
