"""The numerical baseline: mink differential IK tracking the course pose by pose.

This is the method the paper argues against (gradient-based, local, one seed,
one branch), built the way a competent mink user would build it, so the
benchmark compares with a real alternative and not a straw man:

- a :class:`mink.RelativeFrameTask` of the ``tcp`` site relative to the
  ``mandrel`` body, so the mandrel hinge is an ordinary, free degree of
  freedom of the IK and the target is the desired pose in frame M exactly;
- a :class:`mink.PostureTask` towards ``baseline.home`` for the redundancy
  (on the arm joints only when ``baseline.free_mandrel``: the mandrel then
  turns wherever the arm is happiest);
- :class:`mink.ConfigurationLimit` from the model's joint ranges (the machine
  file; none on a continuous mandrel) and the joint velocity limits of the
  machine file with ``dt`` = the time between poses at lay-up speed;
- the QP solved by daqp, each pose iterated to the tolerances of the
  configuration, seeded from the previous pose, the first from ``home``.

The pose task is posed as mink's equality constraint with the posture as the
objective (a null-space posture): with the posture as a soft cost beside the
pose task, the converged pose keeps a bias of ``posture_cost^2 |q - home|``
(about 4e-6 m at the default cost), far above a 1e-7 m tolerance. Where the
constrained QP is infeasible (a limit or the velocity box is in the way of the
full Newton step) the step falls back to the soft form, which always has a
solution inside the limits.

mink's :class:`mink.VelocityLimit` bounds each QP step by ``v_max dt`` about
the current configuration; a pose takes several steps, so
:class:`PoseVelocityLimit` anchors the same box at the previous pose and the
converged joint path keeps ``|q_i - q_{i-1}| <= v_max dt_i`` on every axis.

:func:`plan_course_mink` returns the same :class:`afpsim.planning.planner.Plan` as the
manifold planner, time-parameterized by the same :func:`afpsim.planning.planner.parameterize`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mink
import mujoco
import numpy as np
from mink.exceptions import NoSolutionFound
from numpy.typing import NDArray

from afpsim.config import BaselineConfig, Config
from afpsim.contracts import JOINT_NAMES, MANDREL_BODY, TCP_SITE
from afpsim.errors import ConfigError, InfeasiblePathError
from afpsim.intervals import true_runs
from afpsim.machine import Machine, machine_for
from afpsim.paths import Course
from afpsim.planning.metrics import MinkMetrics, TimedPathMetrics, course_poses, path_metrics, per_joint
from afpsim.planning.planner import Plan, parameterize, step_times
from afpsim.planning.timing import Trajectory

FloatArray = NDArray[np.float64]

SOLVER = "daqp"
"""QP backend of mink's solve_ik."""

LIMIT_TOLERANCE = 1e-9
"""A joint value further than this outside its range [rad or m] is a limit violation."""

AT_LIMIT = 1e-4
"""Within this share of the range of a bound, a joint counts as pressed against it."""

_STALL_GAIN = 0.99
"""An iteration that does not bring the scaled error below this share of the best so far makes no progress."""


class PoseVelocityLimit(mink.VelocityLimit):
    """Joint velocity limit between consecutive course poses.

    ``|q + dq - anchor| <= v_max dt`` per axis, with ``anchor`` the converged
    previous pose: mink's :class:`mink.VelocityLimit` box moved from the
    current configuration to the anchor, so the whole move between poses, not
    each Newton step, keeps the limit. The model's joints are all scalar
    (hinges and slides), so tangent and configuration coordinates coincide.
    """

    anchor: FloatArray | None

    def __init__(self, model: mujoco.MjModel, velocities: dict[str, float]) -> None:
        super().__init__(model, velocities)
        self.anchor = None

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float) -> mink.Constraint:
        if self.anchor is None:
            return super().compute_qp_inequalities(configuration, dt)
        if self.projection_matrix is None:
            return mink.Constraint()
        offset = (configuration.data.qpos - self.anchor)[self.indices]
        G = np.vstack([self.projection_matrix, -self.projection_matrix])
        h = np.hstack([dt * self.limit - offset, dt * self.limit + offset])
        return mink.Constraint(G=G, h=h)


