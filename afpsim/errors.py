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


class InputPathError(ConfigError):
    """An input file cannot be read: an OS error, not a regular file, too large, or not UTF-8 text.

    Attributes:
        what: Which input (``--config``, ``machine file``, ``plan file``).
        path: The path as given.
        reason: Why it cannot be read.
    """

    def __init__(self, what: str, path: str, reason: str) -> None:
        self.what, self.path, self.reason = what, path, reason
        AfpsimError.__init__(self, f"{what} {path}: cannot read ({reason})")


class OutputPathError(AfpsimError):
    """The output folder cannot be used: an OS error, a file in its place or above it, no write access.

    Attributes:
        path: The output folder as given.
        reason: Why it cannot be written.
    """

    def __init__(self, path: str, reason: str) -> None:
        self.path, self.reason = path, reason
        AfpsimError.__init__(self, f"--out {path}: {reason}")


class PlanFileError(ConfigError):
    """A plan (joint trajectory) does not match the machine or the course it is to lay.

    Attributes:
        source: The file (or program) the plan came from.
        row: 1-based line of the file (the header is line 1), or ``None``.
        quantity: What is wrong, e.g. ``joint 'z'``, ``velocity of 'x' [m/s]``,
            ``distance from course pose 12 (s = 0.024 m) [mm]``.
        value: The offending value (plain float), or ``None``.
        allowed: The allowed values, in words.
    """

    def __init__(self, source: str, row: int | None, quantity: str, value: float | None, allowed: str) -> None:
        self.source, self.row, self.quantity, self.value, self.allowed = source, row, quantity, value, allowed
        where = f"plan file {source}: " + (f"line {row}, " if row is not None else "")
        shown = "" if value is None else f" = {value:.6g}"
        AfpsimError.__init__(self, f"{where}{quantity}{shown}; allowed: {allowed}")
