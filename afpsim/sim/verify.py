"""Verify a joint trajectory against the machine and the course it is to lay, before it is simulated.

A plan that did not come from this run's planner (``afpsim run --plan FILE``,
or a machine program read back) is checked in this order, and the first
mismatch raises :class:`afpsim.errors.PlanFileError` naming the row
(``line``), the quantity (``key``), its value and the allowed value:

1. shape: ``(n,)`` times and ``(n, 7)`` joints, at least 4 rows;
2. every value finite; time strictly increasing;
3. every joint inside its range;
4. joint velocities and accelerations from finite differences of the rows
   (first differences, and second differences on the uneven grid) within the
   machine's limits, times ``1 + limit_share``: the share covers the finite
   differences of a plan planned up to its limits;
5. forward kinematics: the plan, interpolated as it is simulated (a cubic
   spline in time) and sampled at ``rate_hz`` (or its rows where denser),
   must start at the course's first pose, end at its last, and pass every
   course pose in order, each within ``position_m`` (distance from the
   plan's polyline of sampled tool positions) and ``angle_rad`` (the whole
   relative rotation, the plan's frame interpolated along the segment).

Excursions between two course poses are bounded by the acceleration check
(at the 2 mm default spacing and 0.5 m/s, 3 m/s^2 lets a linear axis stray
about 0.01 mm between samples), so no second, reverse check is made.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from afpsim.contracts import JOINT_NAMES
from afpsim.errors import PlanFileError
from afpsim.kinematics import T_mandrel_tcp, rotation_angle
from afpsim.machine import Machine
from afpsim.paths import Course

if TYPE_CHECKING:
    from afpsim.config import Config

FloatArray = NDArray[np.float64]

MIN_ROWS = 4


@dataclass(frozen=True)
class PlanTolerance:
    """How closely a plan must follow the machine's limits and the course.

    Attributes:
        position_m: Largest distance of a course pose from the plan's tool path [m].
        angle_rad: Largest rotation between a course pose and the plan's tool frame there [rad].
        limit_share: Share by which finite-difference velocities and
            accelerations may exceed the machine's limits [-].
        rate_hz: Rate at which the plan's spline is sampled for the
            forward-kinematics check, at least [Hz].
    """

    position_m: float = 1.0e-5
    angle_rad: float = math.radians(0.01)
    limit_share: float = 0.05
    rate_hz: float = 1000.0


def plan_tolerance(cfg: Config) -> PlanTolerance:
    """The tolerances a plan file is verified with (``sim.plan_*_tolerance*``, the control rate)."""
    return PlanTolerance(
        position_m=cfg.sim.plan_position_tolerance_m,
        angle_rad=math.radians(cfg.sim.plan_angle_tolerance_deg),
        limit_share=cfg.sim.plan_limit_tolerance,
        rate_hz=cfg.plan.control_rate_hz,
    )


def _refuse(source: str, row: int | None, quantity: str, value: float | None, allowed: str) -> PlanFileError:
    """The error of one mismatch: ``line`` the 1-based row (0: not one row), ``key`` the quantity."""
    shown = "" if value is None else f" = {value:.6g}"
    err = PlanFileError(
        f"plan file {source}", f"{quantity}{shown}; allowed: {allowed}", line=row or 0, key=quantity,
        value=value, allowed=allowed,
    )  # fmt: skip
    err.path = source
    return err


def _row(index: int, first_row: int) -> int:
    return int(index) + first_row


def _check_values(t: FloatArray, q: FloatArray, source: str, first_row: int) -> None:
    if t.ndim != 1 or q.shape != (t.size, len(JOINT_NAMES)):
        raise _refuse(source, None, f"shape t {t.shape}, q {q.shape}", None, f"(n,) and (n, {len(JOINT_NAMES)})")
    if t.size < MIN_ROWS:
        raise _refuse(source, None, "data rows", float(t.size), f"at least {MIN_ROWS}")
    data = np.column_stack([t, q])
    bad = ~np.isfinite(data)
    if bad.any():
        i, j = (int(v) for v in np.argwhere(bad)[0])
        name = "t" if j == 0 else JOINT_NAMES[j - 1]
        raise _refuse(source, _row(i, first_row), f"column {name!r}", float(data[i, j]), "a finite number")
    steps = np.diff(t)
    if np.any(steps <= 0.0):
        i = int(np.argmax(steps <= 0.0)) + 1
        raise _refuse(
            source, _row(i, first_row), f"t after {float(t[i - 1]):.9g} s", float(t[i]), "strictly increasing t"
        )


def _check_limits(t: FloatArray, q: FloatArray, machine: Machine, share: float, source: str, first_row: int) -> None:
    lo, hi = machine.lower, machine.upper
    bad = (q < lo) | (q > hi)
    if bad.any():
        i, j = (int(v) for v in np.argwhere(bad)[0])
        raise _refuse(
            source, _row(i, first_row), f"joint {JOINT_NAMES[j]!r}", float(q[i, j]), f"{lo[j]:g} <= value <= {hi[j]:g}"
        )
    units = ["rad" if joint.revolute else "m" for joint in machine.joints]
    v = np.diff(q, axis=0) / np.diff(t)[:, None]
    a = 2.0 * np.diff(v, axis=0) / (t[2:] - t[:-2])[:, None]
    for name, rate, limit, offset, unit in (
        ("velocity", v, machine.velocity_limits, 1, "/s"),
        ("acceleration", a, machine.acceleration_limits, 1, "/s^2"),
    ):
        allowed = limit * (1.0 + share)
        over = np.abs(rate) > allowed
        if over.any():
            i, j = (int(k) for k in np.argwhere(over)[0])
            raise _refuse(
                source,
                _row(i + offset, first_row),
                f"{name} of {JOINT_NAMES[j]!r} [{units[j]}{unit}] (finite differences of the rows)",
                float(rate[i, j]),
                f"|value| <= {allowed[j]:.6g} (the machine's {limit[j]:g} + {100 * share:g} %)",
            )


def _samples(t: FloatArray, q: FloatArray, rate_hz: float) -> tuple[FloatArray, FloatArray]:
    """Times ``(m,)`` and joints ``(m, 7)`` of the plan's spline: every row, plus more where rows are sparse."""
    pieces = np.maximum(1, np.ceil(np.diff(t) * rate_hz).astype(int))
    if np.all(pieces == 1):
        return t, q
    u = np.concatenate([np.arange(k) / k for k in pieces])
    start = np.repeat(np.arange(t.size - 1), pieces)
    tt = np.append(t[start] + u * np.diff(t)[start], t[-1])
    return tt, CubicSpline(t, q, axis=0, bc_type="not-a-knot")(tt)


