"""Topology of the feasible self-motion set: the paper's eq. 4, f^-1(p) = U_i M_i(psi).

For one tool pose the inverse kinematics is a union of disjoint 1-dimensional
manifolds, each parameterized by the mandrel angle psi. Within the joint
limits (and the planner's singularity floor) every manifold breaks into
arcs; an arc is a *feasible component*: the cell can move along it without
leaving the pose, and can never pass from one component to another without
leaving it. The planner's route picks one component per pose.

The closed form's slots (branch b, wrist3 wrap k) are not curves: the
closed-form wrist3 is an atan2 in [-pi, pi], so slot k jumps by 2 pi where
theta7 crosses +-pi, and the continuous curve goes on in slot k +- 1. The
components are therefore traced on *lifted* curves: wrist3 of branch b
unwrapped along psi, ``u_b(psi) + 2 pi L`` for every integer L, each one a
continuous curve in joint space. A run of feasible grid samples on a lifted
curve is one component; a run also ends where wrist1 or wrist2 jumps (their
atan2 cut) so no component holds a discontinuity.

With Table 1's mandrel (+-180 deg) q1 = -pi and q1 = +pi are different joint
values, so the grid's two ends do not join. With the continuous mandrel
(``machine.continuous_mandrel``) the feasible set repeats every 2 pi of q1 and
components are counted per period: the run that ends at psi -> pi on lift L
goes on at psi = -pi on lift L + W_b, W_b the winding number of wrist3 over
one turn (the periodicity of ``tests/test_periodicity.py``). No component
closes on itself: one turn of the mandrel is the non-contractible loop of
SO(3), so the windings of wrist1 and wrist3 over it add up to an odd number;
wrist3 at W_b = 0 means wrist1 winds, which its range (under one turn)
cannot follow. Every component is an arc, and counting the arcs' starts
counts the components.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from afpsim.intervals import true_runs
from afpsim.planning.manifold import WRAPS, IKSolutions

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Component:
    """One feasible component of one pose's self-motion set.

    Attributes:
        branch: Wrist branch index, 0 for b = +1, 1 for b = -1.
        wrap: The closed-form slot's wrist3 wrap k at the component's first sample.
        psi_start, psi_end: Mandrel angles of its first and last grid sample [rad];
            with the continuous mandrel a component that runs on past +pi ends
            beyond it (``psi_end > pi``).
        samples: Grid samples it covers.
    """

    branch: int
    wrap: int
    psi_start: float
    psi_end: float
    samples: int

    def interval(self) -> ComponentInterval:
        """Its report form (degrees)."""
        return ComponentInterval(
            "b=+1" if self.branch == 0 else "b=-1",
            self.wrap,
            math.degrees(self.psi_start),
            math.degrees(self.psi_end),
            self.samples,
        )


@dataclass(frozen=True)
class ComponentInterval:
    """A component as ``report.json`` gives it: branch, wrap at its start, psi interval [deg], samples."""

    branch: str
    wrap: int
    psi_start_deg: float
    psi_end_deg: float
    samples: int


@dataclass(frozen=True)
class TopologySegment:
    """A stretch of the course with a constant component count, and its first pose's components."""

    first_index: int
    last_index: int
    s_from_m: float
    s_to_m: float
    components: int
    intervals_at_first_pose: list[ComponentInterval]


@dataclass(frozen=True)
class TopologyReport:
    """``report.json`` ``plan.topology``: disjoint feasible components per pose (eq. 4)."""

    definition: str
    components_min: int
    components_max: int
    components_per_pose: list[int]
    segments: list[TopologySegment]


@dataclass(frozen=True)
class LiftedCurves:
    """Feasibility of every pose's lifted curves.

    Attributes:
        feasible: ``(2, n_lifts, N, M)``: lift ``L = lifts[l]`` of branch b feasible at each sample.
        lifts: The lift indices L, ``(n_lifts,)``.
        offset: Unwrapped wrist3 minus the closed-form wrist3 of slot k = 0, in turns,
            ``(2, N, M)``: lift L sits on slot ``k = offset + L``.
        continuous: ``(2, N, M - 1)``: no wrist1/wrist2 jump between samples i and i + 1.
        winding: wrist3's winding number over one turn of psi, per branch and pose, ``(2, N)``.
        seam: ``(2, N)``: no wrist1/wrist2 jump between the last sample and the first.
    """

    feasible: BoolArray
    lifts: IntArray
    offset: NDArray[np.int8]
    continuous: BoolArray
    winding: IntArray
    seam: BoolArray


def _branch(sol: IKSolutions, b: int, j: int) -> FloatArray:
    """Closed-form wrist joint j (0..2) of branch b, ``(N, M)``, in [-pi, pi]."""
    w = sol.wrist[j]
    if b == 0:
        return w
    out: FloatArray = -w if j == 1 else w - np.copysign(math.pi, w)
    return out


def _take(sol: IKSolutions, idx: IntArray) -> IKSolutions:
    """The solutions of a subset of poses (one shared psi grid)."""
    return IKSolutions(sol.psi, sol.gantry[:, idx], sol.wrist[:, idx], sol.sin_theta6[idx], sol.lower, sol.upper)


