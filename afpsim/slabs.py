"""The mandrel's collision geometry for MuJoCo: short convex slabs of the solid part.

MuJoCo collides a mesh as its convex hull, and the S-duct is not convex: the
mandrel collides as :func:`collision_slabs`, short convex slabs of the solid
mandrel (each the hull of two neighbouring sections), while the visual mesh
stays whole and collides with nothing. :func:`slab_deviation` measures how far
the slabs' hull faces leave the analytic surface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from afpsim.errors import ConfigError
from afpsim.mandrel import SDuct

FloatArray = NDArray[np.float64]

PHI_SHARE = 0.25
"""Share of the collision tolerance given to the chords round a section (see :func:`collision_slabs`)."""


@dataclass(frozen=True)
class CollisionSlabs:
    """The mandrel's collision representation: convex slabs along its length.

    Slab k is the convex hull of the sections at ``stations[k]`` and
    ``stations[k + 1]``, each a regular polygon of ``n_around`` vertices. The
    vertices lie on circles of radius ``R * 2 / (1 + cos(pi / n_around))``,
    a little outside the section, so that the polygon's edges cross it and the
    chord error round the section is split evenly inside and outside. Then
    every vertex moves ``margin_m`` in along the surface normal: MuJoCo
    holds a contact at the distance of the contact margin, so the surface
    the roller rides on is the slab grown by the margin (which also rounds
    the slab's convex edges a little).

    Attributes:
        stations: Section stations [m], ``(n_slabs + 1,)``.
        n_around: Vertices per section.
        centres: Origin of each slab's mesh in M [m], ``(n_slabs, 3)``.
        vertices: Slab vertices relative to their centre, in M axes [m],
            ``(n_slabs, 2 * n_around, 3)``: section k then section k + 1.
        tolerance_m: The deviation bound the slabs were sized for [m].
        margin_m: Contact margin the vertices were moved in by [m].
    """

    stations: FloatArray
    n_around: int
    centres: FloatArray
    vertices: FloatArray
    tolerance_m: float
    margin_m: float

    @property
    def n_slabs(self) -> int:
        return int(self.centres.shape[0])

    def section_angles(self) -> FloatArray:
        """Angles of the section vertices [rad], ``(n_around,)``."""
        return np.linspace(-math.pi, math.pi, self.n_around, endpoint=False)


def collision_slabs(duct: SDuct, tolerance_m: float, margin_m: float = 0.0) -> CollisionSlabs:
    """Convex slabs whose hull surface stays within ``tolerance_m`` of the mandrel.

    A flat face between sections ``ds`` apart and vertices ``dphi`` apart
    leaves the surface by about ``|e| ds^2 / 8`` along the duct (e = X_ss . N,
    which changes sign between the outside and the inside of the bend, where
    the hull bridges the concave surface) and, with the inflated sections, by
    ``R dphi^2 / 16`` either way round it; the two add up. Of 90 % of the
    bound, :data:`PHI_SHARE` goes round the section and the rest along it,
    where the stations are marched with the largest ``|e|`` over each step,
    so the slabs are shorter where the duct bends most. The facets also tilt
    the contact normal (by up to half a facet angle), which pushes the roller
    sideways: the small share round the section keeps that tilt, the larger
    of the two, near the one along the duct.

    Args:
        duct: The mandrel.
        tolerance_m: Largest allowed distance of the slab surface from the
            analytic surface [m].
        margin_m: Contact margin the slabs are shrunk by [m].
    """
    if not (math.isfinite(tolerance_m) and tolerance_m > 0.0):
        raise ConfigError(f"sim.collision_tolerance_m = {tolerance_m!r} must be > 0")
    budget = 0.9 * tolerance_m
    r_max = max(duct.throat_radius_m, duct.face_radius_m)
    n_around = max(16, math.ceil(2.0 * math.pi / math.sqrt(16.0 * PHI_SHARE * budget / r_max)))
    dphi = 2.0 * math.pi / n_around
    s_budget = budget - r_max * (1.0 - math.cos(0.5 * dphi)) / (1.0 + math.cos(0.5 * dphi))

    # |e| peaks on the outside or the inside of the bend (phi = 0, pi), both on the grid
    s_fine = np.linspace(0.0, duct.length_m, 2001)
    d = duct.derivatives(s_fine[:, None], np.linspace(-math.pi, math.pi, 73)[None, :])
    normal = np.cross(d.X_s, d.X_phi)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    e_max = np.max(np.abs(np.einsum("...i,...i", d.X_ss, normal)), axis=1)
    stations = [0.0]
    while stations[-1] < duct.length_m:
        s0 = stations[-1]
        i0 = int(np.searchsorted(s_fine, s0, side="right")) - 1
        step = math.sqrt(8.0 * s_budget / max(float(e_max[i0]), 1e-9))
        while True:
            i1 = int(np.searchsorted(s_fine, s0 + step, side="right")) + 1
            allowed = math.sqrt(8.0 * s_budget / max(float(e_max[i0:i1].max()), 1e-9))
            if allowed >= step:
                break
            step = 0.98 * allowed
        stations.append(min(s0 + step, duct.length_m))
    s_sec = np.array(stations)
    phi = np.linspace(-math.pi, math.pi, n_around, endpoint=False)
    inflate = 2.0 / (1.0 + math.cos(0.5 * dphi))
    centre_line = duct.centreline(s_sec)
    rings = centre_line[:, None, :] + inflate * (duct.point(s_sec[:, None], phi[None, :]) - centre_line[:, None, :])
    rings -= margin_m * duct.normal(s_sec[:, None], phi[None, :])
    pairs = np.concatenate([rings[:-1], rings[1:]], axis=1)
    # rounded centres and float32-exact offsets keep the written MJCF exact
    centres = np.round(pairs.mean(axis=1), 4)
    vertices = (pairs - centres[:, None, :]).astype(np.float32).astype(np.float64)
    return CollisionSlabs(s_sec, n_around, centres, vertices, tolerance_m, margin_m)


_FACE_SAMPLES = (
    np.array(
        [[6, 0, 0], [0, 6, 0], [0, 0, 6], [3, 3, 0], [0, 3, 3], [3, 0, 3], [2, 2, 2], [4, 1, 1], [1, 4, 1], [1, 1, 4]],
        dtype=float,
    )
    / 6.0
)
"""Barycentric samples of a face: vertices, edge midpoints, centroid, and halfway to each vertex."""


def slab_deviation(duct: SDuct, slabs: CollisionSlabs) -> dict[str, float]:
    """Distance of the slab hulls' wall faces from the analytic surface, measured.

    Every hull face (qhull, as MuJoCo builds it) that joins the two sections
    of a slab is sampled at :data:`_FACE_SAMPLES` and each sample projected
    onto the analytic surface (Newton from the interpolated section
    coordinates, which are within microns of the foot point). The cap faces
    lie inside the solid, between slabs, and are not part of the surface.
    Distances are those of the contact surface, the faces moved out by the
    contact margin.

    Returns:
        ``max_outside_m`` (largest distance outside the surface), ``max_inside_m``
        (largest distance inside, >= 0), ``max_abs_m``, and ``faces``, the
        number of wall faces measured.
    """
    from scipy.spatial import ConvexHull

    n = slabs.n_around
    phi = slabs.section_angles()
    bary = _FACE_SAMPLES
    pts_all, s_all, phi_all = [], [], []
    for k in range(slabs.n_slabs):
        hull = ConvexHull(slabs.vertices[k])
        tri = hull.simplices
        ring = tri // n
        wall = ring.min(axis=1) != ring.max(axis=1)
        tri = tri[wall]
        s_v = slabs.stations[k + (tri // n)]
        phi_v = np.unwrap(phi[tri % n], axis=1)
        pts_all.append(np.einsum("bj,fjk->fbk", bary, slabs.vertices[k][tri] + slabs.centres[k]).reshape(-1, 3))
        s_all.append((s_v @ bary.T).reshape(-1))
        phi_all.append((phi_v @ bary.T).reshape(-1))
    points = np.concatenate(pts_all)
    _, _, dist = duct.project(points, np.concatenate(s_all), np.concatenate(phi_all), iterations=2)
    dist += slabs.margin_m
    return {
        "max_outside_m": float(max(dist.max(), 0.0)),
        "max_inside_m": float(max(-dist.min(), 0.0)),
        "max_abs_m": float(np.abs(dist).max()),
        "faces": int(sum(len(p) for p in pts_all) // len(bary)),
    }