def segment_distance(p: FloatArray, a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Distance [m] of points ``p`` (``(3,)`` or ``(w, 3)``) from segments ``a -> b`` ``(w, 3)``, and the parameter."""
    d = b - a
    dd = np.einsum("ij,ij->i", d, d)
    u = np.clip(np.einsum("ij,ij->i", p - a, d) / np.where(dd > 0.0, dd, 1.0), 0.0, 1.0)
    return np.linalg.norm(a + u[:, None] * d - p, axis=1), u


def match_course(
    p_plan: FloatArray, p_course: FloatArray, tol: float
) -> tuple[NDArray[np.intp], FloatArray, int, float]:
    """Match every course position to the plan's tool path, in order, each within ``tol``.

    Args:
        p_plan: Tool positions of the plan's samples ``(m, 3)`` [m]; the path is their polyline.
        p_course: Course positions ``(K, 3)`` [m], in course order.
        tol: Largest distance [m].

    Returns:
        ``(segment, u, failed, distance)``: for each course pose the plan
        segment ``(K,)`` int and the parameter on it ``(K,)``; ``failed`` is
        the first course pose not reached in order (-1 if none) and
        ``distance`` [m] its nearest approach after the pose before it, with
        ``segment[failed]`` that nearest segment.
    """
    n_seg = p_plan.shape[0] - 1
    a, b = p_plan[:-1], p_plan[1:]
    segment = np.zeros(p_course.shape[0], dtype=int)
    param = np.zeros(p_course.shape[0])
    j0 = 0
    for k, p in enumerate(p_course):
        width = 64
        while True:
            hi = min(n_seg, j0 + width)
            d, u = segment_distance(p, a[j0:hi], b[j0:hi])
            hits = np.flatnonzero(d <= tol)
            if hits.size:
                first = int(hits[0])
                run_end = first + 1
                while run_end < d.size and d[run_end] <= tol:
                    run_end += 1
                if run_end == d.size and hi < n_seg:
                    # the run of hits reaches the window's edge, so its nearest point may lie beyond it
                    # (a plan coming to rest has many rows within tol of its last pose)
                    width *= 4
                    continue
                best = first + int(np.argmin(d[first:run_end]))
                segment[k], param[k] = j0 + best, u[best]
                j0 = j0 + best
                break
            if hi == n_seg:
                d_all, _ = segment_distance(p, a[j0:], b[j0:])
                nearest = int(np.argmin(d_all))
                segment[k] = j0 + nearest
                return segment, param, k, float(d_all[nearest])
            width *= 4
    return segment, param, -1, 0.0


def slerp_frames(R_a: FloatArray, R_b: FloatArray, u: FloatArray) -> FloatArray:
    """Rotations ``(K, 3, 3)`` a share ``u (K,)`` of the way from ``R_a`` to ``R_b`` ``(K, 3, 3)`` (geodesic)."""
    step = Rotation.from_matrix(np.einsum("kji,kjl->kil", R_a, R_b)).as_rotvec()
    return np.einsum("kij,kjl->kil", R_a, Rotation.from_rotvec(u[:, None] * step).as_matrix())


def _check_course(
    t: FloatArray,
    q: FloatArray,
    course: Course,
    machine: Machine,
    tolerance: PlanTolerance,
    source: str,
    first_row: int,
) -> None:
    tt, qq = _samples(t, q, tolerance.rate_hz)
    T = T_mandrel_tcp(machine, qq)
    p_plan, R_plan = T[:, :3, 3], T[:, :3, :3]
    p_course = course.p_mandrel_tcp
    tol_mm = f"<= {tolerance.position_m * 1e3:g} mm"

    def row_at(sample: int) -> int:
        return _row(int(np.argmin(np.abs(t - tt[min(sample, tt.size - 1)]))), first_row)

    def pose(k: int) -> str:
        return f"course pose {k} (s = {course.arc_length[k]:.4f} m)"

    for k, sample, which in ((0, 0, "first"), (course.n_samples - 1, tt.size - 1, "last")):
        d = float(np.linalg.norm(p_plan[sample] - p_course[k]))
        if d > tolerance.position_m:
            raise _refuse(
                source,
                row_at(sample),
                f"distance of the {which} row's tool position from {pose(k)} [mm]",
                d * 1e3,
                f"{tol_mm} (the plan must start and end on the course)",
            )
    segment, u, failed, distance = match_course(p_plan, p_course, tolerance.position_m)
    if failed >= 0:
        raise _refuse(
            source,
            row_at(int(segment[failed])),
            f"nearest approach to {pose(failed)} after the pose before it [mm]",
            distance * 1e3,
            f"{tol_mm}: every course pose reached in order",
        )
    R_at = slerp_frames(R_plan[segment], R_plan[np.minimum(segment + 1, R_plan.shape[0] - 1)], u)
    angle = rotation_angle(R_at, course.R_mandrel_tcp)
    worst = np.flatnonzero(angle > tolerance.angle_rad)
    if worst.size:
        k = int(worst[0])
        raise _refuse(
            source,
            row_at(int(segment[k])),
            f"tool orientation error at {pose(k)} [deg]",
            math.degrees(angle[k]),
            f"<= {math.degrees(tolerance.angle_rad):g} deg",
        )


def verify_trajectory(
    t: FloatArray,
    q: FloatArray,
    course: Course,
    machine: Machine,
    tolerance: PlanTolerance | None = None,
    *,
    source: str = "",
    first_row: int = 2,
) -> None:
    """Check a joint trajectory against the machine and the course (module docstring, checks 1-5).

    Args:
        t: Sample times ``(n,)`` [s].
        q: Joint vectors ``(n, 7)`` [rad or m], in :data:`JOINT_NAMES` order.
        course: The configured course the plan must lay.
        machine: The cell (ranges, velocity and acceleration limits, kinematics).
        tolerance: The tolerances (default :class:`PlanTolerance`).
        source: The file or program named in the message.
        first_row: Line number of row 0 in ``source`` (2 for a CSV with one
            header line); messages name ``first_row + index``.

    Raises:
        PlanFileError: the first mismatch, with ``line``, ``key`` (the quantity), ``value`` and ``allowed``.
    """
    tol = tolerance or PlanTolerance()
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    check_trajectory_values(t, q, machine, tol, source=source, first_row=first_row)
    _check_course(t, q, course, machine, tol, source, first_row)


def check_trajectory_values(
    t: FloatArray,
    q: FloatArray,
    machine: Machine,
    tolerance: PlanTolerance | None = None,
    *,
    source: str = "",
    first_row: int = 2,
) -> None:
    """Checks 1-4 of the module docstring (everything but the course); arguments as :func:`verify_trajectory`.

    Raises:
        PlanFileError: the first mismatch.
    """
    tol = tolerance or PlanTolerance()
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    _check_values(t, q, source, first_row)
    _check_limits(t, q, machine, tol.limit_share, source, first_row)