def _jumps(sol: IKSolutions) -> tuple[BoolArray, BoolArray]:
    """Where wrist1 or wrist2 jump by their atan2 cut, ``(2, N, M - 1)`` and across the seam ``(2, N)``.

    Only a joint whose range reaches +-pi can be feasible on both sides of a
    cut; for Table 1's wrist (+-90, +-110 deg) both are all True without a look.
    """
    N, M = sol.sin_theta6.shape
    cont, seam = np.ones((2, N, M - 1), dtype=bool), np.ones((2, N), dtype=bool)
    for j in (0, 1):
        if sol.lower[4 + j] > -math.pi and sol.upper[4 + j] < math.pi:
            continue
        for b in range(2):
            w = _branch(sol, b, j)
            cont[b] &= np.abs(np.diff(w, axis=-1)) < math.pi
            seam[b] &= np.abs(w[:, 0] - w[:, -1]) < math.pi
    return cont, seam


def lifted_curves(sol: IKSolutions, feasible: BoolArray) -> LiftedCurves:
    """The continuous self-motion curves of every pose and where they are feasible.

    Args:
        sol: Closed-form solutions on a periodic grid psi ``(M,)`` over one turn.
        feasible: Slot feasibility ``(N_SLOTS, N, M)`` (joint limits, and the
            singularity floor if the caller applies one).
    """
    nw = len(WRAPS)
    offsets, winding = [], []
    for b in range(2):
        w3 = _branch(sol, b, 2)
        turns = np.cumsum(np.rint(np.diff(w3, axis=-1) / TWO_PI), axis=-1)
        off = np.zeros(w3.shape, dtype=np.int8)
        off[:, 1:] = -turns
        offsets.append(off)
        winding.append(off[:, -1].astype(np.int64) - np.rint((w3[:, 0] - w3[:, -1]) / TWO_PI).astype(np.int64))
    offset = np.stack(offsets)
    lifts = np.arange(-int(offset.max()) + WRAPS[0], -int(offset.min()) + WRAPS[-1] + 1)
    lifted = np.zeros((2, len(lifts)) + offset.shape[1:], dtype=bool)
    for b in range(2):
        for li, L in enumerate(lifts):
            for ki, k in enumerate(WRAPS):
                lifted[b, li] |= feasible[b * nw + ki] & (offset[b] == k - L)
    cont, seam = _jumps(sol)
    return LiftedCurves(lifted, lifts, offset, cont, np.stack(winding), seam)


def _crossings(sol: IKSolutions, periodic: bool) -> NDArray[np.int8]:
    """Slot shift of the continuous wrist3 curve between neighbouring samples, ``(2, N, M')``.

    Entry i is +1 where the closed-form wrist3 of a branch jumps down by 2 pi
    between samples i and i + 1 (the curve goes on in slot k + 1), -1 where it
    jumps up, 0 elsewhere; ``M' = M`` with the seam (sample M - 1 to sample 0)
    last when ``periodic``, else ``M - 1``.
    """
    out = []
    for b in range(2):
        w = _branch(sol, b, 2)
        step = np.diff(np.concatenate([w, w[:, :1]], axis=1) if periodic else w, axis=1)
        out.append((step < -math.pi).astype(np.int8) - (step > math.pi).astype(np.int8))
    return np.stack(out)


def component_counts(sol: IKSolutions, feasible: BoolArray, periodic: bool) -> IntArray:
    """Number of disjoint feasible components per pose, ``(N,)``, vectorised over the course.

    A component starts wherever a feasible sample's predecessor on the same
    continuous curve is infeasible. Slot by slot that is one shifted AND;
    only at the sparse samples where wrist3 crosses its atan2 cut (or wrist1/
    wrist2 theirs) is the predecessor in another slot (or absent).

    Args:
        sol: Closed-form solutions, one periodic grid psi ``(M,)``.
        feasible: ``(N_SLOTS, N, M)``.
        periodic: The continuous mandrel: count per 2 pi of q1.
    """
    nw = len(WRAPS)
    f = feasible.reshape((2, nw) + feasible.shape[1:])
    nxt = np.concatenate([f[..., 1:], f[..., :1]], axis=-1) if periodic else f[..., 1:]
    prev = f if periodic else f[..., :-1]
    starts = np.sum(nxt & ~prev, axis=(1, 3))  # (2, N)
    if not periodic:
        starts += np.sum(f[..., 0], axis=1)
    shift = _crossings(sol, periodic)
    cont, seam = _jumps(sol)
    broken = ~(np.concatenate([cont, seam[..., None]], axis=-1) if periodic else cont)
    bb, nn, ii = np.nonzero((shift != 0) | broken)
    if bb.size:
        jj = (ii + 1) % f.shape[-1]
        p_f, n_f = f[bb, :, nn, ii], f[bb, :, nn, jj]  # (P, nw) before and after the step
        starts_wrong = np.sum(n_f & ~p_f, axis=1)
        d = shift[bb, nn, ii].astype(np.int64)[:, None]
        src = np.arange(nw)[None, :] - d  # slot each curve at sample i + 1 came from
        came = np.take_along_axis(p_f, np.clip(src, 0, nw - 1), axis=1) & (src >= 0) & (src < nw)
        came &= ~broken[bb, nn, ii][:, None]
        np.add.at(starts, (bb, nn), np.sum(n_f & ~came, axis=1) - starts_wrong)
    return np.asarray(starts.sum(axis=0), dtype=np.int64)


