"""The distance from what turns with the mandrel (the part and its axle stubs), compiled, point by point.

:func:`afpsim.clearance.part_distance` and :func:`afpsim.clearance.part_distance_bound`
(the method is theirs to document) run here as one loop over the points: the
clearance checks make a dozen distance calls per course on a few hundred to a
few thousand points each, where a vectorised version (a few dozen numpy passes,
~0.15 ms of call overhead a call) spent most of its time. That vectorised
version is the tests' reference (``tests/distance_reference.py``), held to
1e-15 m; the arithmetic is the same operation for operation.

Compiled by :func:`afpsim._jit.compiled`: the machine code is cached, so only the
first process on a machine compiles it (where no cache can be written, each process does).

The shape arrays the kernels read:

- ``shape``: ``(L, H / 2, R_face, R_throat, y0, z0, r0, y1, z1, r1)``, the duct
  and its end discs (centre y, z and radius at s = 0 and s = L);
- ``axle``: ``(x_lo, x_hi, radius, axis_z)``, the axle stubs.
"""

from __future__ import annotations

import math

import numpy as np

from afpsim._jit import compiled


@compiled
def _radius(shape: np.ndarray, s: float) -> float:  # pragma: no cover - compiled
    """Section radius at station ``s`` [m]: ``R_t + (R_f - R_t) (1 + v^3 (3 v - 4))``, ``v = 1 - s / L``."""
    L, rf, rt = shape[0], shape[2], shape[3]
    v = s * (-1.0 / L)
    v += 1.0
    r = v * 3.0
    r -= 4.0
    r *= v
    r *= v
    r *= v
    r *= rf - rt
    r += rf
    return r


@compiled
def _gap(
    shape: np.ndarray, x: float, y2: float, pz: float, s: float, c: float, sn: float, signed: bool
) -> float:  # pragma: no cover - compiled
    """Squared distance of a point from the section circle at station ``s``, with the sign of its in-plane gap
    (``signed``; else the magnitude): ``x`` its axial station ``p_x + L/2``, ``y2 = p_y^2``, ``pz``; ``c``, ``sn``
    the cosine and sine of ``pi s / L``. The axial offset ``a`` and the in-plane distance ``rho`` from c(s) give
    ``a^2 + (rho - R)^2``."""
    L, h2 = shape[0], shape[1]
    w = math.pi / L
    z1 = sn * (-h2 * w)
    vz = pz - c * h2
    vx = x - s
    a2 = vz * z1
    a2 += vx
    a2 *= a2
    z1 *= z1
    z1 += 1.0
    a2 /= z1
    vx *= vx
    vx += y2
    vz *= vz
    vx += vz
    vx -= a2
    radius = _radius(shape, s)
    if vx < 0.0:
        vx = 0.0
    gap = math.sqrt(vx) - radius
    if not signed:
        return gap * gap + a2
    return math.copysign(a2 + gap * gap, gap)


@compiled
def _foot(shape: np.ndarray, x: float, pz: float, steps: int) -> float:  # pragma: no cover - compiled
    """Station of the point's foot on the centreline in ``[0, L]``: ``steps`` Newton steps from ``x``."""
    L, h2 = shape[0], shape[1]
    w = math.pi / L
    s = min(max(x, 0.0), L)
    k1, k2 = -h2 * w, h2 * w * w
    for _ in range(steps):
        ws = w * s
        c = math.cos(ws)
        z1 = math.sin(ws) * k1
        dz = pz - h2 * c
        g = dz * z1
        g += x - s
        z1 *= z1
        dg = -1.0 - z1
        dz *= k2
        dz *= c
        dg -= dz
        g /= dg
        s -= g
        s = min(max(s, 0.0), L)
    return s


@compiled
def _parabola(
    shape: np.ndarray, x: float, y2: float, pz: float, s: float, step: float, cd: float, sd: float
) -> float:  # pragma: no cover - compiled
    """Station ``s`` moved to the vertex of the parabola through the section gaps at ``s - step, s, s + step``
    (clipped to ``[0, L]``; 0 where it opens downwards, at most 0.05 m): the outer stations' cosines by the
    angle sum (``cd``, ``sd``: cos and sin of ``pi step / L``), the clipped ones' exactly."""
    L = shape[0]
    w = math.pi / L
    c1, s1 = math.cos(w * s), math.sin(w * s)
    c0d, s0d, c0s, s0s = c1 * cd, s1 * cd, c1 * sd, s1 * sd
    t0, c0, sn0 = s - step, c0d + s0s, s0d - c0s
    t2, c2, sn2 = s + step, c0d - s0s, s0d + c0s
    if t0 < 0.0:
        t0, c0, sn0 = 0.0, 1.0, 0.0
    if t2 > L:
        t2, c2, sn2 = L, math.cos(w * L), math.sin(w * L)
    gm = _gap(shape, x, y2, pz, t0, c0, sn0, False)
    g0 = _gap(shape, x, y2, pz, s, c1, s1, False)
    gp = _gap(shape, x, y2, pz, t2, c2, sn2, False)
    curv = gp - 2.0 * g0
    curv += gm
    move = (gp - gm) * (-0.5 * step) / curv if curv > 0.0 else 0.0
    move = min(max(move, -0.05), 0.05)
    move += s
    return min(max(move, 0.0), L)


