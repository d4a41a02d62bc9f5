"""afpsim.planning layer."""
