"""Global selection of a joint route through the self-motion manifold of a course.

Nodes are (pose i, mandrel-angle sample j, slot s) with the slots of
:mod:`afpsim.planning.manifold` (wrist branch x wrist3 wrap). An edge joins consecutive
poses when every joint's change fits its velocity limit in the time the tow
takes to cover the sample spacing at lay-up speed. The mandrel's own limit
turns that into a band of ``k`` samples, so dynamic programming costs
O(N M k) instead of the O(N M^2) of a dense ladder graph (Descartes-style
planners); :func:`afpsim.planning.dense.dense_ladder_dp` is that dense reference, kept for the tests
and the benchmark.

Within the band only one target slot can be continuous with a given source
slot: the same wrist branch, and the wrist3 wrap that keeps the change under
pi (a branch flip moves wrist1 by pi). The banded DP relies on that and checks
that the velocity limits make it exact (``v_max * dt < pi`` for the wrist).

Cost of a route: the weighted joint travel ``sum_i sum_j w_j |dq_j|`` plus, at
every node, a margin-to-limit and a wrist-singularity penalty
(:func:`node_costs`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from afpsim.planning.blocks import over_row_blocks
from afpsim.planning.manifold import N_SLOTS, TWO_PI, WRAPS, IKSolutions

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

NW = len(WRAPS)


@dataclass(frozen=True)
class Route:
    """The optimal route: one node per pose.

    Attributes:
        j: Mandrel-angle sample per pose, ``(N,)``.
        slot: Slot per pose, ``(N,)``.
        turns: Whole turns of the mandrel added to ``psi[j]`` per pose (non-zero
            only for a continuous mandrel), ``(N,)``.
        cost: Total cost of the route.
    """

    j: IntArray
    slot: IntArray
    turns: IntArray
    cost: float

    @property
    def branch(self) -> IntArray:
        """Wrist branch index per pose (0: b = +1, 1: b = -1)."""
        out: IntArray = self.slot // NW
        return out

    def psi(self, grid: FloatArray) -> FloatArray:
        """Unwrapped mandrel angle per pose [rad]."""
        out: FloatArray = grid[self.j] + TWO_PI * self.turns
        return out


@dataclass(frozen=True)
class CostWeights:
    """Weights of the route cost.

    Attributes:
        joint: Per-joint weight of the motion [1/rad or 1/m], ``(7,)``.
        margin: Weight of the margin-to-limit penalty per node.
        margin_threshold: Margin, as a fraction of the joint's range, below
            which the penalty starts.
        singularity: Weight of the wrist-singularity penalty per node.
        singularity_threshold: |sin theta6| below which that penalty starts.
    """

    joint: FloatArray
    margin: float
    margin_threshold: float
    singularity: float
    singularity_threshold: float


def ramp(x: FloatArray, threshold: float) -> FloatArray:
    """(1 - x / threshold)^2 below the threshold, 0 above."""
    r = np.clip(1.0 - x / threshold, 0.0, None)
    out: FloatArray = r * r
    return out


def node_costs(sol: IKSolutions, feasible: BoolArray, weights: CostWeights, bw: FloatArray | None = None) -> FloatArray:
    """Penalty of every node, inf where infeasible, ``(N_SLOTS, N, M)``.

    ``margin * sum_j ramp(margin_j / range_j)`` over the limited joints plus
    ``singularity * ramp(|sin theta6|)``. Computed in cache-sized blocks of
    poses on every core. ``bw``: ``sol.branch_wrist()`` if known.
    """
    out = np.empty(feasible.shape)

    def block(a: int, b: int) -> None:
        part = None if bw is None else bw[:, :, a:b]
        _node_costs_into(sol.take(slice(a, b)), feasible[:, a:b], weights, out[:, a:b], part)

    over_row_blocks(sol.sin_theta6.shape[0], sol.sin_theta6.shape[1], block)
    return out


def _limit_ramps(q: FloatArray, joints: list[int], lo: FloatArray, hi: FloatArray, threshold: float) -> FloatArray:
    """``ramp(margin_j / range_j)`` of joint ``joints[i]`` at values ``q[i]``, ``(len(joints), ...)``, in one pass.

    margin / range = (half - |q - mid|) / (2 half); ramp = (1 - that / threshold)^2 below it.
    """
    j = np.asarray(joints)
    shape = (-1,) + (1,) * (q.ndim - 1)
    mid, half = 0.5 * (lo[j] + hi[j]), 0.5 * (hi[j] - lo[j])
    r = np.subtract(q, mid.reshape(shape))
    np.abs(r, out=r)
    r *= (1.0 / (2.0 * half * threshold)).reshape(shape)
    r += 1.0 - 1.0 / (2.0 * threshold)
    np.maximum(r, 0.0, out=r)
    r *= r
    return r


def _summed(ramps: FloatArray) -> FloatArray | float:
    """The rows of ``ramps`` added in order (0 for none)."""
    if ramps.shape[0] == 0:
        return 0.0
    total = ramps[0]
    for row in ramps[1:]:
        total = total + row
    return total


def _node_costs_into(
    sol: IKSolutions, feasible: BoolArray, weights: CostWeights, out: FloatArray, bw: FloatArray | None = None
) -> None:
    lo, hi = sol.lower, sol.upper
    threshold = weights.margin_threshold
    limited = [i for i in range(7) if math.isfinite(lo[i]) and math.isfinite(hi[i])]

    def ramps(q: FloatArray, joints: list[int]) -> FloatArray:
        return _limit_ramps(q, joints, lo, hi, threshold)

    shared = weights.singularity * ramp(sol.sin_theta6, weights.singularity_threshold)
    arm: list[int] = [j for j in (0, 1, 2, 3) if j in limited]
    if arm:
        planes = (sol.psi_grid, sol.gantry[0], sol.gantry[1], sol.gantry[2])
        shared += weights.margin * _summed(ramps(np.stack([planes[j] for j in arm]), arm))
    wrist: list[int] = [j for j in (4, 5) if j in limited]
    offsets = (TWO_PI * np.asarray(WRAPS, dtype=float)).reshape(-1, 1, 1)
    if bw is None:
        bw = sol.branch_wrist()
    for bi in range(2):
        if not feasible[bi * NW : (bi + 1) * NW].any():
            out[bi * NW : (bi + 1) * NW] = np.inf
            continue
        w = bw[bi]
        branch = shared + weights.margin * _summed(ramps(w[[j - 4 for j in wrist]], wrist)) if wrist else shared
        slots = out[bi * NW : (bi + 1) * NW]
        if 6 in limited:
            np.multiply(ramps(w[2][None] + offsets, [6, 6, 6]), weights.margin, out=slots)
            slots += branch
        else:
            slots[...] = branch
    out[~feasible] = np.inf


def band_width(psi_step: float, dt: FloatArray, v_mandrel: float) -> int:
    """Largest sample jump k the mandrel's velocity limit allows in any step."""
    return int(np.floor(v_mandrel * float(np.max(dt)) / psi_step + 1e-9))


