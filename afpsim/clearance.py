"""Machine-part clearance: the distance of the head and arm bodies from the analytic mandrel.

The part is the capped S-duct solid of :class:`afpsim.mandrel.SDuct` (its end
sections lie in the planes x = +-L/2 of frame M, where the centreline is level).
:func:`part_distance` is the signed distance of points from it: the foot
station on the centreline (the nearest point of the canal surface lies in the
section through it, up to the tilt that the varying radius gives the surface,
``R'``), then Newton on the surface parameters from there (which absorbs that
envelope correction exactly), and the flat end caps.

Bodies are proxies, each a set of points in its own frame swept by a radius
(a sphere per point): box faces sampled on a grid (radius 0), capsules as
points along their axis (radius the capsule's). Two frames matter:

- ``tool``: rigid to the tool frame T (roller, nose, head body, wrist3 and the
  wrist2 housing's bounding sphere round the wrist centre). A course pose fixes
  T in M, so these bodies have one clearance per pose whatever the route.
- ``ram``: the wrist1 housing and the ram, a column along world z from the wrist
  centre. The wrist centre is fixed in M per pose; the column's direction in M
  turns with the mandrel angle psi only, so its clearance is a function of
  (pose, psi), the same for every slot.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from afpsim.mandrel import SDuct

FloatArray = NDArray[np.float64]

FRAMES = ("tool", "ram")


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


@functools.lru_cache(maxsize=16)
def end_discs(duct: SDuct) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """The end sections' centres (y, z) in M and radii [m], at s = 0 and s = L (kept per mandrel)."""
    ends = []
    for end in (0.0, duct.length_m):
        centre = duct.centreline(end)
        ends.append((float(centre[1]), float(centre[2]), float(duct.radius(end))))
    return ends[0], ends[1]


def part_distance(duct: SDuct, p_mandrel: FloatArray) -> FloatArray:
    """Signed distance of points from the capped mandrel solid [m], positive outside.

    The nearest point of the canal surface lies on the section circle of some
    station; for a constant radius that is the foot of the point on the
    centreline, and the varying radius moves it by about ``R R'`` along the
    duct (the envelope correction). So: the centreline foot by Newton, then
    the station that minimises the distance from the section circle by
    parabolic steps from there (three; the third only where the second still
    moved the station); then the flat end caps.

    Args:
        duct: The mandrel.
        p_mandrel: Points in M [m], ``(..., 3)``.

    Returns:
        ``(...)`` distances [m].
    """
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
    """A lower bound of the distance from the capped mandrel solid [m], ``(...)``, for a third of the work.

    The solid lies in the union of the balls of radius R(s) round c(s) (each
    section disc does), so its distance is at least ``min_s |p - c(s)| - R(s)``.
    Round the centreline foot s0 (at distance D0) ``f(s) = |p - c(s)|^2`` is
    convex, ``f'' >= 2 mu`` with ``mu = 1 - |c''|max (|p_z - c_z(s0)| + |c_z'|max
    Delta1)`` (``|c'| >= 1``), while ``|s - s0| <= Delta1 = D0 + |x - s0| + R_max - R_min``;
    farther the axial gap alone exceeds ``D0 - R_min``, more than the bound. R grows at most like
    ``R'max |s - s_v|`` from the vertex ``s_v = s0 - f'(s0) / (2 mu)`` of that
    quadratic (clipped to [0, L]). So, with ``a^2 = D0^2 - f'(s0)^2 / (4 mu)``,
    the least is at least ``a sqrt(1 - R'max^2 / mu) - R(s_v)`` (within a
    millimetre or so near the part). Where ``mu <= 4 R'max^2`` (far from it): the distance
    from the box that holds the centreline, less R_face. Then the end planes,
    as in :func:`part_distance`.

    Args:
        duct: The mandrel.
        p_mandrel: Points in M [m], ``(..., 3)``.
    """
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


