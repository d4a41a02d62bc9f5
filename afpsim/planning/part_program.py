"""The part program: every ply's sequence sampled at the control rate, with phases and tow events.

Rows (DESIGN.md section 7, ``part_program.csv``): time, the seven joints, ply,
course, phase and, on lay-up rows, the course arc length ``s``. Lay-up rows
are exact: at each row the plan's path position s(t) gives the desired pose on
the analytic course (its surface parameters interpolated in arc length, the
frame from the exact surface), and the joints come from the closed-form IK at
the plan's mandrel angle and wrist branch there, so the forward kinematics of
every lay-up row is the course pose at its ``s``. The other rows are the
transits of :mod:`afpsim.planning.transit`. The mandrel keeps turning the short
way between courses, so its angle accumulates whole turns (continuous mandrel).

Events (``events.csv``): a tow is added where the nip reaches the start of
one of its laid segments and cut where it passes the end, at the instants of
the lay-up rows (interpolated); a seam cuts every tow and adds it again.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline

from afpsim.layup import TowSegments
from afpsim.machine import Machine
from afpsim.mandrel import SDuct
from afpsim.paths import Course
from afpsim.planning.manifold import ClosedFormIK
from afpsim.planning.segments import Segment
from afpsim.planning.sequencing import PlySequence
from afpsim.planning.transit import (
    PHASES,
    Transit,
    TransitLimits,
    min_jerk,
    reachable_standoff,
    sample_move,
    standoff_direction,
)
from afpsim.surface_curves import tool_poses

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

LAYUP, RETRACT, TRANSIT, APPROACH, SETTLE = range(len(PHASES))


@dataclass(frozen=True)
class LayupSpan:
    """One lay-up segment in the program: rows ``row0..row1-1``."""

    ply: int
    course: int
    reverse: bool
    row0: int
    row1: int


@dataclass(frozen=True)
class PartProgram:
    """The whole part at the control rate.

    Attributes:
        t: Time from the program start [s], ``(K,)``.
        q: Reference joints [rad or m], ``(K, 7)``.
        ply, course: Ply and course of every row (of the course being laid or approached), ``(K,)``.
        phase: Index into :data:`PHASES`, ``(K,)``.
        s: Course arc length on lay-up rows [m], NaN elsewhere, ``(K,)``.
        standoff: Planned nip distance from the part along -z_T [m], ``(K,)``.
        timestep: Row spacing [s].
        layups: Every lay-up segment in program order.
    """

    t: FloatArray
    q: FloatArray
    ply: IntArray
    course: IntArray
    phase: NDArray[np.int8]
    s: FloatArray
    standoff: FloatArray
    timestep: float
    layups: tuple[LayupSpan, ...]


def _steps(duration: float, h: float) -> int:
    return max(1, math.ceil(duration / h - 1e-9))


class _Builder:
    def __init__(self, machine: Machine, duct: SDuct, h: float, limits: TransitLimits) -> None:
        self.machine, self.duct, self.h, self.limits = machine, duct, h, limits
        self.ik = ClosedFormIK(machine)
        self.parts: list[tuple[FloatArray, int, int, int, FloatArray, FloatArray]] = []
        self.layups: list[LayupSpan] = []
        self.rows = 0
        self.turns = 0

    def add(self, q: FloatArray, ply: int, course: int, phase: int, s: FloatArray, standoff: FloatArray) -> None:
        q = q.copy()
        q[:, 0] += 2.0 * math.pi * self.turns
        self.parts.append((q, ply, course, phase, s, standoff))
        self.rows += len(q)

    def layup(self, seg: Segment, ply: int, course: int, reverse: bool) -> None:
        traj = seg.plan.trajectory
        n = _steps(traj.duration, self.h)
        t = np.minimum(np.arange(n + 1) * self.h, traj.duration)
        s_plan = traj.path_state(t)[0]
        q_ref = traj.sample(t)[0]
        q = exact_joints(self.ik, self.duct, seg.plan.course, s_plan, q_ref)
        row0 = self.rows
        self.add(q, ply, course, LAYUP, seg.course_s(s_plan), np.zeros(len(t)))
        self.layups.append(LayupSpan(ply, course, reverse, row0, self.rows))

    def approach(self, q_to: FloatArray, d: float, t_app: float, t_settle: float, ply: int, course: int) -> None:
        u = standoff_direction(self.machine, q_to)
        n = _steps(t_app, self.h)
        off = d * (1.0 - min_jerk(np.arange(n) / n))
        nan = np.full(n, np.nan)
        self.add(q_to + off[:, None] * u, ply, course, APPROACH, nan, off)
        m = _steps(t_settle, self.h)
        self.add(np.tile(q_to, (m, 1)), ply, course, SETTLE, np.full(m, np.nan), np.zeros(m))

    def transit(self, tr: Transit, ply: int, course: int) -> None:
        m = self.machine
        u = standoff_direction(m, tr.q_from)
        n = _steps(tr.approach_time_s, self.h)
        off = tr.standoffs[0] * min_jerk(np.arange(1, n + 1) / n)
        self.add(tr.q_from + off[:, None] * u, ply, course, RETRACT, np.full(n, np.nan), off)
        corners = tr.waypoints
        for a, b, dur in zip(corners[:-1], corners[1:], tr.move_times_s, strict=True):
            k = _steps(dur, self.h)
            # the limits the leg was timed (and its clearance checked) with, not the machine's full ones
            q = sample_move(a, b, self.limits.v_max, self.limits.a_max, np.arange(1, k + 1) * dur / k)
            self.add(q, ply, course, TRANSIT, np.full(k, np.nan), np.full(k, tr.standoffs[0]))
        self.turns += tr.turns
        self.approach(
            tr.q_to - np.eye(7)[0] * 2.0 * math.pi * tr.turns,
            tr.standoffs[1],
            tr.approach_time_s,
            tr.settle_time_s,
            ply,
            course,
        )


def exact_joints(ik: ClosedFormIK, duct: SDuct, course: Course, s_plan: FloatArray, q_ref: FloatArray) -> FloatArray:
    """Joints ``(K, 7)`` that put the tool exactly on the course at plan arc lengths ``s_plan``.

    The mandrel angle is the reference's; the wrist branch and wrist3 turn
    are the ones the reference is on.
    """
    T = desired_poses(duct, course, s_plan)
    sols = [ik.solve_slot(T, q_ref[:, 0], np.full(len(s_plan), b), q_ref[:, 6]) for b in range(2)]
    err = np.stack([np.abs(sol[:, 4:7] - q_ref[:, 4:7]).max(axis=1) for sol in sols])
    out: FloatArray = np.where((np.argmin(err, axis=0) == 0)[:, None], sols[0], sols[1])
    return out


def desired_poses(duct: SDuct, course: Course, arc: FloatArray) -> FloatArray:
    """Poses ``(K, 4, 4)`` on the analytic course at its arc lengths ``arc`` [m].

    The surface parameters (s, phi) and the feed angle are cubic splines of
    the course's samples in arc length; the position and frame are the exact
    surface's there.
    """
    x = course.arc_length
    params = CubicSpline(x, np.column_stack([course.s, course.phi, course.alpha]), axis=0)(np.clip(arc, x[0], x[-1]))
    p, R = tool_poses(duct, params[:, 0], params[:, 1], params[:, 2])
    T = np.zeros((len(arc), 4, 4))
    T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = R, p, 1.0
    return T


def build_part_program(
    machine: Machine, duct: SDuct, sequences: Sequence[PlySequence], limits: TransitLimits, timestep: float
) -> PartProgram:
    """Sample every ply's sequence into one program (approach onto the first course, retract from the last)."""
    b = _Builder(machine, duct, timestep, limits)
    for seq in sequences:
        if seq.entry is not None:
            b.transit(seq.entry, seq.ply, seq.picks[0].course)
        for k, pick in enumerate(seq.picks):
            if b.rows == 0:
                d = reachable_standoff(machine, pick.q_start, limits.standoff_m)
                b.approach(pick.q_start, d, limits.approach_time_s, limits.settle_time_s, seq.ply, pick.course)
            for i, seg in enumerate(pick.segments):
                if i:
                    b.transit(seq.seams[k][i - 1], seq.ply, pick.course)
                b.layup(seg, seq.ply, pick.course, pick.reverse)
            if k + 1 < len(seq.picks):
                b.transit(seq.transits[k], seq.ply, seq.picks[k + 1].course)
    last = sequences[-1].picks[-1]
    u = standoff_direction(machine, last.q_end)
    n = _steps(limits.approach_time_s, timestep)
    off = reachable_standoff(machine, last.q_end, limits.standoff_m) * min_jerk(np.arange(1, n + 1) / n)
    b.add(last.q_end + off[:, None] * u, sequences[-1].ply, last.course, RETRACT, np.full(n, np.nan), off)
    return _concatenate(b, timestep)


