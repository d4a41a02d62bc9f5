"""Simulation: the head program, feedforward and the MuJoCo placement simulation with its metrics."""
