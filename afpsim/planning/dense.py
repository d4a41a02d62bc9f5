"""Reference route searches on small instances: the dense ladder graph and brute force.

The banded DP (:func:`afpsim.planning.selection.banded_dp`) and the streamed
search are checked against these; the Descartes-style ladder baseline
(:mod:`afpsim.planning.ladder`) runs the dense DP on its own sampled IK.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from afpsim.intervals import wrap_angle
from afpsim.planning.manifold import N_SLOTS, TWO_PI, WRAPS, IKSolutions
from afpsim.planning.selection import NW, Instance, Route, instance, ramp, turns_of

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


def _slot_joints(inst: Instance) -> FloatArray:
    """Explicit joint vector of every node, ``(N, N_SLOTS, M, 7)`` (small instances)."""
    N, M = inst.node.shape[1], inst.node.shape[2]
    q = np.empty((N, N_SLOTS, M, 7))
    for bi in range(2):
        for ki, kk in enumerate(WRAPS):
            s = bi * NW + ki
            q[:, s, :, 0] = inst.psi
            q[:, s, :, 1:4] = np.moveaxis(inst.gantry, 0, -1)
            q[:, s, :, 4:7] = np.moveaxis(inst.bw[bi], 0, -1)
            q[:, s, :, 6] += TWO_PI * kk
    return q


def dense_ladder_dp(
    sol: IKSolutions,
    node: FloatArray,
    dt: FloatArray,
    v_max: FloatArray,
    weights: FloatArray,
    *,
    continuous: bool = False,
    time_weight: float = 0.0,
) -> Route | None:
    """Reference: the dense ladder graph, every (j, s) to every (j', s'), O(N M^2 S^2).

    The edge test is the plain one: every joint's change, with the slot's
    explicit wrist3 value, within ``v_max * dt``; no band, no slot pruning.
    """
    inst = instance(sol, node, dt, v_max, weights, continuous)
    N, M = node.shape[1], node.shape[2]
    q = _slot_joints(inst).reshape(N, N_SLOTS * M, 7)
    found = dense_dp(
        q, node.transpose(1, 0, 2).reshape(N, -1), inst.dq_max, inst.weights, 1.0 / v_max, time_weight, continuous
    )
    if found is None:
        return None
    slots, js = np.divmod(found[0], M)
    return Route(js, slots, turns_of(inst.psi, js, continuous), found[1])


def dense_dp(
    q: FloatArray,
    node: FloatArray,
    dq_max: FloatArray,
    weights: FloatArray,
    inv_v: FloatArray,
    time_weight: float,
    continuous: bool,
) -> tuple[IntArray, float] | None:
    """Cheapest path through explicit nodes, every node of a stage to every node of the next.

    Args:
        q: Joint vector of every node ``(N, K, 7)``.
        node: Node penalty ``(N, K)``, inf where infeasible.
        dq_max: Largest joint change per step ``(N - 1, 7)``.
        weights: Joint-motion weights ``(7,)``.
        inv_v: Inverse velocity limits ``(7,)`` [s/rad or s/m] for the time term.
        time_weight: Weight of the step's time at the velocity limits [1/s].
        continuous: The mandrel wraps round.

    Returns:
        ``(node index per stage (N,), cost)``, or None when no path is feasible.
    """
    N = q.shape[0]
    cost = node[0].copy()
    back = np.zeros(q.shape[:2], dtype=np.int64)
    for i in range(N - 1):
        # only nodes that exist: reached sources, feasible targets
        src = np.flatnonzero(np.isfinite(cost))
        dst = np.flatnonzero(np.isfinite(node[i + 1]))
        d = q[i + 1, dst][None, :, :] - q[i, src][:, None, :]  # (src, dst, 7)
        if continuous:
            d[..., 0] = wrap_angle(d[..., 0])
        ad = np.abs(d)
        ok = np.all(ad <= dq_max[i], axis=-1)
        edge = ad @ weights
        if time_weight > 0.0:
            edge += time_weight * np.max(ad * inv_v, axis=-1)
        total = cost[src, None] + np.where(ok, edge, np.inf)
        new = np.full(q.shape[1], np.inf)
        if src.size and dst.size:
            pick = np.argmin(total, axis=0)
            back[i + 1, dst] = src[pick]
            new[dst] = total[pick, np.arange(dst.size)] + node[i + 1, dst]
        cost = new
        if not np.isfinite(cost).any():
            return None
    end = int(np.argmin(cost))
    if not math.isfinite(cost[end]):
        return None
    idx = np.empty(N, dtype=np.int64)
    idx[-1] = end
    for i in range(N - 1, 0, -1):
        idx[i - 1] = back[i, idx[i]]
    return idx, float(cost[end])


def joint_penalties(
    q: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    margin: float,
    margin_threshold: float,
    singularity: float,
    singularity_threshold: float,
    theta6_offset: float = 0.0,
) -> FloatArray:
    """The node penalty of :func:`node_costs` for explicit joint vectors ``(..., 7)``, ``(...)``.

    ``theta6_offset``: the machine file's wrist2 offset (D-H theta6 = wrist2 + offset) [rad].
    """
    out = singularity * ramp(np.abs(np.sin(q[..., 5] + theta6_offset)), singularity_threshold)
    for j in range(7):
        if math.isfinite(lower[j]) and math.isfinite(upper[j]):
            rng = upper[j] - lower[j]
            m = np.minimum(q[..., j] - lower[j], upper[j] - q[..., j]) / rng
            out = out + margin * ramp(m, margin_threshold)
    return out


def exhaustive_search(
    sol: IKSolutions,
    node: FloatArray,
    dt: FloatArray,
    v_max: FloatArray,
    weights: FloatArray,
) -> float:
    """Brute force over every node sequence (tiny instances only); the optimal cost or inf."""
    inst = instance(sol, node, dt, v_max, weights, False)
    N, M = node.shape[1], node.shape[2]
    q = _slot_joints(inst)
    best = math.inf

    def walk(i: int, s: int, j: int, acc: float) -> None:
        nonlocal best
        if acc >= best:
            return
        if i == N - 1:
            best = acc
            return
        for s2 in range(N_SLOTS):
            for j2 in range(M):
                c = node[s2, i + 1, j2]
                if not math.isfinite(c):
                    continue
                d = np.abs(q[i + 1, s2, j2] - q[i, s, j])
                if np.all(d <= inst.dq_max[i]):
                    walk(i + 1, s2, j2, acc + float(d @ inst.weights) + c)

    for s0 in range(N_SLOTS):
        for j0 in range(M):
            if math.isfinite(node[s0, 0, j0]):
                walk(0, s0, j0, float(node[s0, 0, j0]))
    return best
