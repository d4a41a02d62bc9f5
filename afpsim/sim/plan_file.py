"""Plan files: a ``joint_trajectory.csv`` read back as a joint trajectory the simulation can follow."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from afpsim.contracts import (
    TRAJECTORY_HEADER,
)
from afpsim.errors import ConfigError
from afpsim.files import read_text_file
from afpsim.machine import Machine

FloatArray = NDArray[np.float64]

MAX_PLAN_FILE_BYTES = 256_000_000
"""Largest plan file read [bytes]: about 2 million rows, over half an hour of lay-up at 1 kHz."""


class JointTrajectory(Protocol):
    """A time-parameterised joint plan (:class:`afpsim.planning.timing.Trajectory` or :class:`PlanFile`)."""

    @property
    def duration(self) -> float: ...

    @property
    def t_waypoints(self) -> FloatArray: ...

    def sample(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]: ...


@dataclass(frozen=True)
class PlanFile:
    """A ``joint_trajectory.csv`` read back: joint samples interpolated by a cubic spline in time.

    Attributes:
        t: Sample times, from 0 [s], ``(n,)``; they are also the waypoints
            (the recording's ``waypoint`` timeline counts rows).
        q: Joint vectors at the samples [rad or m], ``(n, 7)``.
        source: The file it was read from.
    """

    t: FloatArray
    q: FloatArray
    source: str = ""
    _spline: CubicSpline = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_spline", CubicSpline(self.t, self.q, axis=0, bc_type="not-a-knot"))

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    @property
    def t_waypoints(self) -> FloatArray:
        return self.t

    def sample(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Joint positions, velocities and accelerations at times t, each ``(K, 7)``."""
        tt = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        return self._spline(tt), self._spline(tt, 1), self._spline(tt, 2)


def read_plan_file(path: str | Path, machine: Machine) -> PlanFile:
    """Read a ``joint_trajectory.csv`` (header ``t,mandrel,x,...,wrist3``) and check it against the machine.

    The course is checked separately (:func:`afpsim.sim.verify.verify_trajectory`).

    Raises:
        ConfigError: one line naming the file and what is wrong with it (header,
            row, column, value and the allowed range): unreadable or not UTF-8,
            larger than :data:`MAX_PLAN_FILE_BYTES`, wrong columns, a
            non-number (:class:`afpsim.errors.PlanFileError` for the rest:
            a non-finite value, fewer than 4 rows, time not strictly
            increasing, a joint outside its range, a velocity or acceleration
            over the machine's limits).
    """
    from afpsim.sim.verify import check_trajectory_values

    p = Path(path)
    where = f"plan file {p}"
    lines = read_text_file(p, "plan file", MAX_PLAN_FILE_BYTES).splitlines()
    expected = ",".join(TRAJECTORY_HEADER)
    header = lines[0].strip() if lines else ""
    if header != expected:
        raise ConfigError(f"{where}: header {header[:80]!r} is not allowed; allowed: {expected!r}")
    body = lines[1:]
    while body and not body[-1].strip():
        body.pop()
    rows: list[list[float]] = []
    for i, line in enumerate(body, start=2):
        cells = line.split(",")
        if not line.strip():
            raise ConfigError(f"{where}: line {i} is empty; allowed: one row per line")
        if len(cells) != len(TRAJECTORY_HEADER):
            raise ConfigError(f"{where}: line {i} has {len(cells)} columns; allowed: {len(TRAJECTORY_HEADER)}")
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            raise ConfigError(f"{where}: line {i} is not all numbers ({line[:80]!r})") from None
    data = np.array(rows).reshape(-1, len(TRAJECTORY_HEADER))
    check_trajectory_values(data[:, 0], data[:, 1:], machine, source=str(p))
    return PlanFile(data[:, 0] - data[0, 0], data[:, 1:], str(p))
