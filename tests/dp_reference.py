"""The banded DP's step vectorised: the reference :mod:`afpsim.planning.dp_kernel` is held to bit for bit.

This is the numpy step afpsim ran before the step was compiled, with the compiled
step's arguments; ``tests/test_search.py`` runs :func:`afpsim.planning.search.layer_table`
with each and compares the costs and back-pointers.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from afpsim.planning.manifold import N_SLOTS, TWO_PI, WRAPS
from afpsim.planning.search import Layer

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_NW = len(WRAPS)


def _edges(
    L: Layer,
    dt: FloatArray,
    w: FloatArray,
    inv_v: FloatArray,
    time_weight: float,
    deltas: IntArray,
    wrap: bool,
    wrap_psi: bool,
    live: list[int],
) -> tuple[FloatArray, NDArray[np.intp], NDArray[np.int16]]:
    """Banded edges of a layer's steps on the ``live`` wrist branches: cost, flat source node and back-pointer code.

    For step r (stage r to r + 1), target slot s of the live
    branches, offset index di and target column c of window b the source column is
    ``c + lo[r + 1, b] - lo[r, b] - deltas[di]`` (in the same window); returns the live
    branches (ascending), ``cost`` ``(n_live, n - 1, C, D)`` per live branch (the same for its
    three wrap slots) and ``source``, ``code`` ``(n - 1, 3 n_live, C, D)`` over the live
    branches' slots with ``source = slot_s * C + col_s`` and ``code = slot_s * D + di``
    (``slot_s`` of all N_SLOTS: a source is on its target's branch); a source wrap off the
    slots has ``source = N_SLOTS * C``, the DP's sentinel node of cost inf. An edge is
    feasible where the slowest joint's time at its velocity limit, ``max_j |dq_j| / v_j``,
    fits the step's ``dt``. Returns ``cost``, ``source`` and ``code``.
    """
    n, C = L.psi.shape
    B = L.lo.shape[1]
    W = C // B  # columns per window
    D = len(deltas)
    shift = (L.lo[1:] - L.lo[:-1])[:, :, None, None]
    cs = np.arange(W)[None, None, :, None] + shift - deltas[None, None, None, :]  # (n-1, B, W, D)
    if wrap:
        valid = None
        cs %= W
    else:
        valid = (cs >= 0) & (cs < W)
        np.clip(cs, 0, W - 1, out=cs)
    cs = (cs + (np.arange(B) * W)[None, :, None, None]).reshape(n - 1, C, D).astype(np.int32)
    flat = cs + (np.arange(n - 1, dtype=np.int32) * C)[:, None, None]  # source node of every edge in (n, C)
    dpsi = L.psi[1:, :, None] - L.psi.reshape(-1).take(flat)
    if wrap_psi:
        dpsi -= TWO_PI * np.rint(dpsi / TWO_PI)
    adpsi = np.abs(dpsi)
    cost = w[0] * adpsi
    slow = adpsi * inv_v[0]  # the slowest joint's time for the move [s]
    d = np.empty_like(cost)
    for k in range(3):
        g = L.gantry[k]
        g.reshape(-1).take(flat, out=d)
        np.subtract(g[1:, :, None], d, out=d)
        np.abs(d, out=d)
        np.maximum(slow, d * inv_v[1 + k], out=slow)
        d *= w[1 + k]
        cost += d
    if valid is not None:
        np.copyto(slow, np.inf, where=~valid.reshape(n - 1, C, D))
    bw = L.bw[live]
    now = bw[:, :, 1:, :, None]  # (B, 3, n-1, C, 1)
    prev = bw.reshape(len(live), 3, -1).take(flat, axis=2)  # (B, 3, n-1, C, D)
    d1 = np.subtract(now[:, 0], prev[:, 0])
    np.abs(d1, out=d1)
    d2 = np.subtract(now[:, 1], prev[:, 1])
    np.abs(d2, out=d2)
    raw3 = np.subtract(now[:, 2], prev[:, 2])
    del prev
    # continuity: k_source = k_target + n_wrap (see selection.stage_edges)
    n_wrap = np.rint(raw3 / TWO_PI)
    shift3 = n_wrap.astype(np.int32)
    n_wrap *= TWO_PI
    raw3 -= n_wrap
    d3 = np.abs(raw3, out=raw3)
    del n_wrap
    wrist_slow = d1 * inv_v[4]
    np.maximum(wrist_slow, d2 * inv_v[5], out=wrist_slow)
    np.maximum(wrist_slow, d3 * inv_v[6], out=wrist_slow)
    np.maximum(wrist_slow, slow[None], out=wrist_slow)
    # the edge cost in place, summed in the order cost + w4 d1 + w5 d2 + w6 d3
    d1 *= w[4]
    edge_cost = np.add(cost[None], d1, out=d1)
    d2 *= w[5]
    edge_cost += d2
    d3 *= w[6]
    edge_cost += d3
    del d2, d3
    if time_weight > 0.0:
        edge_cost += time_weight * wrist_slow
    np.copyto(edge_cost, np.inf, where=wrist_slow > dt[None, :, None, None])
    out_src = np.empty((n - 1, _NW * len(live), C, D), dtype=np.intp)
    out_code = np.empty((n - 1, _NW * len(live), C, D), dtype=np.int16)
    di = np.arange(D, dtype=np.int32)[None, None, :]
    for i, b in enumerate(live):
        sh = shift3[i]
        src0 = sh * C + cs + b * _NW * C  # source node of wrap kt = 0; kt adds kt * C
        code0 = sh * D + di + b * _NW * D
        lowest, highest = int(sh.min()), int(sh.max())
        for kt in range(_NW):
            s = i * _NW + kt
            out_src[:, s] = src0 + kt * C
            out_code[:, s] = code0 + kt * D
            outside = None  # the source wrap k_target + n_wrap off the slots
            if kt + lowest < 0:
                outside = sh < -kt
            if kt + highest > _NW - 1:
                high = sh > _NW - 1 - kt
                outside = high if outside is None else outside | high
            if outside is not None:
                np.copyto(out_src[:, s], N_SLOTS * C, where=outside)  # the sentinel node of cost inf
    return edge_cost, out_src, out_code


def advance(
    psi: FloatArray,
    gantry: FloatArray,
    bw: FloatArray,
    node: FloatArray,
    lo: IntArray,
    dt: FloatArray,
    w: FloatArray,
    inv_v: FloatArray,
    time_weight: float,
    k: int,
    wrap: bool,
    wrap_psi: bool,
    live_branches: IntArray,
    cost: FloatArray,
    back: NDArray[np.int16],
) -> None:
    """:func:`afpsim.planning.dp_kernel.advance` vectorised, with its arguments: the DP's costs over a layer's steps.

    ``cost`` ``(N_SLOTS C + 1,)``: every node's cost at the layer's first stage and the sentinel (inf), advanced in
    place to its last stage; ``back`` ``(n - 1, N_SLOTS, C)``: the back-pointer codes of the stages after the first.
    """
    L, live = Layer(psi, gantry, bw, node, lo), [int(b) for b in live_branches]
    deltas = np.arange(-k, k + 1)
    D = len(deltas)
    steps, width = L.psi.shape[0] - 1, L.psi.shape[1]
    edge_cost, source, code = _edges(L, dt, w, inv_v, time_weight, deltas, wrap, wrap_psi, live)
    # the live branches' slots: both, or one branch's three (a dead branch's nodes stay inf)
    s0, s1 = live[0] * _NW, (live[-1] + 1) * _NW
    node = L.node[s0:s1, 1:].transpose(1, 0, 2).reshape(steps, -1)  # (steps, S * C)
    nodes, codes = cost[s0 * width : s1 * width], code.reshape(steps, -1)
    backs = back.reshape(steps, -1)[:, s0 * width : s1 * width]  # rows stay contiguous views
    cand = np.empty((len(live), _NW, width, D))
    flat_cand, slot_cand = cand.reshape(-1), cand.reshape(s1 - s0, width, D)
    # flat index of (slot, column, offset 0) in a step's (S, C, D) candidates; + argmin picks the offset
    base = (np.arange((s1 - s0) * width) * D).reshape(s1 - s0, width)
    at = np.empty((s1 - s0, width), dtype=np.intp)
    flat_at, picked = at.reshape(-1), np.empty(nodes.size)
    per_step = edge_cost.transpose(1, 0, 2, 3)[:, :, None]  # (steps, live branches, 1, C, D)
    for r in range(steps):
        cost.take(source[r], out=slot_cand)
        cand += per_step[r]  # (S, C, D)
        slot_cand.argmin(axis=2, out=at)
        at += base
        flat_cand.take(flat_at, out=picked)
        np.add(picked, node[r], out=nodes)
        codes[r].take(flat_at, out=backs[r])
