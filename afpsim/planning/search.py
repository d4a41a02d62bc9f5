"""Route search on the (DP stage x mandrel angle) grid, streamed by blocks of stages.

:func:`afpsim.planning.selection.banded_dp` holds the whole manifold of a
course in memory and visits every grid sample. Here the closed-form nodes are
computed block by block of stages (:class:`Layer`), fed to the same banded
recursion and dropped; what stays is one compact back-pointer per node (an
int16 code: source slot x band offset), O(stages x samples) small integers.

Two searches use the one kernel (:func:`layer_table`):

- :func:`full_search`: every sample of the grid at every stage (with the time
  weight 0 it returns the route of ``banded_dp``, node for node);
- :func:`coarse_to_fine`: the DP on a coarse grid (every sample), then on grids
  twice as fine, each only in a window of +-``window`` samples of the coarser
  level around the coarser route. The finest level's work is stages x window x
  band, so the search grows linearly with the grid instead of with its square.
  A window can cut off the global optimum where two far-apart corridors cost
  nearly the same; ``benchmarks/bench_search.py`` measures the loss against
  the full grid on the bench suite.

The recursion over the stages is sequential, which numpy does poorly (seven
calls a stage on a few thousand edges); its step is compiled
(:mod:`afpsim.planning.dp_kernel`, numba), held bit for bit to the vectorised
step the tests keep as its reference (``tests/dp_reference.py``).

Cost of an edge, as in :mod:`afpsim.planning.selection`: the weighted joint
travel plus ``time_weight`` x the time the slowest joint needs for the move at
its velocity limit, ``max_j |dq_j| / v_j`` [s].
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from afpsim._jit import plain
from afpsim.planning.dp_kernel import advance
from afpsim.planning.manifold import N_SLOTS, TWO_PI, WRAPS, ClosedFormIK
from afpsim.planning.selection import CostWeights, band_width, node_costs

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_NW = len(WRAPS)
BLOCK_EDGES = 1 << 18
"""Edges (stage steps x slots x band x samples) per block (at least 4 steps): the block's temporaries
stay in the L2 cache, and a window level's few hundred stages take a few blocks (measured on the
default course: 2^18 beats 2^16 by 1.1-1.5x at 720 and 2880 samples; 2^16 beat 2^21 by 1.5x at 2880)."""


@dataclass(frozen=True)
class Layer:
    """Closed-form nodes of consecutive DP stages on a window of the psi grid.

    Attributes:
        psi: Unwrapped mandrel angle of every node [rad], ``(n, C)``.
        gantry: Joints x, y, z [m], ``(3, n, C)``.
        bw: Wrist joints of both branches [rad], ``(2, 3, n, C)``.
        node: Node penalties, inf where infeasible, ``(N_SLOTS, n, C)``.
        lo: Global grid index of column 0 per stage (unwrapped) of each of the B windows side by side
            in the C columns (``C / B`` columns each), ``(n, B)``.
    """

    psi: FloatArray
    gantry: FloatArray
    bw: FloatArray
    node: FloatArray
    lo: IntArray


@dataclass(frozen=True)
class Grid:
    """A level of the search: M samples over one turn, ``psi_j = grid[j mod M] + 2 pi floor(j / M)``."""

    samples: int

    @cached_property
    def psi(self) -> FloatArray:
        return np.linspace(-math.pi, math.pi, self.samples, endpoint=False)

    @property
    def step(self) -> float:
        return TWO_PI / self.samples

    def at(self, j: IntArray) -> FloatArray:
        """Unwrapped angle of global indices ``j`` [rad]."""
        turns, jj = np.divmod(j, self.samples)
        out: FloatArray = self.psi[jj] + TWO_PI * turns
        return out


@dataclass(frozen=True)
class Problem:
    """What every search level reads.

    Attributes:
        ik: Closed form of the cell.
        cost: Node-penalty weights.
        v_max: Joint velocity limits ``(7,)``.
        weights: Joint-motion weights ``(7,)``.
        time_weight: Weight of the stage time [1/s].
        min_sin_theta6: Singularity floor of a feasible node.
        continuous: Mandrel without limits.
        penalty: Extra node penalty (the machine-part clearance, :mod:`afpsim.planning.clearance`)
            of nodes given by their course samples ``(n,)`` and unwrapped mandrel angles ``(n, C)``
            [rad], ``(n, C)``; None for none.
    """

    ik: ClosedFormIK
    cost: CostWeights
    v_max: FloatArray
    weights: FloatArray
    time_weight: float
    min_sin_theta6: float
    continuous: bool
    penalty: Callable[[IntArray, FloatArray], FloatArray] | None = None


@dataclass(frozen=True)
class Found:
    """A route on one level: global (unwrapped) sample and slot per stage, and its cost."""

    j: IntArray
    slot: IntArray
    cost: float


def layer(
    problem: Problem, T: FloatArray, grid: Grid, lo: IntArray, width: int, samples: IntArray | None = None
) -> Layer:
    """Nodes of stages with poses ``T`` ``(n, 4, 4)`` on columns ``lo[i] .. lo[i] + width - 1``.

    ``lo`` ``(n,)``, or ``(n, B)`` for B windows of ``width`` columns side by side.
    ``T`` may also be the poses' :meth:`ClosedFormIK.coefficients` ``(n, 8, 3)`` (for a window).
    ``samples``: the stages' course samples ``(n,)``, for ``problem.penalty``.
    """
    lo = np.asarray(lo, dtype=np.int64).reshape(T.shape[0], -1)
    if width == grid.samples and not np.any(lo) and lo.shape[1] == 1:
        sol, feasible = problem.ik.manifold(T, grid.psi)
        inside = None
    else:
        j = (lo[:, :, None] + np.arange(width)[None, None, :]).reshape(T.shape[0], -1)
        C = T if T.shape[1:] == (8, 3) else problem.ik.coefficients(T)
        sol = problem.ik.solve_coefficients(C, grid.at(j))
        feasible = sol.feasible()
        inside = None if problem.continuous else (j >= 0) & (j < grid.samples)
    feasible &= (sol.sin_theta6 >= problem.min_sin_theta6)[None]
    if inside is not None:
        feasible &= inside[None]
    bw = sol.branch_wrist()
    node = node_costs(sol, feasible, problem.cost, bw)
    if problem.penalty is not None and samples is not None:
        node += problem.penalty(samples, np.asarray(sol.psi_grid))[None]
    return Layer(np.asarray(sol.psi_grid), sol.gantry, bw, node, lo)


def live_branches(L: Layer) -> list[int]:
    """The wrist branches with a feasible node in the layer (ascending; branch 0 when none has).

    A dead branch's nodes stay at cost inf and no edge into it is made."""
    return [b for b in range(2) if np.isfinite(L.node[b * _NW : (b + 1) * _NW]).any()] or [0]


