"""The pace refinement's objective, compiled: one call per evaluation instead of ~60 numpy calls.

:func:`afpsim.planning.pace.pace_refine` minimises, by a few dozen evaluations,
the time estimate of :class:`afpsim.planning.pace.Pace` plus the limit and
singularity penalties, as a function of the change of psi(s) on ~100 points.
Vectorised (the tests' reference, ``tests/test_pace.py``), an
evaluation is some sixty numpy calls on arrays of a few hundred numbers, so it
is all call overhead. :func:`objective` is the same arithmetic in one loop nest
compiled by numba: the closed form of :class:`afpsim.planning.refine.BranchPath`
(joints and dq/dpsi), the estimate, the penalties and the chain rule back to
the spline coefficients. Its sums run in a fixed order where numpy's use BLAS
and pairwise summation, so the two agree to rounding (1e-12 relative), not bit
for bit.

Compiled by :func:`afpsim._jit.compiled`: the machine code is cached, so only the
first process on a machine compiles it (where no cache can be written, each process does).
"""

from __future__ import annotations

import math

import numpy as np

from afpsim._jit import compiled

TWO_PI = 2.0 * math.pi


@compiled
def _wrap(a: float) -> float:  # pragma: no cover - compiled
    """:func:`afpsim.intervals.wrap_angle` of one angle."""
    return (a + math.pi) % TWO_PI - math.pi


@compiled
def _hinge(x: float, soft: float) -> tuple[float, float]:  # pragma: no cover - compiled
    """:func:`afpsim.planning.pace._hinge` of one number: the rounded max(x, 0) and its derivative."""
    y = min(max(x, 0.0), soft)
    return max(x - soft, 0.0) + y * y * (0.5 / soft), y * (1.0 / soft)


