"""The banded DP's step, compiled: one block of stages of :func:`afpsim.planning.search.layer_table`.

The vectorised step (the tests' reference, ``tests/dp_reference.py``) builds
every edge of a block as numpy arrays, ~35 passes over ``steps x 2 branches x
C x D`` elements plus seven numpy calls per stage, so on the window levels
(a few thousand edges a stage) its time is mostly numpy's per-call overhead
and temporaries. Here the same recursion is one loop nest, compiled by numba:
per target node the D sources' edge costs are computed once and shared by the
branch's three wrap slots, nothing is stored but the new costs and the
back-pointers. The arithmetic is the vectorised step's, operation for
operation (the same sums in the same order, ``argmin``'s first-minimum and
NaN rule), so the two give the same costs and back-pointers bit for bit
(``tests/test_search.py``).

Compiled by :func:`afpsim._jit.compiled`: the machine code is cached, so only the
first process on a machine compiles it (where no cache can be written, each process does).
"""

from __future__ import annotations

import math

import numpy as np

from afpsim._jit import compiled

TWO_PI = 2.0 * math.pi


@compiled
def _max(a: float, b: float) -> float:  # pragma: no cover - compiled
    """``np.maximum``: NaN if either is."""
    if a > b or a != a:
        return a
    return b


@compiled
def advance(
    psi: np.ndarray,
    gantry: np.ndarray,
    bw: np.ndarray,
    node: np.ndarray,
    lo: np.ndarray,
    dt: np.ndarray,
    w: np.ndarray,
    inv_v: np.ndarray,
    time_weight: float,
    k: int,
    wrap: bool,
    wrap_psi: bool,
    live: np.ndarray,
    cost: np.ndarray,
    back: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Advance the DP's costs over a block's steps, in place.

    Args:
        psi: Unwrapped mandrel angle of every node [rad], ``(n, C)``.
        gantry: Joints x, y, z [m], ``(3, n, C)``.
        bw: Wrist joints of both branches [rad], ``(2, 3, n, C)``.
        node: Node penalties, inf where infeasible, ``(6, n, C)``.
        lo: Global grid index of column 0 of each of the B windows per stage, ``(n, B)``.
        dt: Time of each step at lay-up speed [s], ``(n - 1,)``.
        w: Joint-motion weights ``(7,)``.
        inv_v: Inverse joint velocity limits ``(7,)``.
        time_weight: Weight of the step time [1/s].
        k: Band half-width [samples].
        wrap: Columns wrap round (the whole grid of a continuous mandrel).
        wrap_psi: A psi step is taken modulo 2 pi.
        live: The wrist branches with a feasible node in the block, ascending.
        cost: Every node's cost at the block's first stage, then the sentinel (inf), ``(6 C + 1,)``;
            on return the costs at its last stage (a dead branch's slots untouched).
        back: Back-pointer codes of the stages after the first, ``(n - 1, 6, C)`` (a dead branch's untouched).
    """
    n, C = psi.shape
    B = lo.shape[1]
    W = C // B
    D = 2 * k + 1
    sentinel = cost[6 * C]
    new = np.empty(6 * C)
    for r in range(n - 1):
        for bi in range(live.size):
            b = live[bi]
            for c in range(C):
                win = c // W
                cw = c - win * W
                shift = lo[r + 1, win] - lo[r, win]
                v0 = v1 = v2 = 0.0
                c0 = c1 = c2 = 0
                nan0 = nan1 = nan2 = False
                for di in range(D):
                    cs = cw + shift - (di - k)
                    valid = True
                    if wrap:
                        cs %= W
                    elif cs < 0:
                        cs, valid = 0, False
                    elif cs >= W:
                        cs, valid = W - 1, False
                    src = win * W + cs
                    dpsi = psi[r + 1, c] - psi[r, src]
                    if wrap_psi:
                        dpsi -= TWO_PI * np.rint(dpsi / TWO_PI)
                    a = abs(dpsi)
                    e = w[0] * a
                    slow = a * inv_v[0]
                    for j in range(3):
                        d = abs(gantry[j, r + 1, c] - gantry[j, r, src])
                        slow = _max(slow, d * inv_v[1 + j])
                        e += d * w[1 + j]
                    if not valid:
                        slow = np.inf
                    d1 = abs(bw[b, 0, r + 1, c] - bw[b, 0, r, src])
                    d2 = abs(bw[b, 1, r + 1, c] - bw[b, 1, r, src])
                    raw3 = bw[b, 2, r + 1, c] - bw[b, 2, r, src]
                    turns = np.rint(raw3 / TWO_PI)
                    s3 = int(turns)
                    d3 = abs(raw3 - turns * TWO_PI)
                    ws = d1 * inv_v[4]
                    ws = _max(ws, d2 * inv_v[5])
                    ws = _max(ws, d3 * inv_v[6])
                    ws = _max(ws, slow)
                    edge = e + d1 * w[4]
                    edge += d2 * w[5]
                    edge += d3 * w[6]
                    if time_weight > 0.0:
                        edge += time_weight * ws
                    if ws > dt[r]:
                        edge = np.inf
                    # the branch's three wrap slots: source slot kt + s3 (off the slots: the sentinel)
                    for kt in range(3):
                        ks = kt + s3
                        val = cost[(b * 3 + ks) * C + src] if 0 <= ks <= 2 else sentinel
                        cand = val + edge
                        code = (b * 3 + ks) * D + di
                        if kt == 0:
                            if di == 0 or (not nan0 and (cand < v0 or cand != cand)):
                                v0, c0, nan0 = cand, code, cand != cand
                        elif kt == 1:
                            if di == 0 or (not nan1 and (cand < v1 or cand != cand)):
                                v1, c1, nan1 = cand, code, cand != cand
                        else:
                            if di == 0 or (not nan2 and (cand < v2 or cand != cand)):
                                v2, c2, nan2 = cand, code, cand != cand
                s = b * 3
                new[s * C + c] = v0 + node[s, r + 1, c]
                new[(s + 1) * C + c] = v1 + node[s + 1, r + 1, c]
                new[(s + 2) * C + c] = v2 + node[s + 2, r + 1, c]
                back[r, s, c] = c0
                back[r, s + 1, c] = c1
                back[r, s + 2, c] = c2
        for bi in range(live.size):
            s0 = live[bi] * 3 * C
            for i in range(s0, s0 + 3 * C):
                cost[i] = new[i]
