"""afpsim.sim layer."""