@dataclass(frozen=True)
class Instance:
    """What both DPs read: joint planes per branch and the step limits."""

    gantry: FloatArray  # (3, N, M)
    bw: FloatArray  # (2, 3, N, M)
    psi: FloatArray  # (M,)
    node: FloatArray  # (N_SLOTS, N, M)
    dq_max: FloatArray  # (N - 1, 7)
    weights: FloatArray  # (7,)
    continuous: bool


def instance(
    sol: IKSolutions, node: FloatArray, dt: FloatArray, v_max: FloatArray, weights: FloatArray, continuous: bool
) -> Instance:
    psi = np.asarray(sol.psi, dtype=float)
    if psi.ndim != 1:
        raise ValueError("route selection needs one psi grid shared by all poses")
    dq_max = np.asarray(dt, dtype=float)[:, None] * np.asarray(v_max, dtype=float)[None, :]
    if np.any(dq_max[:, 4:7] >= math.pi):
        raise ValueError("wrist velocity limit x step time >= pi: slots are no longer separated; use a finer spacing")
    return Instance(sol.gantry, sol.branch_wrist(), psi, node, dq_max, np.asarray(weights, dtype=float), continuous)


_CHUNK_STEPS = 64


def stage_edges(
    inst: Instance,
    i0: int,
    i1: int,
    deltas: IntArray,
    branches: tuple[int, ...] = (0, 1),
    cols: IntArray | None = None,
) -> tuple[FloatArray, NDArray[np.int32]]:
    """Banded edges of steps i0..i1-1 (pose i to i+1), all at once.

    For every target node (slot of ``branches``, sample in ``cols``) and band
    offset d (source sample j_t - d), returns the edge cost (inf where any
    joint would exceed its velocity limit, where the source wrap does not
    exist or the source sample is off the grid) and the flat source node
    index ``s_s * M + j_s``. Targets are the slots of ``branches`` in order
    (3 per branch) and the samples ``cols`` (default: all).

    Returns:
        ``edge_cost (n, S, D, C)`` and ``source (n, S, D, C)``.
    """
    M = inst.psi.size
    jt = np.arange(M) if cols is None else cols
    js = jt[None, :] - deltas[:, None]  # (D, C)
    valid = inst.continuous | ((js >= 0) & (js < M))
    js = js % M
    steps = np.arange(i0, i1)
    lim = inst.dq_max[i0:i1]  # (n, 7)
    w = inst.weights
    dpsi = inst.psi[jt][None, :] - inst.psi[js]
    if inst.continuous:
        dpsi -= TWO_PI * np.rint(dpsi / TWO_PI)
    adpsi = np.abs(dpsi)[None]  # (1, D, C)
    ok = valid[None] & (adpsi <= lim[:, 0, None, None])  # (n, D, C)
    cost = np.broadcast_to(w[0] * adpsi, ok.shape).copy()
    for k in range(3):
        g = inst.gantry[k]
        d = np.abs(g[steps + 1][:, jt][:, None, :] - g[steps][:, js])  # (n, D, C)
        ok &= d <= lim[:, 1 + k, None, None]
        cost += w[1 + k] * d
    bw = inst.bw[list(branches)]  # (B, 3, N, M)
    now = bw[:, :, steps + 1][:, :, :, jt][:, :, :, None, :]  # (B, 3, n, 1, C)
    prev = bw[:, :, steps][:, :, :, js]  # (B, 3, n, D, C)
    d1 = np.abs(now[:, 0] - prev[:, 0])  # (B, n, D, C)
    d2 = np.abs(now[:, 1] - prev[:, 1])
    raw3 = now[:, 2] - prev[:, 2]
    # continuity: v_t - v_s = raw3 - 2 pi n (|.| <= pi) with v = base + 2 pi k gives k_source = k_target + n
    n_wrap = np.rint(raw3 / TWO_PI)
    d3 = np.abs(raw3 - TWO_PI * n_wrap)
    shift = n_wrap.astype(np.int64)
    edge_ok = ok[None] & (d1 <= lim[None, :, 4, None, None]) & (d2 <= lim[None, :, 5, None, None])
    edge_ok &= d3 <= lim[None, :, 6, None, None]
    edge_cost = cost[None] + w[4] * d1 + w[5] * d2 + w[6] * d3  # (B, n, D, C)
    n, D = i1 - i0, len(deltas)
    out_cost = np.empty((n, len(branches) * NW, D, len(jt)))
    out_src = np.empty((n, len(branches) * NW, D, len(jt)), dtype=np.int32)
    for b, bi in enumerate(branches):
        for kt in range(NW):
            ks = kt + shift[b]
            good = edge_ok[b] & (ks >= 0) & (ks < NW)
            out_cost[:, b * NW + kt] = np.where(good, edge_cost[b], np.inf)
            out_src[:, b * NW + kt] = (bi * NW + np.clip(ks, 0, NW - 1)) * M + js[None]
    return out_cost, out_src