@compiled
def _axle(axle: np.ndarray, px: float, py: float, pz: float) -> float:  # pragma: no cover - compiled
    """Distance of one point from the axle stubs [m]."""
    ax = abs(px)
    along = max(max(axle[0] - ax, ax - axle[1]), 0.0)
    dz = pz - axle[3]
    return math.sqrt(along * along + py * py + dz * dz) - axle[2]


@compiled
def distance(
    shape: np.ndarray, axle: np.ndarray, p: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """:func:`afpsim.clearance.part_distance` (with the axle stubs) of points ``p (m, 3)`` [m] into ``out (m,)``."""
    L = shape[0]
    w = math.pi / L
    cd1, sd1 = math.cos(w * 1e-3), math.sin(w * 1e-3)
    cd2, sd2 = math.cos(w * 2e-4), math.sin(w * 2e-4)
    for i in range(p.shape[0]):
        px, py, pz = p[i, 0], p[i, 1], p[i, 2]
        x = px + 0.5 * L
        y2 = py * py
        s = _foot(shape, x, pz, 2)
        s = _parabola(shape, x, y2, pz, s, 1e-3, cd1, sd1)
        moved = _parabola(shape, x, y2, pz, s, 2e-4, cd2, sd2)
        if abs(moved - s) > 1e-6:  # the third step only where the second still moved the station
            moved = _parabola(shape, x, y2, pz, moved, 2e-4, cd2, sd2)
        s = moved
        g2 = _gap(shape, x, y2, pz, s, math.cos(w * s), math.sin(w * s), True)
        d = math.copysign(math.sqrt(abs(g2)), g2)
        beyond = max(-x, x - L)
        if x < 0.0:
            rho = math.hypot(py - shape[4], pz - shape[5])
            d = math.hypot(beyond, max(rho - shape[6], 0.0))
        elif x > L:
            rho = math.hypot(py - shape[7], pz - shape[8])
            d = math.hypot(beyond, max(rho - shape[9], 0.0))
        d = max(d, beyond)
        out[i] = min(d, _axle(axle, px, py, pz))


@compiled
def distance_bound(
    shape: np.ndarray, axle: np.ndarray, p: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """:func:`afpsim.clearance.part_distance_bound` (with the axle stubs) of ``p (m, 3)`` [m] into ``out (m,)``."""
    L, h2, rf, rt = shape[0], shape[1], shape[2], shape[3]
    w = math.pi / L
    r_face = max(rf, rt)
    k = abs(rf - rt) / L * 16.0 / 9.0
    floor = 4.0 * k * k
    for i in range(p.shape[0]):
        px, py, pz = p[i, 0], p[i, 1], p[i, 2]
        x = px + 0.5 * L
        y2 = py * py
        s = _foot(shape, x, pz, 1)
        ws = w * s
        dz = math.cos(ws) * -h2
        dz += pz
        dx = x - s
        f = dx * dx
        f += y2
        f += dz * dz
        half_slope = math.sin(ws) * ((-h2 * w) * dz)
        half_slope += dx
        mu = abs(dx)
        mu += math.sqrt(f)
        mu += r_face - min(rf, rt)
        mu *= h2 * w
        mu += abs(dz)
        mu *= -h2 * w * w
        mu += 1.0
        ok = mu > floor
        mu = max(mu, floor)
        shift = half_slope / mu
        f -= half_slope * shift
        f = max(f, 0.0)
        lb = math.sqrt(f)
        lb *= math.sqrt(1.0 - k * k / mu)
        shift += s
        shift = min(max(shift, 0.0), L)
        lb -= _radius(shape, shift)
        beyond = max(-x, x - L)
        if not ok:
            gap = max(abs(pz) - h2, 0.0)
            b = max(beyond, 0.0)
            lb = math.sqrt(b * b + y2 + gap * gap) - r_face
        lb -= 1e-12
        out[i] = min(max(lb, beyond), _axle(axle, px, py, pz))
