"""Exception hierarchy of afpsim: every error carries its facts as fields.

Every error a user can cause derives from :class:`AfpsimError` and builds its
one-line message from its fields, so a caller (the CLI, a batch, the
benchmark) reads the fields instead of parsing the text. The CLI turns
:class:`ConfigError` (and its subclasses) into exit code 2 and
:class:`InfeasiblePathError` into exit code 3.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any


def plain(value: Any) -> str:
    """A value as a user wrote it: ``5`` or ``0.25``, not ``np.float64(5.0)``; strings quoted."""
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if hasattr(value, "item") and getattr(value, "ndim", 1) == 0:
        value = value.item()
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(plain(v) for v in value) + "]"
    return str(value)


class AfpsimError(Exception):
    """Root of all afpsim errors."""


class ConfigError(AfpsimError):
    """Bad input: an unknown key, a value out of its range, an invalid shape.

    Attributes:
        key: The configuration key, option or file the error is about (e.g.
            ``course.alpha_deg``, ``--pose``); empty when not one key.
        value: The offending value (None when there is none, e.g. a missing key).
        allowed: The allowed values or range, as the message shows them.
        problem: What is wrong with the value (``is out of range``, ``must be a number``).

    Either give the fields (the message is built from them) or, for a fact
    that is not about one value, a ready message.
    """

    def __init__(
        self,
        message: str | None = None,
        *,
        key: str = "",
        value: Any = None,
        allowed: str = "",
        problem: str = "is out of range",
    ) -> None:
        self.key = key
        self.value = value
        self.allowed = allowed
        self.problem = problem
        if message is None:
            head = f"{key} = {plain(value)}" if value is not None else key
            message = f"{head} {problem}" + (f"; allowed: {allowed}" if allowed else "")
        super().__init__(message)


class MachineFileError(ConfigError):
    """The machine file is missing, malformed or inconsistent."""


class PlanFileError(ConfigError):
    """A plan file (``joint_trajectory.csv``) that cannot be simulated as given.

    Attributes:
        path: The file.
        line: The 1-based line of the first offending row (0 when not one row).
        (and the :class:`ConfigError` fields: ``key`` names the quantity.)
    """

    def __init__(
        self, path: str, message: str, *, line: int = 0, key: str = "", value: Any = None, allowed: str = ""
    ) -> None:
        self.path = path
        self.line = line
        where = f"{path}: line {line}" if line else path
        super().__init__(f"{where}: {message}", key=key, value=value, allowed=allowed)


class InfeasiblePathError(AfpsimError):
    """No joint trajectory satisfies the limits along the requested course.

    Attributes:
        what: What cannot be done (``no feasible route beyond``).
        interval_m: Arc-length interval ``(s_start, s_end)`` [m] where it fails,
            or None when the failure is not local.
        samples: The course samples ``(i_start, i_end)`` of that interval.
        blockers: The joints (or bodies) that block it, by name.
        cause: The reason in words (``the range of joint 'z' blocks it``).
        hint: What to change, or empty.
    """

    def __init__(
        self,
        what: str,
        *,
        interval_m: tuple[float, float] | None = None,
        samples: tuple[int, int] | None = None,
        blockers: Sequence[str] = (),
        cause: str = "",
        hint: str = "",
    ) -> None:
        self.what = what
        self.interval_m = interval_m
        self.samples = samples
        self.blockers = tuple(blockers)
        self.cause = cause
        self.hint = hint
        where = ""
        if interval_m is not None:
            where = f" s = {interval_m[0]:.3f}..{interval_m[1]:.3f} m"
            if samples is not None:
                where += f" (samples {samples[0]}..{samples[1]})"
        message = what + where + (f": {cause}" if cause else "") + (f" ({hint})" if hint else "")
        super().__init__(message)

    @property
    def summary(self) -> str:
        """The one-line message."""
        return str(self)


class InputPathError(ConfigError):
    """An input file cannot be read: an OS error, not a regular file, too large, or not UTF-8 text.

    Attributes:
        what: Which input (``--config``, ``machine file``, ``plan file``).
        path: The path as given.
        reason: Why it cannot be read.
        (and the :class:`ConfigError` fields: ``key`` is ``what``.)
    """

    def __init__(self, what: str, path: str, reason: str) -> None:
        self.what, self.path, self.reason = what, path, reason
        super().__init__(f"{what} {path}: cannot read ({reason})", key=what)


class OutputPathError(AfpsimError):
    """The output folder cannot be used: an OS error, a file in its place or above it, no write access.

    Attributes:
        path: The output folder as given.
        reason: Why it cannot be written.
    """

    def __init__(self, path: str, reason: str) -> None:
        self.path, self.reason = path, reason
        super().__init__(f"--out {path}: {reason}")


class InputFileError(ConfigError):
    """An input file that breaks the reading rules (:mod:`afpsim.reading`) or its own format.

    Attributes:
        what: Which input (``--config``, ``machine file``, ``plan file``, ``part_program.csv``).
        path: The file.
        reason: What is wrong, with the allowed values.
        line: The 1-based line (0: not one line).
        column: The 1-based column of a table cell (0: not one cell).
        column_name: The header's name of that column.
        (and the :class:`ConfigError` fields: ``key`` is ``what``.)
    """

    def __init__(
        self, what: str, path: str, reason: str, *, line: int = 0, column: int = 0, column_name: str = ""
    ) -> None:
        self.what, self.path, self.reason = what, path, reason
        self.line, self.column, self.column_name = line, column, column_name
        where = f"{what} {path}"
        if line:
            where += f": line {line}"
        if column:
            where += f", column {column}" + (f" ({column_name})" if column_name else "")
        super().__init__(f"{where}: {reason}", key=what)


class BudgetError(ConfigError):
    """A key whose estimated memory or time exceeds its budget, or the machine's memory; refused before any work.

    Attributes:
        key: The key that scales the work (``plan.psi_samples``, ``course.turns``).
        value: Its value.
        estimate: What it would need, in words (``about 12 GB and 340 s``).
        budget: The budget it exceeds, in words, naming the budget's keys.
        largest: The largest (or smallest, for a cell size) value allowed, as shown.
    """

    def __init__(self, key: str, value: Any, estimate: str, budget: str, largest: str) -> None:
        self.estimate, self.budget, self.largest = estimate, budget, largest
        super().__init__(key=key, value=value, problem=f"needs {estimate}, beyond {budget}", allowed=largest)
