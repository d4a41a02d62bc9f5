"""Sequencing the courses of a ply: order, direction and self-motion start, by dynamic programming.

The ply's time is its lay-up plus its transits (retract, joint move, approach,
settle: :mod:`afpsim.planning.transit`). The tows laid do not depend on the
order, so the sequencer is free to choose:

- the order: a chain round the ply (the courses of a rotational ply are
  neighbours by index), started at any course and run either way round;
- for each course, an :class:`~afpsim.planning.segments.Option`: its
  direction (``part.bidirectional``) and the self-motion offset of its route,
  which sets the joint vector (the manifold node) where it starts and ends.

For every chain a DP over the courses, with the option (so the end node) as
the state, gives the cheapest options; the best chain wins. The DP prices
every candidate transit by the roller screen alone
(:func:`~afpsim.planning.transit.transit_bounds`: the direct move where the
roller clears it, else the fastest height of the safe retract), vectorised
over the pairs; the transits (and seams) it picks are then planned with every
body checked, their true times replace the bounds, and the DP runs again
until every transit it picks is a checked one (lazy evaluation). Exact while
the screen is a lower bound of the checked transit: it refuses only moves
the all-body check refuses too, and a safe retract is never faster than the
direct move (it adds legs) nor than the fastest of its heights. Only the
picks get the all-body check (tests/test_part_sequencing.py compares with
every candidate checked).

The naive order for comparison: course index order, every course laid
forwards on the DP route chosen for it alone (offset 0).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from afpsim.machine import Machine
from afpsim.planning.segments import Option, Segment
from afpsim.planning.transit import (
    PartEnvelope,
    Standoff,
    Transit,
    TransitLimits,
    plan_transit,
    transit_bound,
    transit_bounds,
)

FloatArray = NDArray[np.float64]
_MAX_ROUNDS = 400


@dataclass(frozen=True)
class PlySequence:
    """How one ply is laid.

    Attributes:
        ply: Ply index.
        picks: The options in lay order.
        entry: The transit from the previous ply's last course (None for the first ply).
        transits: Transits between consecutive picks, ``len(picks) - 1``.
        seams: Per pick, the transits between its segments (wrist-branch seams).
        method: ``"dp"`` or ``"naive"``.
    """

    ply: int
    picks: tuple[Option, ...]
    entry: Transit | None
    transits: tuple[Transit, ...]
    seams: tuple[tuple[Transit, ...], ...]
    method: str

    @property
    def layup_time_s(self) -> float:
        return float(sum(p.layup_time_s for p in self.picks))

    @property
    def transit_time_s(self) -> float:
        """Every transit of the ply: entry, between courses and at seams [s]."""
        between = sum(t.duration for t in self.transits) + sum(t.duration for s in self.seams for t in s)
        return float(between + (self.entry.duration if self.entry is not None else 0.0))

    @property
    def total_time_s(self) -> float:
        return self.layup_time_s + self.transit_time_s

    @property
    def transits_all(self) -> tuple[Transit, ...]:
        """Every transit of the ply: the entry, those between courses, the seams."""
        head = (self.entry,) if self.entry is not None else ()
        return head + self.transits + tuple(t for s in self.seams for t in s)

    @property
    def move_time_s(self) -> float:
        """The joint moves of all transits, without the fixed retract, approach and settle [s]."""
        return float(sum(t.move_time_s for t in self.transits_all))


def chains(n: int) -> list[list[int]]:
    """Orders round a ply of n courses: every start, both ways round (one order for n = 1)."""
    if n == 1:
        return [[0]]
    return [[(r + step * k) % n for k in range(n)] for r in range(n) for step in (1, -1)]


class _Pricer:
    """Transit times between options: screened bounds, replaced by checked transits once planned.

    Every pair the DP looks at is priced at once by
    :func:`~afpsim.planning.transit.transit_bounds` (the roller's verdict on the
    direct move and, where it blocks it, the fastest safe retract: a lower
    bound of the checked transit, no all-body check); :meth:`transit` plans a
    pair with every body checked and puts its true time in place. The seams of
    an option (its own transits) are priced the same way and checked once picked.
    """

    def __init__(self, machine: Machine, envelope: PartEnvelope, limits: TransitLimits) -> None:
        self.machine, self.envelope, self.limits = machine, envelope, limits
        self.checked: dict[tuple[int, int], Transit] = {}
        self._end: dict[int, Standoff] = {}
        self._start: dict[int, Standoff] = {}
        self._seams: dict[int, tuple[Transit, ...]] = {}
        self._seam_bounds: dict[int, float] = {}
        self._mats: dict[tuple[int, int], tuple[FloatArray, dict[int, int], dict[int, int], object]] = {}
        self._own: dict[int, tuple[FloatArray, list[Option]]] = {}
        self._alone: dict[int, list[Option]] = {}

    def _standoff(self, cache: dict[int, Standoff], o: Option, q: FloatArray) -> Standoff:
        if id(o) not in cache:
            cache[id(o)] = Standoff.of(self.machine, self.envelope, q, self.limits)
        return cache[id(o)]

    def matrix(self, a: Sequence[Option], b: Sequence[Option]) -> FloatArray:
        """Transit times ``(len(a), len(b))`` [s]: checked where planned, the screened bound otherwise.

        Kept per pair of option lists and updated in place as transits are checked.
        """
        key = (id(a), id(b))
        if key in self._mats:
            return self._mats[key][0]
        ends = [self._standoff(self._end, o, o.q_end) for o in a]
        starts = [self._standoff(self._start, o, o.q_start) for o in b]
        out = transit_bounds(self.machine, self.envelope, ends, starts, self.limits)
        pos_a = {id(o): i for i, o in enumerate(a)}
        pos_b = {id(o): j for j, o in enumerate(b)}
        for (ka, kb), tr in self.checked.items():
            if ka in pos_a and kb in pos_b:
                out[pos_a[ka], pos_b[kb]] = tr.duration
        self._mats[key] = (out, pos_a, pos_b, (a, b))
        return out

    def transit(self, a: Option, b: Option) -> Transit:
        """The pair's transit, every body checked (planned once)."""
        key = (id(a), id(b))
        if key not in self.checked:
            self.checked[key] = tr = plan_transit(self.machine, self.envelope, a.q_end, b.q_start, self.limits)
            for out, pos_a, pos_b, _ in self._mats.values():
                if key[0] in pos_a and key[1] in pos_b:
                    out[pos_a[key[0]], pos_b[key[1]]] = tr.duration
        return self.checked[key]

    def seams_checked(self, o: Option) -> bool:
        return id(o) in self._seams or len(o.segments) < 2

    def seams(self, o: Option) -> tuple[Transit, ...]:
        """The transits between an option's segments, every body checked (its own cost updated)."""
        if id(o) not in self._seams:
            self._seams[id(o)] = tuple(
                plan_transit(self.machine, self.envelope, s.plan.trajectory.q[-1], n.plan.trajectory.q[0], self.limits)
                for s, n in self._seam_pairs(o)
            )
            for costs, options in self._own.values():
                for i, other in enumerate(options):
                    if other is o:
                        costs[i] = self.own_cost(o)
        return self._seams[id(o)]

    @staticmethod
    def _seam_pairs(o: Option) -> list[tuple[Segment, Segment]]:
        return list(zip(o.segments[:-1], o.segments[1:], strict=True))

    def own_cost(self, o: Option) -> float:
        """Lay-up plus the seams [s]: checked ones once planned, else their screened bounds."""
        if id(o) in self._seams:
            return o.layup_time_s + sum(t.duration for t in self._seams[id(o)])
        if id(o) not in self._seam_bounds:
            self._seam_bounds[id(o)] = sum(
                transit_bound(self.machine, self.envelope, s.plan.trajectory.q[-1], n.plan.trajectory.q[0], self.limits)
                for s, n in self._seam_pairs(o)
            )
        return o.layup_time_s + self._seam_bounds[id(o)]

    def alone(self, o: Option) -> list[Option]:
        """A one-option list that stays the same object (the matrix cache is keyed by list)."""
        return self._alone.setdefault(id(o), [o])

    def own_costs(self, options: Sequence[Option]) -> FloatArray:
        """Lay-up plus seam transits of every option of a list [s] (kept per list, updated as seams are checked)."""
        if id(options) not in self._own:
            self._own[id(options)] = (np.array([self.own_cost(o) for o in options]), list(options))
        return self._own[id(options)][0]


