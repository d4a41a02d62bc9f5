"""Ways to lay one course: direction, wrist-branch segments and self-motion offsets.

A course may be laid from either end: laid backwards, the poses run from the
last to the first and the head is turned 180 deg about z_T (x_T and y_T
negated), a different self-motion manifold. Where no single wrist branch
covers the course (mid-duct hoops; -45 deg courses crossing the seam at
wrist1 = +-90 deg, README "Limits of this cell"), the course is split into
segments at the branch seams: every tow is cut where one segment ends and
added again where the next starts, one course sample on (the first pose the
other branch reaches), and the head changes branch off the part in between.

Each segment is planned by :func:`afpsim.planning.planner.plan_course` (the global DP
through the manifold). Its route can then be moved along the self-motion by
a constant mandrel offset (every other joint from the closed form, so the tool
path is unchanged) and re-timed; the sequencer picks among these offsets the
start and end nodes that shorten the transits. Everything here is a pure
function of its arguments, so a pool or Ray gives the serial result.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from afpsim.config import Config
from afpsim.errors import InfeasiblePathError
from afpsim.machine import Machine
from afpsim.paths import Course
from afpsim.planning.diagnose import feasible_nodes
from afpsim.planning.manifold import ClosedFormIK
from afpsim.planning.planner import Plan, course_poses, parameterize, plan_course, psi_grid
from afpsim.planning.selection import NW

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class Segment:
    """One lay-up without a stop: a plan on (a stretch of) a course, in one direction.

    Attributes:
        plan: The plan; its course is the stretch as laid (reversed if laid backwards).
        s_first: Course arc length where the segment's lay-up starts [m].
        sign: +1 laid along the course's arc length, -1 against it.
    """

    plan: Plan

    s_first: float
    sign: float

    def course_s(self, s_plan: FloatArray) -> FloatArray:
        """Course arc length [m] of plan arc lengths (the plan's own course starts at 0 or at the stretch)."""
        out: FloatArray = self.s_first + self.sign * (np.asarray(s_plan) - self.plan.course.arc_length[0])
        return out

    @property
    def s_range(self) -> tuple[float, float]:
        """``(low, high)`` course arc lengths covered [m]."""
        a = self.course_s(self.plan.course.arc_length[[0, -1]])
        return float(min(a)), float(max(a))


@dataclass(frozen=True)
class Option:
    """One way to lay a course: direction, self-motion offset and its segments.

    Attributes:
        ply, course: Which course.
        reverse: Laid from its end to its start.
        offset_rad: Constant mandrel offset along the self-motion added to the DP route [rad].
        segments: Lay-ups in lay order (more than one where a seam splits the course).
    """

    ply: int
    course: int
    reverse: bool
    offset_rad: float
    segments: tuple[Segment, ...]

    @property
    def q_start(self) -> FloatArray:
        return self.segments[0].plan.trajectory.q[0]

    @property
    def q_end(self) -> FloatArray:
        return self.segments[-1].plan.trajectory.q[-1]

    @property
    def layup_time_s(self) -> float:
        return float(sum(seg.plan.trajectory.duration for seg in self.segments))


@dataclass(frozen=True)
class CourseOptions:
    """The outcome of planning one course in one direction.

    Attributes:
        ply, course, reverse: Which.
        options: One per feasible self-motion offset (the DP route's own first), empty on failure.
        error: Why the course cannot be laid this way (one line with interval and blocker), else None.
        seams: Course arc lengths [m] where a segment ends, one per seam.
    """

    ply: int
    course: int
    reverse: bool
    options: tuple[Option, ...]
    error: str | None
    seams: tuple[float, ...] = ()


def reversed_course(course: Course) -> Course:
    """The course laid from its last sample to its first, head turned 180 deg about z_T."""
    arc = course.arc_length
    flip = np.diag([-1.0, -1.0, 1.0])
    R = course.R_mandrel_tcp[::-1] @ flip
    quat = course.quat_wxyz[::-1]
    # a half turn about z_T: q * (0, 0, 0, 1)
    quat_rev = np.column_stack([-quat[:, 3], quat[:, 2], -quat[:, 1], quat[:, 0]])
    return _frozen_replace(
        course,
        arc_length=arc[-1] - arc[::-1],
        s=course.s[::-1],
        phi=course.phi[::-1],
        alpha=course.alpha[::-1] + math.pi,
        p_mandrel_tcp=course.p_mandrel_tcp[::-1],
        R_mandrel_tcp=R,
        quat_wxyz=quat_rev * np.where(quat_rev[:1, :1] < 0.0, -1.0, 1.0),
        kappa_g=-course.kappa_g[::-1],
        p_mandrel_left=course.p_mandrel_right[::-1],
        p_mandrel_right=course.p_mandrel_left[::-1],
        sphi_left=course.sphi_right[::-1],
        sphi_right=course.sphi_left[::-1],
    )


def sub_course(course: Course, i0: int, i1: int) -> Course:
    """Samples ``i0..i1`` (inclusive) of a course, arc lengths kept."""
    k = slice(i0, i1 + 1)
    names = (
        "arc_length",
        "s",
        "phi",
        "alpha",
        "p_mandrel_tcp",
        "R_mandrel_tcp",
        "quat_wxyz",
        "kappa_g",
        "p_mandrel_left",
        "p_mandrel_right",
        "sphi_left",
        "sphi_right",
    )
    fields = {n: getattr(course, n)[k] for n in names}
    return _frozen_replace(course, length_m=float(course.arc_length[i1] - course.arc_length[i0]), **fields)


def _frozen_replace(course: Course, **changes: object) -> Course:
    for key, value in changes.items():
        if isinstance(value, np.ndarray):
            a = np.ascontiguousarray(value, dtype=float)
            a.setflags(write=False)
            changes[key] = a
    return dataclasses.replace(course, **changes)  # type: ignore[arg-type]


def branch_runs(cfg: Config, machine: Machine, course: Course) -> list[tuple[int, int]]:
    """Sample ranges ``(i0, i1)`` that one wrist branch covers, greedy longest first, in course order.

    One range when a single branch covers the whole course. Raises
    :class:`InfeasiblePathError` (through the planner's diagnosis) when a
    pose has no solution on either branch.

    Every ``psi_samples // coarse_psi_samples``-th angle of the grid is tried
    first: a branch feasible somewhere on that subset at every sample is so on
    the whole grid, which gives the one-range answer at an eighth of the cost;
    only a course that subset does not cover gets the whole grid.
    """
    T = course_poses(course)
    grid = psi_grid(cfg.plan.psi_samples)
    coarse = branch_cover(cfg, machine, T, grid[:: max(1, cfg.plan.psi_samples // cfg.plan.coarse_psi_samples)])
    n = course.n_samples
    if coarse.all(axis=1).any():
        return [(0, n - 1)]
    return greedy_runs(branch_cover(cfg, machine, T, grid))


def greedy_runs(cover: BoolArray) -> list[tuple[int, int]]:
    """Sample ranges ``(i0, i1)`` from a branch cover ``(2, N)`` (branch b feasible somewhere at sample i):
    from each start the branch that reaches farthest, in course order; ``[(0, N - 1)]`` where a sample has
    neither (the planner's diagnosis then names it)."""
    n = cover.shape[1]
    runs: list[tuple[int, int]] = []
    i = 0
    while i < n:
        reach = []
        for b in range(2):
            j = i
            while j < n and cover[b, j]:
                j += 1
            reach.append(j)
        j = max(reach)
        if j == i:
            return [(0, n - 1)]  # no branch here: let the planner diagnose the whole course
        runs.append((i, j - 1))
        i = j
    return runs


def branch_cover(cfg: Config, machine: Machine, T: FloatArray, psi: FloatArray) -> NDArray[np.bool_]:
    """Whether each wrist branch is feasible at some angle of ``psi`` [rad], ``(2, N)`` for poses ``(N, 4, 4)``."""
    sol, feasible = ClosedFormIK(machine).manifold(T, psi)
    feasible = feasible_nodes(sol, feasible, cfg.plan.min_sin_theta6)
    return np.stack([feasible[:NW].any(axis=(0, 2)), feasible[NW:].any(axis=(0, 2))])


def route_branch(plan: Plan) -> NDArray[np.int64]:
    """The wrist branch of every course sample of a DP plan, ``(N,)``: its stage's, as the refinement solved it."""
    if plan.route is None or plan.route_index is None:
        raise ValueError("a plan without a DP route has no branch per stage")
    stage = np.searchsorted(plan.route_index, np.arange(plan.course.n_samples), side="right") - 1
    out: NDArray[np.int64] = plan.route.branch[np.clip(stage, 0, None)]
    return out


def shifted(cfg: Config, machine: Machine, plan: Plan, offset: float) -> Plan | None:
    """The plan moved along the self-motion by a constant mandrel offset [rad], re-timed; None if infeasible.

    Every sample stays on the branch the plan's route gives it; one closed-form
    solve at the moved angles gives the other joints.
    """
    if offset == 0.0:
        return plan
    q = ClosedFormIK(machine).solve_slot(
        course_poses(plan.course), plan.q[:, 0] + offset, route_branch(plan), plan.q[:, 6]
    )
    sin6 = np.abs(np.sin(q[:, 5]))
    if np.any((q < machine.lower) | (q > machine.upper)) or np.any(sin6 < cfg.plan.min_sin_theta6):
        return None
    if np.any(np.abs(np.diff(q[:, 4:7], axis=0)) > 0.5):
        return None
    try:
        traj = parameterize(cfg, machine, plan.course, q)
    except InfeasiblePathError:
        return None
    metrics = dataclasses.replace(plan.metrics, layup_time_s=float(traj.duration))
    return dataclasses.replace(plan, q=q, sin_theta6=sin6, trajectory=traj, metrics=metrics)


def plan_options(
    cfg: Config,
    machine: Machine,
    course: Course,
    *,
    ply: int,
    index: int,
    reverse: bool,
    offsets_rad: tuple[float, ...],
) -> CourseOptions:
    """Plan one course in one direction: seam segments, then each self-motion offset.

    Args:
        cfg: Configuration (planner, process, sim).
        machine: The cell (continuous mandrel where the part asks for it).
        course: The course as the ply defines it.
        ply, index: Its ply and course number (for the result).
        reverse: Lay it from its end.
        offsets_rad: Self-motion offsets to try [rad]; 0 is always tried first.
    """
    laid = reversed_course(course) if reverse else course
    runs = branch_runs(cfg, machine, laid)
    plans = []
    for i0, i1 in runs:
        part = laid if len(runs) == 1 else sub_course(laid, i0, i1)
        try:
            # the figures' manifold map stays behind: it would be most of what a worker sends back
            plans.append(dataclasses.replace(plan_course(cfg, machine, part), manifold_map=None, tightest=None))
        except InfeasiblePathError as exc:
            return CourseOptions(ply, index, reverse, (), str(exc).splitlines()[0])
    last = float(course.arc_length[-1])
    seams = tuple(float(last - laid.arc_length[i1] if reverse else laid.arc_length[i1]) for _, i1 in runs[:-1])
    options = []
    for offset in (0.0, *(o for o in offsets_rad if o != 0.0)):
        moved = [shifted(cfg, machine, p, offset) for p in plans]
        if any(m is None for m in moved):
            continue
        segments = tuple(
            Segment(
                m,
                last - float(m.course.arc_length[0]) if reverse else float(m.course.arc_length[0]),
                -1.0 if reverse else 1.0,
            )
            for m in moved
            if m is not None
        )
        options.append(Option(ply, index, reverse, offset, segments))
    return CourseOptions(ply, index, reverse, tuple(options), None, seams)
