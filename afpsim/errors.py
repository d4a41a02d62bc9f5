"""Exception hierarchy of afpsim.

Every error a user can cause derives from :class:`AfpsimError`; the CLI turns
:class:`ConfigError` into exit code 2 and :class:`InfeasiblePathError` /
:class:`UnreachableError` into exit code 3, each with a one-line message.
"""

from __future__ import annotations


class AfpsimError(Exception):
    """Root of all afpsim errors."""


class ConfigError(AfpsimError):
    """Bad input: an unknown key, a value out of its range, an invalid shape."""


class MachineFileError(ConfigError):
    """The machine file is missing, malformed or inconsistent."""


class UnreachableError(AfpsimError):
    """A requested tool pose cannot be reached by the cell."""


class InfeasiblePathError(AfpsimError):
    """No joint trajectory satisfies the limits along the requested course."""