def _chain_dp(
    pricer: _Pricer, order: list[int], options: Sequence[Sequence[Option]], before: Option | None
) -> tuple[float, list[Option]]:
    """Cheapest options along one order: DP with the option (its end node) as the state."""
    first = options[order[0]]
    cost = pricer.own_costs(first).copy()
    if before is not None:
        cost = cost + pricer.matrix(pricer.alone(before), first)[0]
    back: list[NDArray[np.int64]] = []
    for prev_c, c in zip(order[:-1], order[1:], strict=True):
        step = cost[:, None] + pricer.matrix(options[prev_c], options[c])
        arg = np.argmin(step, axis=0)
        back.append(arg)
        cost = step[arg, np.arange(step.shape[1])] + pricer.own_costs(options[c])
    k = int(np.argmin(cost))
    total = float(cost[k])
    picks_idx = [k]
    for arg in reversed(back):
        picks_idx.append(int(arg[picks_idx[-1]]))
    picks_idx.reverse()
    return total, [options[c][i] for c, i in zip(order, picks_idx, strict=True)]


def _best_chain(
    pricer: _Pricer, options: Sequence[Sequence[Option]], before: Option | None
) -> tuple[float, list[Option]]:
    """The cheapest of :func:`_chain_dp` over every order of :func:`chains` (the first of equals).

    The same DP, run for every start of one direction at once: the options
    padded to the longest list with infinite costs, the transit matrices
    stacked ``(n, K, K)``; the sums are :func:`_chain_dp`'s, so are the result and its ties.
    """
    n = len(options)
    if n == 1:
        return _chain_dp(pricer, [0], options, before)
    sizes = [len(o) for o in options]
    K = max(sizes)
    own = np.full((n, K), np.inf)
    start = np.full((n, K), np.inf)
    for c, opts in enumerate(options):
        own[c, : sizes[c]] = pricer.own_costs(opts)
        first = own[c, : sizes[c]]
        start[c, : sizes[c]] = first if before is None else first + pricer.matrix(pricer.alone(before), opts)[0]
    r = np.arange(n)
    found: dict[tuple[int, int], float] = {}
    backs: dict[int, list[NDArray[np.int64]]] = {}
    ends: dict[int, NDArray[np.int64]] = {}
    for step in (1, -1):
        M = np.full((n, K, K), np.inf)  # M[c]: from course c to the next one along this direction
        for c in range(n):
            nxt = (c + step) % n
            M[c, : sizes[c], : sizes[nxt]] = pricer.matrix(options[c], options[nxt])
        cost = start.copy()
        backs[step] = []
        for k in range(1, n):
            trial = cost[:, :, None] + M[(r + step * (k - 1)) % n]  # (start, from, to)
            arg = np.argmin(trial, axis=1)
            backs[step].append(arg)
            cost = np.take_along_axis(trial, arg[:, None, :], axis=1)[:, 0, :] + own[(r + step * k) % n]
        ends[step] = np.argmin(cost, axis=1)
        for s0 in range(n):
            found[(s0, step)] = float(cost[s0, ends[step][s0]])
    # the first of equals in the order of chains(): every start, forwards then backwards
    s0, step = min(((s, d) for s in range(n) for d in (1, -1)), key=lambda sd: found[sd])
    idx = [int(ends[step][s0])]
    for arg in reversed(backs[step]):
        idx.append(int(arg[s0, idx[-1]]))
    idx.reverse()
    order = [(s0 + step * k) % n for k in range(n)]
    return found[(s0, step)], [options[c][i] for c, i in zip(order, idx, strict=True)]


