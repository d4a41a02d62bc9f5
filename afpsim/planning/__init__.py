"""Planning: the closed-form self-motion manifold, route selection, timing, the planner and the mink baseline.

Imports only the core modules (``afpsim.config``, ``afpsim.machine``, ...) and ``afpsim.layup``.
"""