@dataclass(frozen=True)
class Tracking:
    """What the pose-by-pose tracking produced.

    Attributes:
        q: Joint vector at every pose after its last iteration, ``(N, 7)`` [rad or m].
        iterations: QP iterations spent on every pose, ``(N,)``.
        converged: Pose within both tolerances, ``(N,)``.
        stalled: Stopped before the iteration cap because the error stopped falling, ``(N,)``.
        pos_err: Position error after the last iteration, from mink's frames [m], ``(N,)``.
        ang_err: Orientation error after the last iteration [rad], ``(N,)``.
        soft_steps: QP steps that fell back to the soft (least-squares) pose task.
        qp_failures: QP problems daqp found no solution for (both forms).
    """

    q: FloatArray
    iterations: NDArray[np.int64]
    converged: NDArray[np.bool_]
    stalled: NDArray[np.bool_]
    pos_err: FloatArray
    ang_err: FloatArray
    soft_steps: int
    qp_failures: int


def _check_home(bc: BaselineConfig, machine: Machine) -> FloatArray:
    home = np.asarray(bc.home, dtype=float)
    if home.shape != (len(JOINT_NAMES),):
        raise ConfigError(
            f"baseline.home has {home.size} entries; allowed: {len(JOINT_NAMES)} ({', '.join(JOINT_NAMES)})"
        )
    bad = (home < machine.lower) | (home > machine.upper)
    if bad.any():
        j = int(np.argmax(bad))
        raise ConfigError(
            f"baseline.home[{j}] ({JOINT_NAMES[j]}) = {home[j]:g} is outside the joint range; "
            f"allowed: {machine.lower[j]:g} <= value <= {machine.upper[j]:g}"
        )
    return home


def _check_model(model: mujoco.MjModel, machine: Machine) -> None:
    n = len(JOINT_NAMES)
    names = tuple(model.joint(i).name for i in range(model.njnt))
    scalar = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    if names[:n] != JOINT_NAMES or model.nq != model.njnt or any(int(t) not in scalar for t in model.jnt_type):
        raise ValueError(
            f"model joints {names}; expected {JOINT_NAMES} first, hinges and slides only (afpsim.scene.build_model)"
        )
    for i, joint in enumerate(machine.joints):
        limited = bool(model.jnt_limited[i])
        if limited != joint.limited or (
            limited and not np.allclose(model.jnt_range[i], [joint.lower, joint.upper], rtol=0.0, atol=1e-12)
        ):
            raise ValueError(f"model joint {joint.name!r} range does not match the machine file")


@dataclass
class _Tasks:
    """The pose constraint, the posture objective and the frozen extra joints of one tracking run."""

    configuration: mink.Configuration
    pose_task: mink.RelativeFrameTask
    posture_task: mink.PostureTask
    frozen: list[mink.Task]
    bc: BaselineConfig

    def error(self) -> tuple[float, float]:
        """Position [m] and rotation [rad] error of the tcp against the pose task's target.

        mink's own task error, log(T_target^-1 T_tcp): its parts are the position
        and rotation errors to first order in the rotation error.
        """
        e = self.pose_task.compute_error(self.configuration)
        return math.hypot(e[0], e[1], e[2]), math.hypot(e[3], e[4], e[5])

    def _step(self, limits: Sequence[mink.Limit], step: float) -> tuple[FloatArray | None, int]:
        """One QP velocity: the pose as a constraint, else (soft) as a task; ``(None, 1)`` when neither solves."""
        bc = self.bc
        try:
            v = mink.solve_ik(
                self.configuration,
                [self.posture_task],
                step,
                SOLVER,
                damping=bc.damping,
                limits=limits,
                constraints=[self.pose_task, *self.frozen],
            )
            return v, 0
        except NoSolutionFound:
            pass
        try:
            v = mink.solve_ik(
                self.configuration,
                [self.pose_task, self.posture_task],
                step,
                SOLVER,
                damping=bc.damping,
                limits=limits,
                constraints=self.frozen,
            )
            return v, 1
        except NoSolutionFound:
            return None, 1

    def converge(self, limits: Sequence[mink.Limit], step: float) -> tuple[int, tuple[float, float], bool, int, int]:
        """Iterate the current target to tolerance, a stall or the cap.

        Returns:
            ``(iterations, (position error, rotation error), stalled, soft steps, QP failures)``.
        """
        bc = self.bc
        tol_p, tol_a = bc.position_tolerance_m, bc.orientation_tolerance_rad
        dp, da = self.error()
        best = max(dp / tol_p, da / tol_a)
        since_best = k = soft = 0
        while best > 1.0 and k < bc.max_iterations:
            v, fallback = self._step(limits, step)
            soft += fallback
            if v is None:
                return k, (dp, da), True, soft, 1
            self.configuration.integrate_inplace(v, step)
            k += 1
            dp, da = self.error()
            scaled = max(dp / tol_p, da / tol_a)
            if scaled < _STALL_GAIN * best:
                best, since_best = scaled, 0
            else:
                best = min(best, scaled)
                since_best += 1
                if since_best >= bc.stall_iterations:
                    return k, (dp, da), True, soft, 0
        return k, (dp, da), False, soft, 0


