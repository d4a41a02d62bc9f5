"""What a plan is judged by, the same way for every planner: typed metrics.

:class:`PathMetrics` measures a joint path against the desired poses (limit
margins, the wrist singularity from the D-H theta6, pose errors, travel);
:class:`TimedPathMetrics` adds the time parameterization's peak rates;
:class:`PlanMetrics` and :class:`MinkMetrics` add what each planner knows.
They serialise to JSON through :func:`afpsim.files.jsonable` only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from afpsim.contracts import JOINT_NAMES
from afpsim.kinematics import T_mandrel_tcp, pose_error
from afpsim.machine import Machine
from afpsim.paths import Course
from afpsim.planning.timing import Trajectory
from afpsim.planning.topology import TopologyReport

FloatArray = NDArray[np.float64]


def course_poses(course: Course) -> FloatArray:
    """Desired tool poses T_mandrel_tcp of a course, ``(N, 4, 4)``."""
    T = np.zeros((course.n_samples, 4, 4))
    T[:, :3, :3] = course.R_mandrel_tcp
    T[:, :3, 3] = course.p_mandrel_tcp
    T[:, 3, 3] = 1.0
    return T


def per_joint(values: Any) -> dict[str, float]:
    """``{joint name: value}`` of a ``(7,)`` array."""
    return dict(zip(JOINT_NAMES, map(float, values), strict=True))


@dataclass(frozen=True)
class JointMargin:
    """Smallest distance of one joint to its limits along a path.

    Attributes:
        min_margin: [rad or m]; None for an unlimited joint.
        min_margin_fraction: The same as a share of the range; None when unlimited.
    """

    min_margin: float | None
    min_margin_fraction: float | None


@dataclass(frozen=True)
class PathMetrics:
    """A joint path ``(N, 7)`` measured against the desired poses (errors from afpsim's FK)."""

    limit_margins: dict[str, JointMargin]
    min_sin_theta6: float
    max_pos_err_mm: float
    max_ang_err_deg: float
    rms_pos_err_mm: float
    rms_ang_err_deg: float
    joint_travel: dict[str, float]


@dataclass(frozen=True)
class TimedPathMetrics(PathMetrics):
    """:class:`PathMetrics` plus peak rates as shares of the limits and the lay-up time."""

    max_velocity_fraction: dict[str, float]
    max_acceleration_fraction: dict[str, float]
    layup_time_s: float
    trajectory_samples: int


def joint_path_metrics(machine: Machine, course: Course, q: FloatArray) -> PathMetrics:
    """Limit margins, singularity distance, pose errors and travel of a joint path ``(N, 7)``."""
    lo, hi = machine.lower, machine.upper
    margins: dict[str, JointMargin] = {}
    for j, name in enumerate(JOINT_NAMES):
        m = float(np.min(np.minimum(q[:, j] - lo[j], hi[j] - q[:, j])))
        frac = m / (hi[j] - lo[j]) if math.isfinite(hi[j] - lo[j]) else None
        margins[name] = JointMargin(m if math.isfinite(m) else None, frac)
    dp, da = pose_error(T_mandrel_tcp(machine, q), course_poses(course))
    return PathMetrics(
        limit_margins=margins,
        min_sin_theta6=float(np.min(np.abs(np.sin(machine.theta6(q))))),
        max_pos_err_mm=float(dp.max() * 1e3),
        max_ang_err_deg=float(np.degrees(da.max())),
        rms_pos_err_mm=float(np.sqrt(np.mean(dp**2)) * 1e3),
        rms_ang_err_deg=float(np.degrees(np.sqrt(np.mean(da**2)))),
        joint_travel=per_joint(np.sum(np.abs(np.diff(q, axis=0)), axis=0)),
    )


def path_metrics(machine: Machine, course: Course, q: FloatArray, traj: Trajectory, rate_hz: float) -> TimedPathMetrics:
    """:func:`joint_path_metrics` plus the peak rates sampled at ``rate_hz`` [Hz] and the lay-up time."""
    t, _, qd, qdd = traj.sample_uniform(rate_hz)
    base = joint_path_metrics(machine, course, q)
    return TimedPathMetrics(
        **{f: getattr(base, f) for f in PathMetrics.__dataclass_fields__},
        max_velocity_fraction=per_joint(np.max(np.abs(qd), axis=0) / machine.velocity_limits),
        max_acceleration_fraction=per_joint(np.max(np.abs(qdd), axis=0) / machine.acceleration_limits),
        layup_time_s=float(traj.duration),
        trajectory_samples=int(t.size),
    )


@dataclass(frozen=True)
class TightestPose:
    """The course pose with the narrowest share of feasible mandrel angles.

    Attributes:
        index: Its course sample.
        s_m: Its arc length [m].
        feasible_psi_share: Share of the psi grid where some slot is feasible.
    """

    index: int
    s_m: float
    feasible_psi_share: float


@dataclass(frozen=True)
class PlanMetrics(TimedPathMetrics):
    """Metrics of a manifold plan (``report.json`` ``plan``)."""

    method: str
    n_poses: int
    psi_samples: int
    dp_stages: int
    dp_stride: int
    band: int
    slots: int
    feasible_share_per_slot: list[float]
    branches_feasible: int
    route_branch: str
    branch_switches: int
    route_cost: float
    cost_weights: dict[str, Any]
    tightest_pose: TightestPose
    timings: dict[str, float] = field(default_factory=dict)
    search: dict[str, Any] = field(default_factory=dict)
    topology: TopologyReport | None = None
    clearance: dict[str, Any] | None = None


@dataclass(frozen=True)
class MinkMetrics(TimedPathMetrics):
    """Metrics of a mink plan, with :class:`PlanMetrics`' names where they mean the same."""

    method: str
    n_poses: int
    solver: str
    route_branch: str
    branch_switches: int
    max_step_velocity_fraction: dict[str, float]
    iterations: dict[str, float]
    soft_steps: int
    qp_failures: int
    non_converged_poses: int
    stalled_poses: int
    capped_poses: int
    non_converged_intervals_m: list[list[float]]
    pressed_at_first_failure: list[str]
    speed_bound_at_first_failure: list[str]
    limit_violations: int
    tolerances: dict[str, float]
    timings: dict[str, float] = field(default_factory=dict)
    failure: str | None = None
    seeds: list[dict[str, Any]] | None = None
    seed: list[float] | None = None
