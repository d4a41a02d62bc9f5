"""The vectorised distances from the mandrel solid: the reference the compiled ones are held to.

These are the numpy implementations afpsim shipped before the distances were
compiled (:mod:`afpsim.distance_kernel`, operation for operation the same
arithmetic): ``tests/test_clearance_bounds.py`` holds the two to 1e-15 m.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from afpsim.clearance import AxleStubs, end_discs
from afpsim.mandrel import SDuct

FloatArray = NDArray[np.float64]


def _section_gap(
    duct: SDuct,
    x: FloatArray,
    y2: FloatArray,
    pz: FloatArray,
    s: FloatArray,
    signed: bool = True,
    cos_sin: tuple[FloatArray, FloatArray] | None = None,
) -> FloatArray:
    """Signed distance of points from the section circles at stations ``s`` ``(..., n)``, squared, with its sign.

    The points are given by their axial station ``x`` (``p_x + L/2``), ``y2``
    (``p_y^2``) and ``pz`` ``(n,)``. The section at s is the circle of radius
    R(s) round c(s) in the plane normal to the centreline: a point at axial
    offset ``a`` and in-plane distance ``rho`` from c(s) is
    ``sqrt(a^2 + (rho - R)^2)`` from it. Returns ``copysign(a^2 + gap^2, gap)``
    (``a^2 + gap^2`` without ``signed``: the same numbers' magnitudes).
    ``cos_sin``: ``cos(pi s / L)`` and ``sin(pi s / L)`` if known (they are overwritten).
    """
    L, h2 = duct.length_m, 0.5 * duct.offset_m
    w = math.pi / L
    if cos_sin is None:
        ws = w * s
        z1 = np.sin(ws)
        vz = np.cos(ws, out=ws)
    else:
        vz, z1 = cos_sin
    z1 *= -h2 * w
    vz *= h2
    np.subtract(pz, vz, out=vz)
    vx = x - s
    a2 = vz * z1
    a2 += vx
    a2 *= a2
    z1 *= z1
    z1 += 1.0
    a2 /= z1  # squared distance along the unit tangent (1, 0, z1) / |c'|
    vx *= vx
    vx += y2
    vz *= vz
    vx += vz
    vx -= a2  # rho^2
    radius = _radius(duct, s)
    np.maximum(vx, 0.0, out=vx)
    gap = np.sqrt(vx, out=vx)
    gap -= radius
    if not signed:
        gap *= gap
        gap += a2
        return gap
    out: FloatArray = np.copysign(a2 + gap * gap, gap)
    return out


def _radius(duct: SDuct, s: FloatArray) -> FloatArray:
    """Section radius at stations ``s`` [m] (:meth:`SDuct.radius`'s polynomial, by Horner in place), ``s.shape``."""
    v = s * (-1.0 / duct.length_m)
    v += 1.0  # 1 - s / L
    r = v * 3.0
    r -= 4.0
    r *= v
    r *= v
    r *= v  # v^3 (3 v - 4)
    r *= duct.face_radius_m - duct.throat_radius_m
    r += duct.face_radius_m  # R_t + (R_f - R_t) (1 + v^3 (3 v - 4))
    return r


_SIDES = np.array([-1.0, 0.0, 1.0])[:, None]


def _stations(w: float, L: float, s: FloatArray, step: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Stations ``s - step, s, s + step`` clipped to ``[0, L]`` ``(3, n)``, and their ``cos(w t)``, ``sin(w t)``.

    One cosine and sine per point: the outer stations' by the angle sum (within
    a few 1e-16 of ``np.cos``, ``np.sin``), the clipped ones' at the ends exactly.
    """
    t = s + step * _SIDES
    c = np.empty_like(t)
    sn = np.empty_like(t)
    ws = w * s
    np.cos(ws, out=c[1])
    np.sin(ws, out=sn[1])
    cd, sd = math.cos(w * step), math.sin(w * step)
    c0d, s0d, c0s, s0s = c[1] * cd, sn[1] * cd, c[1] * sd, sn[1] * sd
    np.add(c0d, s0s, out=c[0])
    np.subtract(s0d, c0s, out=sn[0])
    np.subtract(c0d, s0s, out=c[2])
    np.add(s0d, c0s, out=sn[2])
    low, high = t[0] < 0.0, t[2] > L
    if low.any():
        for row, value in ((t, 0.0), (c, 1.0), (sn, 0.0)):
            np.copyto(row[0], value, where=low)
    if high.any():
        for row, value in ((t, L), (c, math.cos(w * L)), (sn, math.sin(w * L))):
            np.copyto(row[2], value, where=high)
    return t, c, sn


def _parabola_step(
    duct: SDuct, x: FloatArray, y2: FloatArray, pz: FloatArray, s: FloatArray, step: float
) -> FloatArray:
    """Stations ``s (n,)`` moved to the vertex of the parabola through the section gaps at ``s - step, s, s + step``.

    The move is 0 where the parabola opens downwards, at most 0.05 m, and the
    station stays in ``[0, L]``; a new array.
    """
    L = duct.length_m
    t, c, sn = _stations(math.pi / L, L, s, step)
    gm, g0, gp = _section_gap(duct, x, y2, pz, t, signed=False, cos_sin=(c, sn))
    curv = gp - 2.0 * g0
    curv += gm
    up = curv > 0.0
    gp -= gm
    gp *= -0.5 * step
    np.copyto(curv, 1.0, where=~up)
    gp /= curv
    move = gp
    np.copyto(move, 0.0, where=~up)
    np.maximum(move, -0.05, out=move)  # np.clip's, without its overhead on small arrays
    np.minimum(move, 0.05, out=move)
    move += s
    np.maximum(move, 0.0, out=move)
    np.minimum(move, L, out=move)
    return move


def _centreline_foot(duct: SDuct, x: FloatArray, pz: FloatArray, steps: int = 2) -> FloatArray:
    """Station of the foot of points on the centreline, in ``[0, L]`` ``(n,)``: Newton steps from ``x``.

    ``x``: the points' axial stations ``p_x + L/2``; ``pz``: their heights. The
    foot solves ``(p - c(s)) . c'(s) = 0`` (after two steps a third moves it by < 1e-15 m).
    """
    L, h2 = duct.length_m, 0.5 * duct.offset_m
    w = math.pi / L
    s = np.minimum(np.maximum(x, 0.0), L)
    k1, k2 = -h2 * w, h2 * w * w
    for _ in range(steps):
        ws = w * s
        c = np.cos(ws)
        z1 = np.sin(ws, out=ws)
        z1 *= k1  # centreline slope; its height is h2 c, its curvature term -h2 w^2 c
        dz = h2 * c
        np.subtract(pz, dz, out=dz)
        g = dz * z1
        g += x - s
        z1 *= z1
        dg = -1.0 - z1
        dz *= k2
        dz *= c
        dg -= dz
        g /= dg
        s -= g
        np.maximum(s, 0.0, out=s)
        np.minimum(s, L, out=s)
    return s


def part_distance(duct: SDuct, p_mandrel: FloatArray) -> FloatArray:
    """:func:`afpsim.clearance.part_distance` vectorised (without the axle stubs), ``(...)`` [m]."""
    p = np.asarray(p_mandrel, dtype=float)
    shape = p.shape[:-1]
    p = p.reshape(-1, 3)
    L = duct.length_m
    x = p[:, 0] + 0.5 * L  # axial station of the point's plane
    y2, pz = p[:, 1] * p[:, 1], np.ascontiguousarray(p[:, 2])
    s = _centreline_foot(duct, x, pz)
    # the section circle nearest the point: parabolas through s - step, s, s + step; the last step only
    # where the one before still moved s by more than 1 um (elsewhere it moves it by less than 1e-11 m)
    s = _parabola_step(duct, x, y2, pz, s, 1e-3)
    moved = _parabola_step(duct, x, y2, pz, s, 2e-4)
    again = np.flatnonzero(np.abs(moved - s) > 1e-6)
    s = moved
    if again.size:
        s[again] = _parabola_step(duct, x[again], y2[again], pz[again], s[again], 2e-4)
    g2 = _section_gap(duct, x, y2, pz, s)
    d = np.copysign(np.sqrt(np.abs(g2)), g2)
    # the flat caps: beyond an end plane the nearest point is on the end disc or its rim
    beyond = np.maximum(-x, x - L)
    for (cy, cz, radius), out in zip(end_discs(duct), (x < 0.0, x > L), strict=True):
        if out.any():
            rho = np.hypot(p[out, 1] - cy, p[out, 2] - cz)
            d[out] = np.hypot(beyond[out], np.maximum(rho - radius, 0.0))
    d = np.maximum(d, beyond)
    return d.reshape(shape)


def part_distance_bound(duct: SDuct, p_mandrel: FloatArray) -> FloatArray:
    """:func:`afpsim.clearance.part_distance_bound` vectorised (without the axle stubs), ``(...)`` [m]."""
    p = np.asarray(p_mandrel, dtype=float)
    shape = p.shape[:-1]
    p = p.reshape(-1, 3)
    L, h2 = duct.length_m, 0.5 * duct.offset_m
    w = math.pi / L
    x = p[:, 0] + 0.5 * L
    y2, pz = p[:, 1] * p[:, 1], np.ascontiguousarray(p[:, 2])
    s = _centreline_foot(duct, x, pz, steps=1)
    ws = w * s
    dz = np.cos(ws)
    dz *= -h2
    dz += pz  # p_z - c_z(s0)
    dx = x - s
    f = dx * dx
    f += y2
    f += dz * dz  # D0^2
    half_slope = np.sin(ws, out=ws)
    half_slope *= (-h2 * w) * dz  # c_z'(s0) (p_z - c_z)
    half_slope += dx  # -f'(s0) / 2 = (p - c) . c'
    r_face = max(duct.face_radius_m, duct.throat_radius_m)
    k = abs(duct.face_radius_m - duct.throat_radius_m) / L * 16.0 / 9.0  # max |R'|: 12 v^2 (1 - v) <= 16/9
    mu = np.abs(dx)
    mu += np.sqrt(f)
    mu += r_face - min(duct.face_radius_m, duct.throat_radius_m)  # Delta1
    mu *= h2 * w  # |c_z'| <= h2 w
    mu += np.abs(dz)
    mu *= -h2 * w * w  # |c''| <= h2 w^2
    mu += 1.0
    ok = mu > 4.0 * k * k
    np.maximum(mu, 4.0 * k * k, out=mu)
    shift = half_slope / mu  # the vertex of f's quadratic bound, from s0
    f -= half_slope * shift  # a^2
    np.maximum(f, 0.0, out=f)
    lb = np.sqrt(f)
    lb *= np.sqrt(1.0 - k * k / mu)
    shift += s  # the vertex station; R(s) <= R(vertex) + R'max |s - vertex| in [0, L]
    np.maximum(shift, 0.0, out=shift)
    np.minimum(shift, L, out=shift)
    lb -= _radius(duct, shift)
    beyond = np.maximum(-x, x - L)
    if not ok.all():
        far = ~ok  # |p - c(s)| >= the distance from the box [0, L] x {0} x [-h2, h2] round the centreline
        gap = np.maximum(np.abs(pz[far]) - h2, 0.0)
        lb[far] = np.sqrt(np.maximum(beyond[far], 0.0) ** 2 + y2[far] + gap * gap) - r_face
    lb -= 1e-12  # rounding
    out: FloatArray = np.maximum(lb, beyond)
    return out.reshape(shape)


def axle_distance(axle: AxleStubs, p: FloatArray) -> FloatArray:
    """Distance from the axle stubs [m], ``(...)``."""
    ax = np.abs(p[..., 0])
    along = np.maximum(np.maximum(axle.x_lo - ax, ax - axle.x_hi), 0.0)
    out: FloatArray = np.sqrt(along**2 + p[..., 1] ** 2 + (p[..., 2] - axle.axis_z) ** 2) - axle.radius
    return out
