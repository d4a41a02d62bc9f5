"""Planning: the closed-form self-motion manifold and its topology, route selection, timing, the planner,
the mink baseline and the numerical self-motion trace.

Imports only the core modules (``afpsim.config``, ``afpsim.machine``, ...) and ``afpsim.layup``.
"""
