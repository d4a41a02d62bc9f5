"""Applications: the command line, the run pipeline, the benchmark and batch executors.

The only layer that decides which files a command writes.
"""
