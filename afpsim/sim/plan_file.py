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
from afpsim.machine import Machine
from afpsim.reading import MAX_TABLE_BYTES, Column, read_table

FloatArray = NDArray[np.float64]

PLAN_COLUMNS = tuple(Column(name, finite=False) for name in TRAJECTORY_HEADER)
"""The plan file's columns: numbers; a non-finite one is refused by the trajectory check, which names its joint."""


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
            row, column, value and the allowed range): the reading rules of
            :mod:`afpsim.reading` (at most :data:`afpsim.reading.MAX_TABLE_BYTES`,
            the header, whole rows, numbers) (:class:`afpsim.errors.PlanFileError` for the rest:
            a non-finite value, fewer than 4 rows, time not strictly
            increasing, a joint outside its range, a velocity or acceleration
            over the machine's limits).
    """
    from afpsim.sim.verify import check_trajectory_values

    p = Path(path)
    table = read_table(p, "plan file", PLAN_COLUMNS, max_bytes=MAX_TABLE_BYTES)
    data = np.column_stack([table[name] for name in TRAJECTORY_HEADER]).reshape(-1, len(TRAJECTORY_HEADER))
    check_trajectory_values(data[:, 0], data[:, 1:], machine, source=str(p))
    return PlanFile(data[:, 0] - data[0, 0], data[:, 1:], str(p))