@compiled
def objective(
    x: np.ndarray,
    psi0: np.ndarray,
    B: np.ndarray,
    C0: np.ndarray,
    C1: np.ndarray,
    C2: np.ndarray,
    flip: np.ndarray,
    offset: np.ndarray,
    q7_near: np.ndarray,
    h: np.ndarray,
    iv: np.ndarray,
    ia: np.ndarray,
    v_cap: float,
    lo: np.ndarray,
    hi: np.ndarray,
    theta: float,
    floor: float,
    penalty: float,
    soft: float,
    tiny: float,
) -> tuple[float, np.ndarray]:  # pragma: no cover - compiled
    """The pace objective at spline coefficients ``x (K,)`` and its gradient ``(K,)``.

    Args:
        x: Coefficients of the change of psi.
        psi0: The route's psi at the points ``(m,)`` [rad].
        B: The change's basis at the points ``(m, K)``.
        C0, C1, C2: The closed form's coefficient rows of the points ``(m, 8)``.
        flip: Points on the b = -1 wrist branch ``(m,)``.
        offset: D-H theta offsets of wrist1..3 ``(3,)`` [rad].
        q7_near: wrist3 to stay near ``(m,)`` [rad].
        h: Arc-length steps between the points ``(m - 1,)`` [m].
        iv, ia: Inverse velocity and acceleration limits (times the limit fraction) ``(7,)``.
        v_cap: Lay-up speed [m/s].
        lo, hi: Joint limits ``(7,)`` (inf where unlimited).
        theta: wrist2's D-H theta offset [rad].
        floor: Singularity floor of |sin theta6| of the penalty.
        penalty: Weight of the quadratic penalties.
        soft, tiny: The hinge's corner width [s/m] and the smoothing of |x| at 0.
    """
    m, K = B.shape
    q = np.empty((m, 7))
    dq = np.empty((m, 7))
    for i in range(m):
        psi = psi0[i]
        for k in range(K):
            psi += B[i, k] * x[k]
        c, s = math.cos(psi), math.sin(psi)
        e = np.empty(8)
        d = np.empty(8)
        for r in range(8):
            e[r] = C0[i, r] + C1[i, r] * c + C2[i, r] * s
            d[r] = C2[i, r] * c - C1[i, r] * s
        q[i, 0] = psi
        q[i, 1], q[i, 2], q[i, 3] = e[0], e[1], e[2]
        r2 = e[3] * e[3] + e[4] * e[4]
        s6 = math.sqrt(r2)
        w0 = math.atan2(e[4], e[3])
        w1 = math.atan2(s6, e[5])
        w2 = math.atan2(e[7], e[6])
        if offset[0] != 0.0:
            w0 = _wrap(w0 - offset[0])
        if offset[1] != 0.0:
            w1 = _wrap(w1 - offset[1])
        if offset[2] != 0.0:
            w2 = _wrap(w2 - offset[2])
        if flip[i]:
            q[i, 4] = w0 - math.copysign(math.pi, w0)
            q[i, 5] = _wrap(-w1 - 2.0 * offset[1]) if offset[1] != 0.0 else -w1
            q6 = w2 - math.copysign(math.pi, w2)
        else:
            q[i, 4] = w0
            q[i, 5] = w1
            q6 = w2
        q[i, 6] = q6 + TWO_PI * np.rint((q7_near[i] - q6) / TWO_PI)
        dq[i, 0] = 1.0
        dq[i, 1], dq[i, 2], dq[i, 3] = d[0], d[1], d[2]
        ds6 = (e[3] * d[3] + e[4] * d[4]) / s6
        dq[i, 4] = (e[3] * d[4] - e[4] * d[3]) / r2
        sign = -1.0 if flip[i] else 1.0
        dq[i, 5] = sign * (e[5] * ds6 - s6 * d[5]) / (r2 + e[5] * e[5])
        dq[i, 6] = (e[6] * d[7] - e[7] * d[6]) / (e[6] * e[6] + e[7] * e[7])
    # the estimate: velocity terms at the midpoints, curvature terms at the interior points
    inv = 1.0 / v_cap
    J = 0.0
    d1 = np.empty((m - 1, 7))
    g1 = np.empty((m - 1, 7))
    for i in range(m - 1):
        for j in range(7):
            v = (q[i + 1, j] - q[i, j]) * (1.0 / h[i])
            d1[i, j] = v
            a1 = math.sqrt(v * v + tiny)
            e1, ge1 = _hinge(a1 * iv[j] - inv, soft)
            J += h[i] * e1
            g1[i, j] = ge1 * v / a1 * (h[i] * iv[j])
    for i in range(m - 2):
        hm = 0.5 * (h[i + 1] + h[i])
        for j in range(7):
            v = (d1[i + 1, j] - d1[i, j]) * (1.0 / hm)
            a2 = math.sqrt(v * v + tiny)
            r2 = math.sqrt(a2 * ia[j])
            e2, ge2 = _hinge(r2 - inv, soft)
            J += hm * e2
            g2 = ge2 * v / (r2 * a2) * (0.5 * ia[j])
            g1[i + 1, j] += g2
            g1[i, j] -= g2
    # ramps from and to rest: v_cap * (sum_j (d1_j / A_j)^8)^(1/8)
    for i in (0, m - 2):
        acc = 0.0
        for j in range(7):
            y = d1[i, j] * ia[j]
            y2 = y * y
            acc += (y2 * y2) * (y2 * y2)
        mm = acc**0.125
        J += v_cap * mm
        if mm > 0.0:
            f = v_cap * mm**-7
            for j in range(7):
                y = d1[i, j] * ia[j]
                y2 = y * y
                g1[i, j] += f * ia[j] * (y2 * y2 * y2 * y)
    # back through d1 = diff(q) / h, then the penalties, then dq/dpsi and the basis
    gpsi = np.zeros(m)
    over2 = 0.0
    for i in range(m):
        sn = math.sin(q[i, 5] + theta)
        under = max(floor - abs(sn), 0.0)
        over2 += under * under
        g = 0.0
        for j in range(7):
            gq = 0.0
            if i < m - 1:
                gq -= g1[i, j] * (1.0 / h[i])
            if i > 0:
                gq += g1[i - 1, j] * (1.0 / h[i - 1])
            over = max(q[i, j] - hi[j], 0.0) - max(lo[j] - q[i, j], 0.0)
            over2 += over * over
            gq += 2.0 * penalty * over
            if j == 5 and under > 0.0:
                sign = 1.0 if sn > 0.0 else (-1.0 if sn < 0.0 else 0.0)  # np.sign
                gq -= 2.0 * penalty * under * sign * math.cos(q[i, 5] + theta)
            g += gq * dq[i, j]
        gpsi[i] = g
    J += penalty * over2
    grad = np.zeros(K)
    for i in range(m):
        for k in range(K):
            grad[k] += B[i, k] * gpsi[i]
    return J, grad
