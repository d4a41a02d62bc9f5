"""Output layer: figures and files drawn from result objects (never recomputing them)."""