def track_poses(
    model: mujoco.MjModel,
    machine: Machine,
    T_mandrel_target: FloatArray,
    dt: FloatArray,
    bc: BaselineConfig,
) -> Tracking:
    """Track desired tool poses one after the other with mink.

    Args:
        model: The cell (:func:`afpsim.scene.build_model`), joints in :data:`JOINT_NAMES` order.
        machine: The machine the model was built from (velocity limits).
        T_mandrel_target: Desired tool poses in frame M, ``(N, 4, 4)`` [m].
        dt: Time between consecutive poses at lay-up speed [s], ``(N - 1,)``.
        bc: Tolerances, iteration cap, posture, damping and home.

    Returns:
        The joint path and the convergence record of every pose.
    """
    n = int(T_mandrel_target.shape[0])
    if T_mandrel_target.shape != (n, 4, 4) or n < 1:
        raise ValueError(f"T_mandrel_target must have shape (N, 4, 4), got {T_mandrel_target.shape}")
    if dt.shape != (n - 1,) or np.any(dt <= 0.0):
        raise ValueError(f"dt must be (N - 1,) positive times, got shape {dt.shape}")
    _check_model(model, machine)
    n_arm = len(JOINT_NAMES)
    # Joints past the machine's seven (the scene's compaction slide) stay at qpos0,
    # where the tcp site is the nip point of frame T.
    home = np.concatenate([_check_home(bc, machine), model.qpos0[n_arm:]])

    configuration = mink.Configuration(model, home.copy())
    pose_task = mink.RelativeFrameTask(TCP_SITE, "site", MANDREL_BODY, "body", position_cost=1.0, orientation_cost=1.0)
    posture_cost = np.zeros(model.nv)
    posture_cost[:n_arm] = bc.posture_cost
    if bc.free_mandrel:
        posture_cost[0] = 0.0
    posture_task = mink.PostureTask(model, cost=posture_cost)
    posture_task.set_target(home)
    frozen: list[mink.Task] = [mink.DofFreezingTask(model, list(range(n_arm, model.nv)))] if model.nv > n_arm else []
    config_limit = mink.ConfigurationLimit(model, min_distance_from_limits=bc.limit_margin)
    velocity_limit = PoseVelocityLimit(model, {j.name: j.velocity_limit for j in machine.joints})
    approach_limits: Sequence[mink.Limit] = [config_limit]
    tracking_limits: Sequence[mink.Limit] = [config_limit, velocity_limit]
    tol_p, tol_a = bc.position_tolerance_m, bc.orientation_tolerance_rad

    q_out = np.empty((n, n_arm))
    iterations = np.zeros(n, dtype=np.int64)
    converged = np.zeros(n, dtype=bool)
    stalled = np.zeros(n, dtype=bool)
    pos_err = np.empty(n)
    ang_err = np.empty(n)
    soft_steps = 0
    qp_failures = 0

    tasks = _Tasks(configuration, pose_task, posture_task, frozen, bc)
    for i in range(n):
        pose_task.set_target(mink.SE3.from_matrix(T_mandrel_target[i]))
        if i == 0:
            # The approach from home to the first pose is a positioning move, not lay-up.
            limits, step = approach_limits, 1.0
        else:
            limits, step = tracking_limits, float(dt[i - 1])
            velocity_limit.anchor = np.concatenate([q_out[i - 1], home[n_arm:]])
        k, (dp, da), stalled[i], soft, failed = tasks.converge(limits, step)
        soft_steps += soft
        qp_failures += failed
        q_out[i] = configuration.q[:n_arm]
        iterations[i] = k
        pos_err[i], ang_err[i] = dp, da
        converged[i] = dp <= tol_p and da <= tol_a
    return Tracking(q_out, iterations, converged, stalled & ~converged, pos_err, ang_err, soft_steps, qp_failures)