def _active(node: FloatArray) -> tuple[tuple[int, ...], NDArray[np.bool_]]:
    """Branches with any feasible node, and the feasible samples per pose ``(N, M)`` of those branches.

    Edges into infeasible nodes can never be on a route, so the DP skips them.
    """
    finite = np.isfinite(node)  # (S, N, M)
    branches = tuple(bi for bi in range(2) if finite[bi * NW : (bi + 1) * NW].any())
    rows = [s for bi in branches for s in range(bi * NW, (bi + 1) * NW)]
    mask = np.asarray(finite[rows].any(axis=0), dtype=bool) if rows else np.zeros(node.shape[1:], dtype=bool)
    return branches, mask


def _edge_chunks(
    inst: Instance, deltas: IntArray
) -> Iterator[tuple[int, int, NDArray[np.int64], tuple[FloatArray, NDArray[np.int32]]]]:
    """Edges chunk by chunk, restricted to feasible targets; later chunks computed meanwhile.

    Yields ``(i0, i1, targets, (edge_cost, source))`` with ``targets`` the flat
    indices ``slot * M + j`` of the target nodes, in the order of the edge arrays.
    """
    N, M = inst.node.shape[1], inst.node.shape[2]
    branches, feasible = _active(inst.node)
    bounds = [(c0, min(c0 + _CHUNK_STEPS, N - 1)) for c0 in range(0, N - 1, _CHUNK_STEPS)]
    slots = np.array([bi * NW + k for bi in branches for k in range(NW)], dtype=np.int64)

    def job(a: int, b: int) -> tuple[NDArray[np.int64], tuple[FloatArray, NDArray[np.int32]]]:
        cols = np.flatnonzero(feasible[a + 1 : b + 1].any(axis=0))
        targets = (slots[:, None] * M + cols[None, :]).reshape(-1)
        return targets, stage_edges(inst, a, b, deltas, branches, cols)

    workers = max(1, min(os.cpu_count() or 1, 4))
    with ThreadPoolExecutor(workers) as pool:
        pending = [pool.submit(job, a, b) for a, b in bounds[:workers]]
        for n, (a, b) in enumerate(bounds):
            targets, result = pending[n].result()
            pending[n] = None  # type: ignore[call-overload]
            if n + workers < len(bounds):
                pending.append(pool.submit(job, *bounds[n + workers]))
            yield a, b, targets, result