@dataclass(frozen=True)
class ClearanceBody:
    """One body's proxy: points in its frame swept by a radius, and its thresholds.

    Attributes:
        name: Body name (as in the MJCF and the report).
        frame: ``"tool"`` (points in T) or ``"ram"`` (points as (0, 0, t): t [m]
            up the world-vertical column from the wrist centre).
        points: Sample points in the frame [m], ``(n, 3)``.
        radius: Swept radius round every point [m].
        min_clearance: Hard minimum [m]: less is a collision.
        soft_clearance: Below this the DP pays a penalty [m].
        spacing: Largest distance between neighbouring samples [m]; the
            sampled minimum exceeds the true one by at most about
            ``spacing**2 / (8 * R_part)``.
    """

    name: str
    frame: str
    points: FloatArray
    radius: float
    min_clearance: float
    soft_clearance: float
    spacing: float


def _grid(lo: FloatArray, hi: FloatArray, spacing: float) -> FloatArray:
    """Points on a rectangle (one of lo/hi's coordinates equal), ``(n, 3)``, at most ``spacing`` apart."""
    axes = [
        np.linspace(a, b, max(2, math.ceil((b - a) / spacing) + 1)) if b > a else np.array([a])
        for a, b in zip(lo, hi, strict=True)
    ]
    g = np.meshgrid(*axes, indexing="ij")
    return np.stack([v.reshape(-1) for v in g], axis=-1)


def box_surface_points(lo: ArrayLike, hi: ArrayLike, spacing: float, faces: str = "all") -> FloatArray:
    """Grid samples of an axis-aligned box's faces in its frame, ``(n, 3)`` [m].

    ``faces = "lower"`` keeps the face at the box's largest z (towards the
    part, which lies along +z_T) and the half of the four side faces next to
    it: the part's radii are far larger than the head, so it meets that face
    or, beyond the part's ends, the lower sides first. ``"underside"`` keeps
    that face alone (for a box that stays over the part).
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if faces == "underside":
        a = lo.copy()
        a[2] = hi[2]
        return _grid(a, hi, spacing)
    pts = []
    for axis in range(3):
        for value in (lo[axis], hi[axis]):
            a, b = lo.copy(), hi.copy()
            a[axis] = b[axis] = value
            if faces == "lower" and axis == 2 and value == lo[2]:
                continue
            if faces == "lower" and axis != 2:
                a[2] = 0.5 * (lo[2] + hi[2])
            pts.append(_grid(a, b, spacing))
    return np.unique(np.round(np.concatenate(pts), 12), axis=0)


def segment_points(a: ArrayLike, b: ArrayLike, spacing: float) -> FloatArray:
    """Points along a segment at most ``spacing`` apart, ``(n, 3)`` [m]."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = max(2, math.ceil(float(np.linalg.norm(b - a)) / spacing) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    return a + t * (b - a)


def body_clearance(duct: SDuct, body: ClearanceBody, T_mandrel_frame: FloatArray) -> FloatArray:
    """Clearance of a body placed by frames ``(..., 4, 4)`` in M: min over its samples [m], ``(...)``."""
    T = np.asarray(T_mandrel_frame, dtype=float)
    p = np.einsum("...ij,nj->...ni", T[..., :3, :3], body.points) + T[..., None, :3, 3]
    d: FloatArray = part_distance(duct, p).min(axis=-1) - body.radius
    return d


def points_near_part(duct: SDuct, n: int, rng: np.random.Generator, reach: float = 0.2) -> FloatArray:
    """Random points from 0.05 m inside the surface to ``reach`` outside it, past the ends too, ``(n, 3)`` in M [m].

    For checking :func:`part_distance` against another distance (the mesh's).
    """
    s = rng.uniform(-0.15, duct.length_m + 0.15, n)
    phi = rng.uniform(-np.pi, np.pi, n)
    off = rng.uniform(-0.05, reach, n)
    sc = np.clip(s, 0.0, duct.length_m)
    p: FloatArray = duct.point(sc, phi) + off[:, None] * duct.normal(sc, phi)
    p[:, 0] += s - sc
    return p