def pressed_joints(machine: Machine, q: FloatArray, margin: float = 0.0) -> list[str]:
    """Joints at a bound at configuration ``q`` ``(7,)``, as ``'name lower|upper'``.

    At a bound means within ``margin`` (the IK's ``baseline.limit_margin`` [rad or m])
    plus :data:`AT_LIMIT` of the range.
    """
    out = []
    for j, joint in enumerate(machine.joints):
        if not joint.limited:
            continue
        tol = margin + AT_LIMIT * (joint.upper - joint.lower)
        if q[j] <= joint.lower + tol:
            out.append(f"{joint.name} lower")
        elif q[j] >= joint.upper - tol:
            out.append(f"{joint.name} upper")
    return out


def speed_bound_joints(machine: Machine, q: FloatArray, dt: FloatArray, i: int) -> list[str]:
    """Joints whose move from pose ``i - 1`` to pose ``i`` uses their whole velocity limit ``v_max dt``."""
    if i == 0:
        return []
    frac = np.abs(q[i] - q[i - 1]) / (machine.velocity_limits * dt[i - 1])
    return [JOINT_NAMES[j] for j in np.flatnonzero(frac >= 1.0 - 1e-6)]


def _failure(
    course: Course, machine: Machine, tracking: Tracking, bad: NDArray[np.bool_], margin: float, dt: FloatArray
) -> InfeasiblePathError:
    """Where mink lost the course and what held it."""
    runs = true_runs(bad)
    i0, i1 = runs[0]
    s = course.arc_length
    lo, hi = machine.lower - LIMIT_TOLERANCE, machine.upper + LIMIT_TOLERANCE
    outside = np.flatnonzero((tracking.q[i0] < lo) | (tracking.q[i0] > hi))
    blockers: list[str] = []
    if outside.size:
        blockers = [JOINT_NAMES[int(outside[0])]]
        why = f"joint {blockers[0]!r} left its range"
    else:
        kind = "stalled" if tracking.stalled[i0] else f"hit the {int(tracking.iterations[i0])}-iteration cap"
        pressed = pressed_joints(machine, tracking.q[i0], margin)
        held = f" with {', '.join(repr(p) for p in pressed)} at its limit" if pressed else ""
        fast = speed_bound_joints(machine, tracking.q, dt, i0)
        held += f" and {', '.join(map(repr, fast))} at full speed" if fast else ""
        why = f"{kind}{held} ({tracking.pos_err[i0] * 1e3:.3g} mm, {math.degrees(tracking.ang_err[i0]):.3g} deg off)"
        blockers = list(dict.fromkeys([p.split()[0] for p in pressed] + fast))
    more = f"; {len(runs) - 1} more interval(s), {int(bad.sum())} poses in all" if len(runs) > 1 else ""
    return InfeasiblePathError(
        "mink IK cannot track the course at",
        interval_m=(float(s[i0]), float(s[i1])),
        samples=(i0, i1),
        blockers=blockers,
        cause=why + more,
    )