def band_deltas(inst: Instance, dt: FloatArray, v_mandrel: float) -> IntArray:
    M = inst.psi.size
    step_psi = float(inst.psi[1] - inst.psi[0]) if M > 1 else TWO_PI
    k = min(band_width(step_psi, np.asarray(dt), v_mandrel), M // 2)
    return np.arange(-k, k + 1)


def banded_dp(
    sol: IKSolutions,
    node: FloatArray,
    dt: FloatArray,
    v_max: FloatArray,
    weights: FloatArray,
    *,
    continuous: bool = False,
) -> Route | None:
    """Minimum-cost feasible route, O(N M k) with k the mandrel band.

    Args:
        sol: Closed-form solutions on the (N, M) grid with one psi grid.
        node: Node penalties ``(N_SLOTS, N, M)``, inf where infeasible.
        dt: Time between consecutive poses at lay-up speed [s], ``(N - 1,)``.
        v_max: Joint velocity limits ``(7,)``.
        weights: Joint-motion weights ``(7,)``.
        continuous: Mandrel without limits: psi wraps round.

    Returns:
        The optimal :class:`Route`, or ``None`` when no feasible route exists.
    """
    inst = instance(sol, node, dt, v_max, weights, continuous)
    N, M = node.shape[1], node.shape[2]
    deltas = band_deltas(inst, dt, float(v_max[0]))
    cost = node[:, 0].reshape(-1).copy()
    node_flat = node.transpose(1, 0, 2).reshape(N, -1)  # (N, S * M)
    back = np.zeros((N, N_SLOTS * M), dtype=np.int32)
    for c0, c1, targets, (edge_cost, source) in _edge_chunks(inst, deltas):
        for i in range(c0, c1):
            cand = cost[source[i - c0]] + edge_cost[i - c0]  # (S', D, C)
            pick = np.argmin(cand, axis=1)[:, None, :]
            cost = np.full(N_SLOTS * M, np.inf)
            cost[targets] = np.take_along_axis(cand, pick, axis=1).reshape(-1) + node_flat[i + 1, targets]
            back[i + 1, targets] = np.take_along_axis(source[i - c0], pick, axis=1).reshape(-1)
        if not np.isfinite(cost).any():
            return None
    end = int(np.argmin(cost))
    total = float(cost[end])
    if not math.isfinite(total):
        return None
    nodes = np.empty(N, dtype=np.int64)
    nodes[-1] = end
    for i in range(N - 1, 0, -1):
        nodes[i - 1] = back[i, nodes[i]]
    slots, js_out = np.divmod(nodes, M)
    return Route(js_out, slots, turns_of(inst.psi, js_out, continuous), total)


def turns_of(psi: FloatArray, j: IntArray, continuous: bool) -> IntArray:
    """Whole mandrel turns that keep psi continuous along a route."""
    if not continuous:
        return np.zeros(len(j), dtype=np.int64)
    raw = psi[j]
    jumps = np.diff(raw)
    wraps = np.concatenate([[0], np.cumsum(-np.rint(jumps / TWO_PI))]).astype(np.int64)
    return wraps


def route_cost(sol: IKSolutions, node: FloatArray, route: Route, weights: FloatArray) -> float:
    """Cost of a given route by direct evaluation (scalar reference)."""
    q = route_joints(sol, route)
    total = float(sum(node[s, i, j] for i, (s, j) in enumerate(zip(route.slot, route.j, strict=True))))
    return total + float(np.sum(np.abs(np.diff(q, axis=0)) * weights))


def route_joints(sol: IKSolutions, route: Route) -> FloatArray:
    """Joint vectors of the route's nodes, wrist3 unwrapped along the route, ``(N, 7)``."""
    N = len(route.j)
    idx = np.arange(N)
    bw = sol.branch_wrist()
    q = np.empty((N, 7))
    q[:, 0] = route.psi(np.asarray(sol.psi, dtype=float))
    q[:, 1:4] = sol.gantry[:, idx, route.j].T
    bi = route.branch
    q[:, 4] = bw[bi, 0, idx, route.j]
    q[:, 5] = bw[bi, 1, idx, route.j]
    k = route.slot % NW
    q[:, 6] = bw[bi, 2, idx, route.j] + TWO_PI * (np.asarray(WRAPS)[k])
    return q


def reachable_until(sol: IKSolutions, node: FloatArray, dt: FloatArray, v_max: FloatArray, continuous: bool) -> int:
    """Index of the first pose no feasible route reaches (N if the course is routable).

    Forward propagation of the reachable node set along the banded edges.
    """
    inst = instance(sol, node, dt, v_max, np.zeros(7), continuous)
    N, M = node.shape[1], node.shape[2]
    deltas = band_deltas(inst, dt, float(v_max[0]))
    reach = np.isfinite(node[:, 0]).reshape(-1)
    if not reach.any():
        return 0
    for c0, c1, targets, (edge_cost, source) in _edge_chunks(inst, deltas):
        for i in range(c0, c1):
            ok = np.isfinite(edge_cost[i - c0]) & reach[source[i - c0]]
            reach = np.zeros(N_SLOTS * M, dtype=bool)
            reach[targets] = ok.any(axis=1).reshape(-1)
            reach &= np.isfinite(node[:, i + 1]).reshape(-1)
            if not reach.any():
                return i + 1
    return N
