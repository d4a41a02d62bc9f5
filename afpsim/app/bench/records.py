"""Bench records: typed while the runner fills them, one JSON object per (course, method) in ``bench.json``.

A record's groups are dataclasses; :func:`to_json` flattens them into the one
object the file holds, every field present (null where a method has no value:
the key set is the dataclasses' fields, never a hand-kept list).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from afpsim.contracts import JOINT_NAMES
from afpsim.files import jsonable
from afpsim.machine import Machine
from afpsim.paths import Course
from afpsim.planning.baseline import LIMIT_TOLERANCE
from afpsim.planning.metrics import joint_path_metrics

REQUIRED_FIELDS = (
    "course",
    "method",
    "success",
    "plan_time_s",
    "max_pos_err_mm",
    "max_ang_err_deg",
    "limit_violations",
    "layup_time_s",
)
"""Fields every ``bench.json`` record has (DESIGN.md section 5)."""

SIM_FIELDS = (
    "sim_max_in_plane_err_mm",
    "sim_rms_in_plane_err_mm",
    "sim_max_normal_offset_mm",
    "sim_max_orientation_err_deg",
    "sim_mean_force_n",
    "sim_unplanned_contacts",
)
"""Simulated-error fields (course phase); null when the simulation step did not run."""


@dataclass(frozen=True)
class CaseInfo:
    """The course of a record."""

    course: str
    alpha_deg: float
    phi0_deg: float
    s0_m: float
    turns: float
    scale: float
    continuous_mandrel: bool
    n_poses: int
    length_m: float


@dataclass(frozen=True)
class PathMetrics:
    """What every method's joint path ``(N, 7)`` is judged by (:func:`path_metrics`)."""

    max_pos_err_mm: float
    rms_pos_err_mm: float
    max_ang_err_deg: float
    rms_ang_err_deg: float
    limit_violations: int
    limit_violations_by_joint: dict[str, int]
    joint_travel: dict[str, float]
    weighted_travel: float
    min_sin_theta6: float
    branch_start: str
    branch_switches: int
    mandrel_range_deg: list[float]
    mandrel_start_deg: float


@dataclass(frozen=True)
class MinkDetails:
    """Convergence record of a mink plan (mink, mink-multistart, mink-seeded)."""

    iterations_mean: float
    iterations_max: int
    iterations_first_pose: int
    non_converged_poses: int
    stalled_poses: int
    capped_poses: int
    non_converged_intervals_m: list[list[float]]
    pressed_at_first_failure: list[str]
    speed_bound_at_first_failure: list[str]
    soft_steps: int
    mink_failure: str | None
    model_build_s: float | None = None
    seeds: list[dict[str, Any]] | None = None
    first_failure_index: int | None = None
    manifold_at_first_failure: dict[str, float] | None = None
    mink_at_first_failure: dict[str, float] | None = None


@dataclass(frozen=True)
class LadderDetails:
    """Size of the ladder graph and its extrapolation to the manifold planner's grid."""

    ladder_psi_samples: int
    ladder_dp_stages: int
    ladder_nodes_per_stage: int
    ladder_ik_solves: int
    ladder_edges: int
    ladder_extrapolated: dict[str, Any]


@dataclass(frozen=True)
class SimFields:
    """Simulated errors (course phase)."""

    sim_max_in_plane_err_mm: float | None = None
    sim_rms_in_plane_err_mm: float | None = None
    sim_max_normal_offset_mm: float | None = None
    sim_max_orientation_err_deg: float | None = None
    sim_mean_force_n: float | None = None
    sim_unplanned_contacts: int | None = None


@dataclass
class BenchRecord:
    """One (course, method) of the benchmark; the runner fills it in stages."""

    case: CaseInfo
    method: str
    success: bool = False
    failure: str | None = None
    failure_blockers: list[str] | None = None
    failure_interval_m: list[float] | None = None
    plan_time_s: float = math.nan
    plan_times_s: list[float] = field(default_factory=list)
    planner_work_s: float | None = None
    ik_time_s: float | None = None
    timings: dict[str, float] = field(default_factory=dict)
    layup_time_s: float | None = None
    max_velocity_fraction: float | None = None
    plan_time_per_pose_ms: float | None = None
    plan_time_ratio_mink_over_manifold: float | None = None
    planner_work_ratio_mink_over_method: float | None = None
    route_branch_switches: int | None = None
    metrics: PathMetrics | None = None
    mink: MinkDetails | None = None
    ladder: LadderDetails | None = None
    sim: SimFields = field(default_factory=SimFields)
    simulated: bool = False
    sim_failure: str | None = None


_GROUPS = {"case": CaseInfo, "metrics": PathMetrics, "mink": MinkDetails, "ladder": LadderDetails, "sim": SimFields}


def to_json(rec: BenchRecord) -> dict[str, Any]:
    """The flat JSON object of a record: every field of every group, null where absent
    (numbers through :func:`afpsim.files.jsonable`, the one place typed results become JSON)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(rec):
        value = getattr(rec, f.name)
        if f.name in _GROUPS:
            group = _GROUPS[f.name]
            for g in dataclasses.fields(group):
                out[g.name] = None if value is None else getattr(value, g.name)
        else:
            out[f.name] = value
    if out["limit_violations_by_joint"] is None:
        out["limit_violations_by_joint"] = {}
    flat: dict[str, Any] = jsonable(out)
    return flat


def record_keys() -> set[str]:
    """Every key a ``bench.json`` record has."""
    rec = BenchRecord(CaseInfo("", 0.0, 0.0, 0.0, 0.0, 0.0, False, 0, 0.0), "manifold")
    return set(to_json(rec))


def path_metrics(machine: Machine, course: Course, q: NDArray[np.float64]) -> PathMetrics:
    """Metrics of a joint path ``(N, 7)`` that every method is judged by.

    Errors from the analytic forward kinematics against the desired poses,
    limit violations against the machine file's ranges (beyond
    :data:`LIMIT_TOLERANCE`), joint travel per axis, the distance to the wrist
    singularity and the wrist branch.
    """
    shared = joint_path_metrics(machine, course, q)
    outside = (q < machine.lower - LIMIT_TOLERANCE) | (q > machine.upper + LIMIT_TOLERANCE)
    travel = np.sum(np.abs(np.diff(q, axis=0)), axis=0)
    branch = np.where(machine.theta6(q) < 0.0, -1, 1)
    return PathMetrics(
        max_pos_err_mm=shared.max_pos_err_mm,
        rms_pos_err_mm=shared.rms_pos_err_mm,
        max_ang_err_deg=shared.max_ang_err_deg,
        rms_ang_err_deg=shared.rms_ang_err_deg,
        limit_violations=int(np.any(outside, axis=1).sum()),
        limit_violations_by_joint={
            n: int(outside[:, j].sum()) for j, n in enumerate(JOINT_NAMES) if outside[:, j].any()
        },
        joint_travel=shared.joint_travel,
        weighted_travel=float(travel @ machine.cost_weights),
        min_sin_theta6=shared.min_sin_theta6,
        branch_start=f"b={int(branch[0]):+d}",
        branch_switches=int(np.count_nonzero(np.diff(branch))),
        mandrel_range_deg=[float(np.degrees(q[:, 0].min())), float(np.degrees(q[:, 0].max()))],
        mandrel_start_deg=float(np.degrees(q[0, 0])),
    )