def plan_course_mink(
    cfg: Config,
    machine: Machine | None = None,
    course: Course | None = None,
    *,
    model: mujoco.MjModel | None = None,
    strict: bool = True,
    **_options: Any,
) -> Plan:
    """Plan one course with mink differential IK, pose by pose.

    Args:
        cfg: Validated configuration (``[baseline]`` section).
        machine: The cell; default: the one ``cfg`` names.
        course: The desired course; default: generated from ``cfg``.
        model: The cell's MuJoCo model; default: built from ``cfg`` and ``machine``
            (the benchmark builds it once and passes it).
        strict: Raise when the course is not tracked; with ``False`` the plan
            is returned with the failures recorded in its report.

    Returns:
        A :class:`afpsim.planning.planner.Plan` with ``route`` and ``psi_grid`` None.

    Raises:
        InfeasiblePathError: (``strict``) some pose did not converge or a joint
            left its range; the message names the first arc-length interval.
    """
    from afpsim.paths import course_for
    from afpsim.scene import build_model

    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    machine = machine or machine_for(cfg)
    if course is None:
        t0 = time.perf_counter()
        course = course_for(cfg)
        timings["course_s"] = time.perf_counter() - t0
    if model is None:
        t0 = time.perf_counter()
        model, _ = build_model(cfg, machine)
        timings["model_s"] = time.perf_counter() - t0
    T = course_poses(course)
    dt = step_times(course, cfg.process.layup_speed_m_s)

    t0 = time.perf_counter()
    tracking = track_poses(model, machine, T, dt, cfg.baseline)
    timings["track_s"] = time.perf_counter() - t0

    q = tracking.q
    outside = np.any((q < machine.lower - LIMIT_TOLERANCE) | (q > machine.upper + LIMIT_TOLERANCE), axis=1)
    bad = ~tracking.converged | outside
    if strict and bad.any():
        raise _failure(course, machine, tracking, bad, cfg.baseline.limit_margin, dt)

    t0 = time.perf_counter()
    traj = parameterize(cfg, machine, course, q)
    timings["timing_s"] = time.perf_counter() - t0
    timings["total_s"] = time.perf_counter() - t_start

    sin6 = np.abs(np.sin(machine.theta6(q)))
    failure = _failure(course, machine, tracking, bad, cfg.baseline.limit_margin, dt) if bad.any() else None
    metrics = mink_metrics(cfg, machine, course, tracking, outside, dt, traj, timings, failure)
    return Plan(
        course=course,
        q=q,
        sin_theta6=sin6,
        route=None,
        route_index=None,
        psi_grid=None,
        trajectory=traj,
        metrics=metrics,
    )


def mink_metrics(
    cfg: Config,
    machine: Machine,
    course: Course,
    tracking: Tracking,
    outside: NDArray[np.bool_],
    dt: FloatArray,
    traj: Trajectory,
    timings: dict[str, float],
    failure: InfeasiblePathError | None = None,
) -> MinkMetrics:
    """Metrics of a mink plan, with the keys of :func:`afpsim.planning.planner.plan_report` where they mean the same."""
    q = tracking.q
    step_frac = (
        np.max(np.abs(np.diff(q, axis=0)) / (dt[:, None] * machine.velocity_limits), axis=0)
        if len(dt)
        else np.zeros(len(JOINT_NAMES))
    )
    branch = np.where(machine.theta6(q) < 0.0, -1, 1)
    not_converged = ~tracking.converged
    s = course.arc_length
    it = tracking.iterations
    timed = path_metrics(machine, course, q, traj, cfg.plan.control_rate_hz)
    return MinkMetrics(
        **{f: getattr(timed, f) for f in TimedPathMetrics.__dataclass_fields__},
        method="mink",
        n_poses=int(course.n_samples),
        solver=SOLVER,
        route_branch=f"b={int(branch[0]):+d}",
        branch_switches=int(np.count_nonzero(np.diff(branch))),
        max_step_velocity_fraction=per_joint(step_frac),
        iterations={
            "total": int(it.sum()),
            "mean": float(it.mean()),
            "max": int(it.max()),
            "first_pose": int(it[0]),
            "mean_after_first": float(it[1:].mean()) if it.size > 1 else 0.0,
        },
        soft_steps=int(tracking.soft_steps),
        qp_failures=int(tracking.qp_failures),
        non_converged_poses=int(not_converged.sum()),
        stalled_poses=int(tracking.stalled.sum()),
        capped_poses=int((not_converged & ~tracking.stalled).sum()),
        non_converged_intervals_m=[[float(s[a]), float(s[b])] for a, b in true_runs(not_converged)],
        pressed_at_first_failure=(
            pressed_joints(machine, q[int(np.argmax(not_converged))], cfg.baseline.limit_margin)
            if not_converged.any()
            else []
        ),
        speed_bound_at_first_failure=(
            speed_bound_joints(machine, q, dt, int(np.argmax(not_converged))) if not_converged.any() else []
        ),
        limit_violations=int(outside.sum()),
        tolerances={
            "position_m": cfg.baseline.position_tolerance_m,
            "orientation_rad": cfg.baseline.orientation_tolerance_rad,
            "max_iterations": cfg.baseline.max_iterations,
        },
        timings=timings,
        failure=str(failure) if failure is not None else None,
    )