def _assemble(pricer: _Pricer, ply: int, picks: list[Option], before: Option | None, method: str) -> PlySequence:
    entry = pricer.transit(before, picks[0]) if before is not None else None
    transits = tuple(pricer.transit(a, b) for a, b in zip(picks[:-1], picks[1:], strict=True))
    return PlySequence(ply, tuple(picks), entry, transits, tuple(pricer.seams(o) for o in picks), method)


def sequence_ply(
    machine: Machine,
    envelope: PartEnvelope,
    limits: TransitLimits,
    ply: int,
    options: Sequence[Sequence[Option]],
    before: Option | None = None,
    method: str = "dp",
) -> PlySequence:
    """How to lay a ply: the fastest found by the chain DP with checked transits, or the naive order.

    Args:
        machine: The cell.
        envelope: The part, for the transits' clearance.
        limits: Transit limits.
        ply: Ply index.
        options: Per course (by index), its options (directions x offsets); none empty.
        before: The previous ply's last option, whose end the first transit starts from.
        method: ``"dp"``, or ``"naive"``: course index order, each course forwards on
            its own DP route (offset 0) where it has one.
    """
    pricer = _Pricer(machine, envelope, limits)
    if method == "naive":
        plain = [[o for o in opts if not o.reverse and o.offset_rad == 0.0] or list(opts) for opts in options]
        return _assemble(pricer, ply, [p[0] for p in plain], before, "naive")
    for _ in range(_MAX_ROUNDS):
        picks = _best_chain(pricer, options, before)[1]
        pairs = ([(before, picks[0])] if before is not None else []) + list(zip(picks[:-1], picks[1:], strict=True))
        fresh = [(a, b) for a, b in pairs if (id(a), id(b)) not in pricer.checked]
        seams = [o for o in picks if not pricer.seams_checked(o)]
        for a, b in fresh:
            pricer.transit(a, b)
        for o in seams:
            pricer.seams(o)
        if not fresh and not seams:
            break
    return _assemble(pricer, ply, picks, before, "dp")
