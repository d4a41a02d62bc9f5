"""afpsim.app layer."""
