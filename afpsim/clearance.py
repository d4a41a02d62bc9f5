"""Machine-part clearance: the distance of the head and arm bodies from the analytic mandrel.

The part is the capped S-duct solid of :class:`afpsim.mandrel.SDuct` (its end
sections lie in the planes x = +-L/2 of frame M, where the centreline is level).
:func:`part_distance` is the signed distance of points from it: the foot
station on the centreline (the nearest point of the canal surface lies in the
section through it, up to the tilt that the varying radius gives the surface,
``R'``), then parabolic steps along the duct to the nearest section circle
(which absorbs that envelope correction), and the flat end caps; compiled
point by point (:mod:`afpsim.distance_kernel`).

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
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from afpsim import distance_kernel
from afpsim._jit import plain
from afpsim.mandrel import SDuct

FloatArray = NDArray[np.float64]

FRAMES = ("tool", "ram")


@functools.lru_cache(maxsize=16)
def end_discs(duct: SDuct) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """The end sections' centres (y, z) in M and radii [m], at s = 0 and s = L (kept per mandrel)."""
    ends = []
    for end in (0.0, duct.length_m):
        centre = duct.centreline(end)
        ends.append((float(centre[1]), float(centre[2]), float(duct.radius(end))))
    return ends[0], ends[1]


@functools.lru_cache(maxsize=16)
def _duct_shape(duct: SDuct) -> tuple[float, ...]:
    """What :mod:`afpsim.distance_kernel` reads of a mandrel: L, H / 2, the radii and the end discs."""
    (y0, z0, r0), (y1, z1, r1) = end_discs(duct)
    return (duct.length_m, 0.5 * duct.offset_m, duct.face_radius_m, duct.throat_radius_m, y0, z0, r0, y1, z1, r1)


@dataclass(frozen=True)
class AxleStubs:
    """The mandrel's axle stubs: cylinders of ``radius`` round the rotation axis (y = 0, z = ``axis_z``) in M
    for ``x_lo <= |x| <= x_hi`` [m]."""

    x_lo: float
    x_hi: float
    radius: float
    axis_z: float = 0.0


_NO_AXLE = AxleStubs(math.inf, math.inf, 0.0)  # |x| - inf < 0 everywhere: infinitely far


def part_distance(duct: SDuct, p_mandrel: FloatArray, axle: AxleStubs | None = None) -> FloatArray:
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
        axle: Also the axle stubs: the distance from the part and them (the lesser).

    Returns:
        ``(...)`` distances [m].
    """
    return _distance(distance_kernel.distance, duct, p_mandrel, axle)


def part_distance_bound(duct: SDuct, p_mandrel: FloatArray, axle: AxleStubs | None = None) -> FloatArray:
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
        axle: Also the axle stubs (their exact distance), as :func:`part_distance`.
    """
    return _distance(distance_kernel.distance_bound, duct, p_mandrel, axle)


def _distance(kernel: Callable[..., None], duct: SDuct, p_mandrel: FloatArray, axle: AxleStubs | None) -> FloatArray:
    """A :mod:`afpsim.distance_kernel` function of points ``(..., 3)`` [m], ``(...)``."""
    p = np.asarray(p_mandrel, dtype=float)
    flat = plain(p.reshape(-1, 3), np.float64)
    out = np.empty(flat.shape[0])
    a = _NO_AXLE if axle is None else axle
    kernel(np.array(_duct_shape(duct)), np.array((a.x_lo, a.x_hi, a.radius, a.axis_z)), flat, out)
    result: FloatArray = out.reshape(p.shape[:-1])
    return result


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