@dataclass(frozen=True)
class TowEvents:
    """Tow add/cut events in time order (``events.csv``) and the laid segments they bound (``tows.csv``).

    Attributes:
        t: Event time [s], ``(E,)``.
        ply, course, tow: Which tow, ``(E,)``.
        add: True for an add, False for a cut, ``(E,)``.
        s: Course arc length of the event [m], ``(E,)``.
        laid: Laid segments ``(L, 5)``: ply, course, tow, s_start, s_end [m] (split at seams).
    """

    t: FloatArray
    ply: IntArray
    course: IntArray
    tow: IntArray
    add: NDArray[np.bool_]
    s: FloatArray
    laid: FloatArray


def tow_events(program: PartProgram, tows: Sequence[TowSegments]) -> TowEvents:
    """Add and cut every tow segment of every ply where the nip passes its ends.

    Args:
        program: The part program.
        tows: Per ply (by index), its laid tow segments (arc lengths on their courses).
    """
    rows: list[tuple[float, int, int, int, bool, float]] = []
    laid: list[tuple[int, int, int, float, float]] = []
    for span in program.layups:
        seg = tows[span.ply]
        s = program.s[span.row0 : span.row1]
        t = program.t[span.row0 : span.row1]
        lo, hi = float(s.min()), float(s.max())
        order = np.argsort(s)
        for k in np.flatnonzero(seg.course == span.course):
            a, b = max(float(seg.s_start[k]), lo), min(float(seg.s_end[k]), hi)
            if b <= a:
                continue
            ta, tb = np.interp([a, b], s[order], t[order])
            first, second = ((ta, a), (tb, b)) if ta <= tb else ((tb, b), (ta, a))
            tow = int(seg.tow[k])
            rows.append((first[0], span.ply, span.course, tow, True, first[1]))
            rows.append((second[0], span.ply, span.course, tow, False, second[1]))
            laid.append((span.ply, span.course, tow, a, b))
    rows.sort(key=lambda r: (r[0], not r[4], r[3]))
    cols: list[tuple[object, ...]] = list(zip(*rows, strict=True)) if rows else [()] * 6
    return TowEvents(
        np.array(cols[0], dtype=float),
        np.array(cols[1], dtype=np.int64),
        np.array(cols[2], dtype=np.int64),
        np.array(cols[3], dtype=np.int64),
        np.array(cols[4], dtype=bool),
        np.array(cols[5], dtype=float),
        np.array(sorted(laid), dtype=float).reshape(-1, 5),
    )


def _concatenate(b: _Builder, h: float) -> PartProgram:
    q = np.vstack([p[0] for p in b.parts])
    n = [len(p[0]) for p in b.parts]
    return PartProgram(
        t=np.arange(len(q), dtype=np.float64) * h,
        q=q,
        ply=np.repeat([p[1] for p in b.parts], n).astype(np.int64),
        course=np.repeat([p[2] for p in b.parts], n).astype(np.int64),
        phase=np.repeat([p[3] for p in b.parts], n).astype(np.int8),
        s=np.concatenate([p[4] for p in b.parts]),
        standoff=np.concatenate([p[5] for p in b.parts]),
        timestep=h,
        layups=tuple(b.layups),
    )
