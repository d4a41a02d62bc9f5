"""afpsim.output layer."""
