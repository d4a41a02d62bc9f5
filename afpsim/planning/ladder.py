"""The ladder-graph baseline: numerical IK at sampled mandrel angles, then a dense DP.

What ROS-Industrial's Descartes (and Tesseract's robot-on-positioner solver)
does for a redundant cell, built from afpsim's parts:

1. DP stages on the course (the manifold planner's spacing rule on this
   grid: the mandrel can move at least ``plan.min_band`` samples per stage);
2. at every stage, ``baseline.ladder_psi_samples`` mandrel angles; at each the
   other six joints by a numerical IK (damped Newton on the analytic FK, the
   mandrel locked), from two seeds (wrist2 > 0 and < 0: both wrist branches),
   warm-started from the same sample of the previous stage; a solution outside
   the joint limits or closer to the wrist singularity than
   ``plan.min_sin_theta6`` is dropped; wrist3 +-2 pi variants inside the range
   are added (Descartes' redundant solutions);
3. a dense ladder DP: every node of a stage to every node of the next, the
   same edge test (velocity limits) and cost (weighted travel, node
   penalties, time term) as the manifold planner;
4. the joints of the samples between stages by the same numerical IK at
   linearly interpolated mandrel angles, then the shared time parameterization.

The grid is coarse by default (72 samples, 5 deg): the IK work grows with
stages x samples and the DP with stages x samples^2; the report extrapolates
both to the manifold planner's grid (``extrapolated``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter1d

from afpsim.config import Config
from afpsim.errors import InfeasiblePathError
from afpsim.kinematics import R_MANDREL_BASE, T_base_frames, invert_transform, link_transforms
from afpsim.machine import Machine, machine_for
from afpsim.paths import Course, course_for
from afpsim.planning.dense import dense_dp, joint_penalties
from afpsim.planning.manifold import TWO_PI
from afpsim.planning.metrics import TimedPathMetrics, course_poses, path_metrics
from afpsim.planning.planner import Plan, dp_stages, parameterize, psi_grid

FloatArray = NDArray[np.float64]

MAX_ITERATIONS = 30
"""Newton iterations per IK solve."""


@dataclass(frozen=True)
class ArmIK:
    """Result of a batch of numerical IK solves with the mandrel locked.

    Attributes:
        q: Joint vectors ``(B, 7)``.
        converged: Within both tolerances ``(B,)``.
        iterations: Newton iterations of the batch (all solves step together).
    """

    q: FloatArray
    converged: NDArray[np.bool_]
    iterations: int


def _log_rotation(R: FloatArray) -> FloatArray:
    """Rotation vectors of rotations ``(B, 3, 3)`` [rad], ``(B, 3)``."""
    v = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], -1)
    s = 0.5 * np.linalg.norm(v, axis=-1)
    angle = np.arctan2(s, 0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0))
    scale = np.where(s > 1e-12, angle / np.maximum(s, 1e-300), 1.0) * 0.5
    out: FloatArray = v * scale[:, None]
    return out


def solve_arm_ik(machine: Machine, T_mandrel_target: FloatArray, q0: FloatArray, tol_p: float, tol_a: float) -> ArmIK:
    """Joints 2..7 reaching tool poses at the fixed mandrel angles ``q0[:, 0]``, by damped Newton steps.

    Args:
        machine: The cell.
        T_mandrel_target: Desired tool poses in M, ``(B, 4, 4)``.
        q0: Seeds ``(B, 7)``; column 0 is the (locked) mandrel angle [rad].
        tol_p: Position tolerance [m].
        tol_a: Orientation tolerance [rad].
    """
    q = np.array(q0, dtype=float)
    B = q.shape[0]
    # targets in the gantry base frame 1, where the arm's FK lives (frame 1 does not turn)
    T_M1 = np.broadcast_to(np.eye(4), (B, 4, 4)).copy()
    T_M1[:, :3, :3] = R_MANDREL_BASE
    T_M1 = T_M1 @ link_transforms(machine, q)[:, 0]
    T_1t = invert_transform(T_M1) @ T_mandrel_target
    revolute = np.array([j.revolute for j in machine.joints[1:]])
    done = np.zeros(B, dtype=bool)
    iterations = 0
    for _ in range(MAX_ITERATIONS):
        iterations += 1
        F = T_base_frames(machine, q)  # (B, 7, 4, 4): frames 2..7 and T
        p = F[:, 6, :3, 3]
        e = np.empty((B, 6))
        e[:, :3] = T_1t[:, :3, 3] - p
        e[:, 3:] = _log_rotation(T_1t[:, :3, :3] @ np.swapaxes(F[:, 6, :3, :3], 1, 2))
        done = (np.linalg.norm(e[:, :3], axis=1) <= tol_p) & (np.linalg.norm(e[:, 3:], axis=1) <= tol_a)
        if done.all():
            break
        z = F[:, :6, :3, 2]  # joint axes 2..7, (B, 6, 3)
        J = np.zeros((B, 6, 6))
        lin = np.where(revolute[None, :, None], np.cross(z, p[:, None, :] - F[:, :6, :3, 3]), z)
        J[:, :3, :] = np.swapaxes(lin, 1, 2)
        J[:, 3:, :] = np.swapaxes(np.where(revolute[None, :, None], z, 0.0), 1, 2)
        A = J @ np.swapaxes(J, 1, 2) + 1e-10 * np.eye(6)
        dq = np.einsum("bji,bj->bi", J, np.linalg.solve(A, e[:, :, None])[:, :, 0])
        big = np.max(np.abs(dq), axis=1, keepdims=True)
        dq *= np.minimum(1.0, 0.5 / np.maximum(big, 1e-300))
        q[~done, 1:] += dq[~done]
    return ArmIK(q, done, iterations)


@dataclass(frozen=True)
class LadderMetrics(TimedPathMetrics):
    """Metrics of a ladder plan, with :class:`afpsim.planning.metrics.PlanMetrics`' names where they mean the same.

    Attributes (besides the path's): the grid, the graph's size, the IK work
    and ``extrapolated``: the IK and DP work on the manifold planner's grid.
    """

    method: str
    n_poses: int
    psi_samples: int
    dp_stages: int
    nodes_per_stage: int
    ik_solves: int
    ik_iterations: int
    edges: int
    route_cost: float
    extrapolated: dict[str, Any]
    timings: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class _Ladder:
    q: FloatArray  # (n, K, 7)
    node: FloatArray  # (n, K), inf where no solution
    solves: int
    iterations: int


def _rungs(cfg: Config, machine: Machine, T: FloatArray, grid: FloatArray) -> _Ladder:
    """Numerical IK at every (stage, psi sample, seed), wrist3 variants, node penalties."""
    bc, M = cfg.baseline, grid.size
    home = np.asarray(bc.home, dtype=float)
    seeds = np.tile(home, (2 * M, 1))
    seeds[:, 0] = np.repeat(grid, 2)
    seeds[:, 5] = np.tile([abs(home[5]) or 1.0, -(abs(home[5]) or 1.0)], M)
    n = T.shape[0]
    sols = np.empty((n, 2 * M, 7))
    ok = np.zeros((n, 2 * M), dtype=bool)
    iterations = 0
    for i in range(n):
        res = solve_arm_ik(
            machine, np.broadcast_to(T[i], (2 * M, 4, 4)), seeds, bc.position_tolerance_m, bc.orientation_tolerance_rad
        )
        iterations += res.iterations
        sols[i], ok[i] = res.q, res.converged
        seeds = np.where(res.converged[:, None], res.q, seeds)
    sols[..., 4:] = (sols[..., 4:] + math.pi) % TWO_PI - math.pi
    q = np.concatenate([sols + TWO_PI * k * np.eye(7)[6] for k in (-1, 0, 1)], axis=1)  # (n, 6M, 7)
    ok = np.tile(ok, (1, 3))
    inside = np.all((q >= machine.lower) & (q <= machine.upper), axis=-1)
    ok &= inside & (np.abs(np.sin(machine.theta6(q))) >= cfg.plan.min_sin_theta6)
    p = cfg.plan
    pen = joint_penalties(
        q,
        machine.lower,
        machine.upper,
        p.margin_weight,
        p.margin_threshold,
        p.singularity_weight,
        p.singularity_threshold,
        machine.joints[5].theta,
    )
    return _Ladder(q, np.where(ok, pen, np.inf), n * 2 * M, iterations)


def plan_course_ladder(cfg: Config, machine: Machine | None = None, course: Course | None = None, **_: Any) -> Plan:
    """Plan one course with the ladder graph (see the module docstring).

    Raises:
        InfeasiblePathError: no route through the sampled ladder, or the
            IK between stages does not converge.
    """
    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    machine = machine or machine_for(cfg)
    course = course or course_for(cfg)
    speed, v = cfg.process.layup_speed_m_s, machine.velocity_limits
    grid = psi_grid(cfg.baseline.ladder_psi_samples)
    stages = dp_stages(course, grid, float(v[0]), speed, cfg.plan.min_band, even_end=True)
    T = course_poses(course)
    t0 = time.perf_counter()
    lad = _rungs(cfg, machine, T[stages], grid)
    timings["ik_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    dt = np.diff(course.arc_length[stages]) / speed
    found = dense_dp(
        lad.q,
        lad.node,
        dt[:, None] * v[None, :],
        machine.cost_weights,
        1.0 / v,
        cfg.plan.time_weight,
        not machine.joints[0].limited,
    )
    timings["dp_s"] = time.perf_counter() - t0
    if found is None:
        raise InfeasiblePathError(f"ladder: no route through {grid.size} mandrel samples at {len(stages)} stages")
    idx, route_cost = found
    q_route = lad.q[np.arange(len(stages)), idx]
    if not machine.joints[0].limited:
        q_route[:, 0] = np.unwrap(q_route[:, 0])  # the DP's mandrel steps wrap round; the path must not
    t0 = time.perf_counter()
    q = _densify(cfg, machine, course, T, stages, q_route)
    timings["densify_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    traj = parameterize(cfg, machine, course, q)
    timings["timing_s"] = time.perf_counter() - t0
    timings["total_s"] = time.perf_counter() - t_start
    K = lad.q.shape[1]
    edges = (len(stages) - 1) * K * K
    timed = path_metrics(machine, course, q, traj, cfg.plan.control_rate_hz)
    metrics = LadderMetrics(
        **{f: getattr(timed, f) for f in TimedPathMetrics.__dataclass_fields__},
        method="ladder",
        n_poses=int(course.n_samples),
        psi_samples=int(grid.size),
        dp_stages=int(len(stages)),
        nodes_per_stage=int(K),
        ik_solves=int(lad.solves),
        ik_iterations=int(lad.iterations),
        edges=int(edges),
        route_cost=float(route_cost),
        extrapolated=extrapolate(cfg, machine, course, timings, lad.solves, edges),
        timings=timings,
    )
    return Plan(course, q, np.abs(np.sin(machine.theta6(q))), None, stages, grid, traj, metrics)


def _densify(
    cfg: Config, machine: Machine, course: Course, T: FloatArray, stages: NDArray[np.int64], q_route: FloatArray
) -> FloatArray:
    """Joints at every course sample: numerical IK at interpolated mandrel angles, seeded by interpolation."""
    s = course.arc_length
    seed = np.column_stack([np.interp(s, s[stages], q_route[:, j]) for j in range(7)])
    spacing = float(np.mean(np.diff(s))) if len(s) > 1 else 1.0
    smooth = seed.copy()
    # the manifold planner's smoothing of psi(s), so both lay the route as smoothly
    smooth[:, 0] = gaussian_filter1d(seed[:, 0], cfg.plan.smoothing_m / spacing, mode="nearest")
    tol = (cfg.baseline.position_tolerance_m, cfg.baseline.orientation_tolerance_rad)
    for start in (smooth, seed):
        res = solve_arm_ik(machine, T, start, *tol)
        inside = np.all((res.q >= machine.lower) & (res.q <= machine.upper), axis=1)
        if res.converged.all() and inside.all():
            return res.q
    i = int(np.argmin(res.converged & inside))
    raise InfeasiblePathError(
        "ladder: the IK between stages fails at", interval_m=(float(s[i]), float(s[i])), samples=(i, i)
    )


def extrapolate(
    cfg: Config, machine: Machine, course: Course, timings: dict[str, float], solves: int, edges: int
) -> dict[str, Any]:
    """The ladder's IK and DP time on the manifold planner's grid, from the measured time per solve and per edge.

    IK work scales with stages x samples, the dense DP with stages x (6 samples)^2 nodes.
    """
    M = cfg.plan.psi_samples
    v0, speed = float(machine.velocity_limits[0]), cfg.process.layup_speed_m_s
    stages = dp_stages(course, psi_grid(M), v0, speed, cfg.plan.min_band, even_end=True)
    solves_m = len(stages) * 2 * M
    edges_m = (len(stages) - 1) * (6 * M) ** 2
    ik_s = timings["ik_s"] / max(solves, 1) * solves_m
    dp_s = timings["dp_s"] / max(edges, 1) * edges_m
    return {
        "psi_samples": int(M),
        "dp_stages": int(len(stages)),
        "ik_solves": int(solves_m),
        "edges": float(edges_m),
        "ik_s": float(ik_s),
        "dp_s": float(dp_s),
        "memory_gb": float(6 * M * len(stages) * 7 * 8 / 1e9 + (6 * M) ** 2 * 8 * 8 / 1e9),
    }
