"""afpsim: automated fiber placement on a rotating S-inlet mandrel.

Plans tow courses on the RAE M2129 S-duct, resolves the 7-DOF cell's one
redundant degree of freedom through its parameterized self-motion manifold,
simulates the placement in MuJoCo and compares it with numerical IK (mink).
"""

from afpsim._version import __version__

__all__ = ["__version__"]