def pose_components(psi: FloatArray, curves: LiftedCurves, pose: int, periodic: bool) -> list[Component]:
    """The components of one pose with their psi intervals, sorted by (branch, psi_start, wrap).

    Scalar over the runs of one pose (a handful); the counts of a whole course
    come vectorised from :func:`component_counts`.
    """
    M = psi.size
    step = float(psi[1] - psi[0]) if M > 1 else 0.0
    runs: list[tuple[int, int, int, int]] = []  # (branch, lift index, first sample, last sample)
    for b in range(2):
        for li in range(len(curves.lifts)):
            for a, e in true_runs(curves.feasible[b, li, pose]):
                jumps = (np.flatnonzero(~curves.continuous[b, pose, a:e]) + a).tolist()  # between i and i + 1
                runs.extend((b, li, i0, i1) for i0, i1 in zip([a, *(j + 1 for j in jumps)], [*jumps, e], strict=True))
    starts_at_0 = {(r[0], r[1]): r for r in runs if r[2] == 0}
    nxt: dict[tuple[int, int, int, int], tuple[int, int, int, int]] = {}
    if periodic:
        for r in runs:
            b, li, _, e = r
            target = starts_at_0.get((b, li + int(curves.winding[b, pose])))
            if e == M - 1 and target is not None and bool(curves.seam[b, pose]):
                nxt[r] = target
    continued = {t for r, t in nxt.items() if t != r}
    out: list[Component] = []
    for r in runs:
        if r in continued:
            continue
        b, li, a, e = r
        samples, tail = e - a + 1, r
        while tail in nxt and nxt[tail] != tail:
            tail = nxt[tail]
            samples += tail[3] - tail[2] + 1
        end = float(psi[a]) + (samples - 1) * step
        wrap = int(curves.offset[b, pose, a]) + int(curves.lifts[li])
        out.append(Component(b, wrap, float(psi[a]), end, samples))
    return sorted(out, key=lambda c: (c.branch, c.psi_start, c.wrap))


@dataclass(frozen=True)
class CourseTopology:
    """The feasible self-motion set's topology along a course.

    Attributes:
        counts: Disjoint feasible components per pose, ``(N,)``.
        periodic: Counted per 2 pi of q1 (continuous mandrel).
        segments: ``(first, last)`` pose index of every stretch with a constant count.
        components: The components of each segment's first pose.
        arc_length: Arc length of every pose [m], ``(N,)``.
    """

    counts: IntArray
    periodic: bool
    segments: tuple[tuple[int, int], ...]
    components: tuple[tuple[Component, ...], ...]
    arc_length: FloatArray

    def report(self) -> TopologyReport:
        """The ``topology`` field of the plan report."""
        s = self.arc_length
        where = "per 2 pi of the continuous mandrel" if self.periodic else "mandrel stops at +-180 deg"
        return TopologyReport(
            definition=f"disjoint feasible self-motion components per pose (paper eq. 4), {where}",
            components_min=int(self.counts.min()),
            components_max=int(self.counts.max()),
            components_per_pose=[int(c) for c in self.counts],
            segments=[
                TopologySegment(a, b, float(s[a]), float(s[b]), int(self.counts[a]), [c.interval() for c in comps])
                for (a, b), comps in zip(self.segments, self.components, strict=True)
            ],
        )


def course_topology(sol: IKSolutions, feasible: BoolArray, arc_length: FloatArray, periodic: bool) -> CourseTopology:
    """Components per pose of a course's manifold, vectorised over all poses.

    Args:
        sol: Closed-form solutions, ``psi`` one periodic grid ``(M,)``.
        feasible: ``(N_SLOTS, N, M)`` feasibility as the planner sees it.
        arc_length: ``(N,)`` [m].
        periodic: The continuous mandrel.
    """
    psi = np.asarray(sol.psi, dtype=float)
    if psi.ndim != 1:
        raise ValueError("course_topology needs one psi grid (M,) shared by all poses")
    counts = component_counts(sol, feasible, periodic)
    edges = np.flatnonzero(np.diff(counts)) + 1
    first = np.concatenate([[0], edges]).astype(int)
    last = np.concatenate([edges - 1, [counts.size - 1]]).astype(int)
    segments = tuple((int(a), int(b)) for a, b in zip(first, last, strict=True))
    first_poses = np.array([a for a, _ in segments])
    curves = lifted_curves(_take(sol, first_poses), feasible[:, first_poses])
    comps = tuple(tuple(pose_components(psi, curves, i, periodic)) for i in range(len(segments)))
    return CourseTopology(counts, periodic, segments, comps, np.asarray(arc_length, dtype=float))