def layer_table(
    layers: Callable[[int, int], Layer],
    n_stages: int,
    width: int,
    dt: FloatArray,
    problem: Problem,
    k: int,
    wrap: bool,
) -> _Table | None:
    """Banded DP over stages whose nodes come block by block from ``layers(i0, i1)`` (stages i0..i1).

    Args:
        layers: Builds the :class:`Layer` of stages ``i0..i1`` inclusive.
        n_stages: Number of stages.
        width: Columns per stage, C (all windows).
        dt: Time between consecutive stages at lay-up speed [s], ``(n_stages - 1,)``.
        problem: Weights, limits and the cell.
        k: Band half-width: a step moves the mandrel at most k samples.
        wrap: Columns are the whole grid, wrapping round (continuous mandrel, full grid).

    Returns:
        The final costs and back-pointers, or None when no route is feasible.
    """
    deltas = np.arange(-k, k + 1)
    D = len(deltas)
    inv_v = 1.0 / np.asarray(problem.v_max, dtype=float)
    block = max(4, BLOCK_EDGES // (N_SLOTS * D * width))
    back = np.zeros((n_stages, N_SLOTS, width), dtype=np.int16)
    lo_all: IntArray | None = None
    cost: FloatArray | None = None
    for i0 in range(0, max(n_stages - 1, 1), block):
        i1 = min(i0 + block, n_stages - 1)
        L = layers(i0, i1)
        if lo_all is None:
            lo_all = np.zeros((n_stages, L.lo.shape[1]), dtype=np.int64)
        lo_all[i0 : i1 + 1] = L.lo
        if cost is None:
            cost = np.empty(N_SLOTS * width + 1)  # every node's cost, then a sentinel of cost inf
            cost[-1] = np.inf
            cost[:-1] = L.node[:, 0].reshape(-1)
        if i1 == i0:
            break
        live = live_branches(L)
        c = plain
        advance(
            c(L.psi),
            c(L.gantry),
            c(L.bw),
            c(L.node),
            c(L.lo),
            c(dt[i0:i1]),
            c(problem.weights, dtype=float),
            inv_v,
            float(problem.time_weight),
            k,
            wrap,
            wrap and problem.continuous,
            np.asarray(live, dtype=np.int64),
            cost,
            back[i0 + 1 : i1 + 1],
        )
        if not np.isfinite(cost[:-1]).any():
            return None
    assert cost is not None and lo_all is not None
    cost = cost[:-1].copy()
    return _Table(cost, back, lo_all, deltas, width // lo_all.shape[1], wrap)


@dataclass(frozen=True)
class _Table:
    """The DP's final costs and back-pointers: any end node's cheapest route (B windows side by side)."""

    cost: FloatArray  # (N_SLOTS * B * C,)
    back: NDArray[np.int16]  # (n, N_SLOTS, B * C)
    lo: IntArray  # (n, B)
    deltas: IntArray  # (D,)
    width: int  # C, columns per window
    wrap: bool

    def best(self) -> Found | None:
        """The cheapest route, or None when no end node is reached."""
        end = int(np.argmin(self.cost))
        return self.route(end) if math.isfinite(self.cost[end]) else None

    def best_each(self) -> list[Found | None]:
        """The cheapest route of every window (None where no end node is reached)."""
        B = self.lo.shape[1]
        cost = self.cost.reshape(N_SLOTS, B, self.width)
        out: list[Found | None] = []
        for b in range(B):
            slot, col = np.unravel_index(int(np.argmin(cost[:, b])), (N_SLOTS, self.width))
            end = (int(slot) * B + b) * self.width + int(col)
            out.append(self.route(end) if math.isfinite(self.cost[end]) else None)
        return out

    def route(self, end: int) -> Found:
        n, D, B = self.back.shape[0], len(self.deltas), self.lo.shape[1]
        slot = np.empty(n, dtype=np.int64)
        col = np.empty(n, dtype=np.int64)
        slot[-1], at = divmod(end, B * self.width)
        b, col[-1] = divmod(at, self.width)
        lo = self.lo[:, b]
        step = (lo[1:] - lo[:-1]).tolist()
        item = self.back.reshape(n, -1).item
        deltas = self.deltas.tolist()
        row, C, W = B * self.width, b * self.width, self.width
        ss, cc = int(slot[-1]), int(col[-1])
        for i in range(n - 1, 0, -1):
            ss, di = divmod(item(i, ss * row + C + cc), D)
            cc = cc + step[i - 1] - deltas[di]
            if self.wrap:
                cc %= W
            slot[i - 1], col[i - 1] = ss, cc
        return Found(lo + col, slot, float(self.cost[end]))

    def candidates(self, count: int, separation: int, within: float) -> list[Found]:
        """Up to ``count`` routes ending apart: each end at least ``separation`` columns from the ones
        before it (or on another wrist branch) and within ``within`` (relative) of the best cost."""
        order = np.argsort(self.cost, kind="stable")
        best = float(self.cost[order[0]])
        picked: list[tuple[int, int]] = []
        out: list[Found] = []
        for end in order:
            c = float(self.cost[end])
            if not math.isfinite(c) or c > best + within * abs(best) or len(out) == count:
                break
            slot, col = divmod(int(end), self.width)
            branch = slot // _NW
            far = all(
                b != branch or min(abs(col - k), self.width - abs(col - k) if self.wrap else abs(col - k)) >= separation
                for b, k in picked
            )
            if far:
                picked.append((branch, col))
                out.append(self.route(int(end)))
        return out


def _band(grid: Grid, dt: FloatArray, v_mandrel: float) -> int:
    return min(band_width(grid.step, dt, v_mandrel), grid.samples // 2)


def full_search(
    problem: Problem, T: FloatArray, grid: Grid, dt: FloatArray, samples: IntArray | None = None
) -> Found | None:
    """The DP on every sample of ``grid`` at every stage of ``T`` ``(n, 4, 4)``, streamed by blocks.

    ``samples``: the stages' course samples, for ``problem.penalty``.
    """
    found = full_candidates(problem, T, grid, dt, 1, 0, 0.0, samples)
    return found[0] if found else None


def full_candidates(
    problem: Problem,
    T: FloatArray,
    grid: Grid,
    dt: FloatArray,
    count: int,
    separation: int,
    within: float,
    samples: IntArray | None = None,
) -> list[Found]:
    """The full-grid DP's cheapest route and up to ``count - 1`` others ending elsewhere (``_Table.candidates``)."""
    n, M = T.shape[0], grid.samples
    zeros = np.zeros(n, dtype=np.int64)

    def layers(i0: int, i1: int) -> Layer:
        rows = None if samples is None else samples[i0 : i1 + 1]
        return layer(problem, T[i0 : i1 + 1], grid, zeros[i0 : i1 + 1], M, rows)

    k = _band(grid, dt, float(problem.v_max[0]))
    table = layer_table(layers, n, M, dt, problem, k, problem.continuous)
    if table is None:
        return []
    found = table.candidates(count, separation, within)
    if not problem.continuous:
        return found
    # unwrap: whole turns that keep psi continuous along the route
    out = []
    for f in found:
        raw = grid.psi[f.j]
        turns = np.concatenate([[0], np.cumsum(-np.rint(np.diff(raw) / TWO_PI))]).astype(np.int64)
        out.append(Found(f.j + M * turns, f.slot, f.cost))
    return out


def window_search(
    problem: Problem,
    T: FloatArray,
    grid: Grid,
    dt: FloatArray,
    center: FloatArray,
    half: int,
    samples: IntArray | None = None,
) -> Found | None:
    """The DP on ``grid`` within +-``half`` samples of ``center`` [rad] ``(n,)`` (unwrapped) per stage.

    ``T``: the stages' poses ``(n, 4, 4)`` or their closed-form coefficients ``(n, 8, 3)``.
    """
    return window_searches(problem, T, grid, dt, [center], half, samples)[0]


def window_searches(
    problem: Problem,
    T: FloatArray,
    grid: Grid,
    dt: FloatArray,
    centers: list[FloatArray],
    half: int,
    samples: IntArray | None = None,
) -> list[Found | None]:
    """:func:`window_search` round each of ``centers`` in one DP (the windows side by side, each on its own)."""
    n = T.shape[0]
    lo = np.stack([np.rint((c + math.pi) / grid.step).astype(np.int64) - half for c in centers], axis=1)
    width = 2 * half + 1

    def layers(i0: int, i1: int) -> Layer:
        rows = None if samples is None else samples[i0 : i1 + 1]
        return layer(problem, T[i0 : i1 + 1], grid, lo[i0 : i1 + 1], width, rows)

    k = _band(grid, dt, float(problem.v_max[0]))
    table = layer_table(layers, n, width * len(centers), dt, problem, k, False)
    return [None] * len(centers) if table is None else table.best_each()


def levels(samples: int, coarse: int) -> list[int]:
    """Grid sizes from about ``coarse`` up to ``samples``, each twice the one before."""
    out = [samples]
    while (out[-1] + 1) // 2 >= max(coarse, 8):
        out.append((out[-1] + 1) // 2)
    return out[::-1]


Stages = Callable[[Grid], IntArray]
"""The course samples the DP stages of a level sit on."""

CANDIDATES = 3
"""Coarse routes refined: the cheapest and up to two more that end elsewhere..."""
CANDIDATE_WITHIN = 0.05
"""...if they cost within this share of the cheapest (near ties, where the coarse grid cannot tell); the
share shrinks 4x per level, so mostly one candidate reaches the finest grids."""


def coarse_to_fine(
    problem: Problem,
    T_all: FloatArray,
    s: FloatArray,
    layup_speed: float,
    sizes: list[int],
    stages_of: Stages,
    window: int,
    C_all: FloatArray | None = None,
) -> tuple[Grid, IntArray, Found | None]:
    """The coarse-to-fine search: ``(finest grid, its stages, route or None)``.

    The full DP on the coarsest grid gives up to :data:`CANDIDATES` near-tied
    routes ending apart; level by level each is refined in a window of
    +-``window`` samples of the coarser level, and those no longer near the
    cheapest are dropped; the cheapest finest route wins.

    Args:
        problem: Weights, limits and the cell.
        T_all: Every course pose ``(N, 4, 4)``.
        s: Arc length of every course sample [m], ``(N,)``.
        layup_speed: Lay-up speed [m/s].
        sizes: Grid sizes, coarsest first (:func:`levels`).
        stages_of: Stage samples of a level's grid.
        window: Half-width of a level's window, in samples of the coarser level.
        C_all: ``problem.ik.coefficients(T_all)`` ``(N, 8, 3)`` if known.
    """
    prev_grid = Grid(sizes[0])
    stages = stages_of(prev_grid)
    beam = full_candidates(
        problem,
        T_all[stages],
        prev_grid,
        np.diff(s[stages]) / layup_speed,
        CANDIDATES,
        2 * window + 1,
        CANDIDATE_WITHIN,
        stages,
    )
    within = CANDIDATE_WITHIN
    if C_all is None and len(sizes) > 1:
        C_all = problem.ik.coefficients(T_all)
    for M in sizes[1:]:
        grid = Grid(M)
        prev_s, stages = s[stages], stages_of(grid)
        dt = np.diff(s[stages]) / layup_speed
        half = int(math.ceil(window * prev_grid.step / grid.step))
        assert C_all is not None
        centers = [np.interp(s[stages], prev_s, prev_grid.at(f.j)) for f in beam]
        refined = window_searches(problem, C_all[stages], grid, dt, centers, half, stages) if beam else []
        within /= 4.0
        found = [f for f in refined if f is not None]
        best = min((f.cost for f in found), default=math.inf)
        beam = []
        for f in sorted(found, key=lambda f: f.cost):
            # refined from different coarse ends, two candidates may have met: keep the cheaper
            apart = all(abs(int(f.j[-1] - g.j[-1])) > half or f.slot[-1] // _NW != g.slot[-1] // _NW for g in beam)
            if f.cost <= best + within * abs(best) and apart:
                beam.append(f)
        prev_grid = grid
    return prev_grid, stages, min(beam, key=lambda f: f.cost) if beam else None


def estimate(n_poses: int, n_stages: int, samples: int, band: int, search: str, window: int) -> tuple[float, float]:
    """Peak memory [bytes] and time [s] of a search, before it starts (upper estimates).

    Memory: back-pointers (2 bytes per node), one block of edges in flight
    (~24 bytes and ~10 temporaries per edge) and the report's map. Time:
    ~100 ns per edge (measured 60-200 ns on a shared 2-core machine).
    """
    D = 2 * band + 1
    width = samples if search == "full" else 2 * window * 2 + 1
    nodes = n_stages * N_SLOTS * width
    edges = nodes * D
    in_flight = min(edges, max(BLOCK_EDGES, 4 * N_SLOTS * D * width)) * 8 * 24
    memory = 2.0 * nodes + in_flight + n_poses * 180 * 64
    levels_factor = 1.0 if search == "full" else 2.0
    return memory, levels_factor * edges * 100e-9 + n_poses * 2e-6
