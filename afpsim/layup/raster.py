"""The ply's (s, phi) raster and the cells each tow of a course covers.

The grid spans the ply between the trims all the way round, plus ghost rows
beyond each trim (material there is trimmed off: the cut rule counts it as
covered, the coverage ignores it). Cell (i, j) has its centre at
``(s_i, phi_j)`` and the true area ``sqrt(E G) ds dphi`` there.

A course's tows are cut out of the band between the geodesic parallels at the
tow boundaries (offsets ``(k - n/2) w`` along ``y_T``, DESIGN.md section 7).
Every boundary is monotone along the scan direction (s for courses, phi for
hoops), so each scan line meets each tow in one interval: the cells whose
centres lie in it are the tow's cells there (point sampling; tows that abut
share no cell and leave none out). Each cell also gets the course arc length
``arc`` of the lateral geodesic through it, by linear interpolation across the
tow, so a square tow cut at ``arc`` is exact to first order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from afpsim.errors import InfeasiblePathError
from afpsim.layup.surface import parallels
from afpsim.mandrel import SDuct
from afpsim.paths import Course

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_EXTRAPOLATE_M = 0.5
"""How far [m] the tow boundaries are continued straight past the course ends (cells there get arc < 0 or > L)."""


@dataclass(frozen=True, eq=False)
class PlyGrid:
    """The raster of one ply.

    Attributes:
        s: Row centres [m], ``(rows,)``, ghost rows included.
        phi: Column centres [rad] in ``[0, 2 pi)``, ``(cols,)``.
        ds, dphi: Row and column pitch [m, rad].
        inside: Rows between the trims, ``(rows,)`` bool.
        area: Cell areas [m^2], ``(rows, cols)``.
        row_length: Length of a cell along phi, ``R(s) dphi`` [m], ``(rows,)``.
        col_length: Length of a cell along s, ``sqrt(E) ds`` [m], ``(rows, cols)``.
        ghost: Per flat cell index: True outside the trims, ``(rows * cols,)``.
    """

    s: FloatArray
    phi: FloatArray
    ds: float
    dphi: float
    inside: NDArray[np.bool_]
    area: FloatArray
    row_length: FloatArray
    col_length: FloatArray
    ghost: NDArray[np.bool_]

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.s), len(self.phi)

    @property
    def size(self) -> int:
        return len(self.s) * len(self.phi)


def ply_grid(duct: SDuct, s_lo: float, s_hi: float, ghost_m: float, cell_m: float) -> PlyGrid:
    """The raster between ``s_lo`` and ``s_hi`` [m] with ``ghost_m`` of ghost rows each side, cells of ~``cell_m``."""
    rows = max(4, math.ceil((s_hi - s_lo) / cell_m))
    ds = (s_hi - s_lo) / rows
    r_max = float(np.max(duct.radius(np.linspace(s_lo, s_hi, 200))))
    cols = max(8, math.ceil(2.0 * math.pi * r_max / cell_m))
    dphi = 2.0 * math.pi / cols
    below = min(math.ceil(ghost_m / ds), math.floor(s_lo / ds))
    above = min(math.ceil(ghost_m / ds), math.floor((duct.length_m - s_hi) / ds))
    s = s_lo + ds * (np.arange(-below, rows + above, dtype=float) + 0.5)
    phi = dphi * (np.arange(cols, dtype=float) + 0.5)
    E, G, _, _ = duct.metric_arrays(s[:, None], phi[None, :])
    sqrt_e = np.sqrt(E)
    inside = (s > s_lo) & (s < s_hi)
    arrays = (
        s,
        phi,
        inside,
        sqrt_e * np.sqrt(G) * ds * dphi,
        np.sqrt(G[:, 0]) * dphi,
        sqrt_e * ds,
        np.repeat(~inside, cols),
    )
    for a in arrays:
        a.setflags(write=False)
    s, phi, inside, area, row_length, col_length, ghost = arrays
    return PlyGrid(s, phi, ds, dphi, inside, area, row_length, col_length, ghost)


@dataclass(frozen=True, eq=False)
class TowCells:
    """The cells the tows of one course cover, one entry per (cell, tow) pair.

    Attributes:
        flat: Flat cell index ``row * cols + col``, ``(m,)``.
        tow: Tow index 0..n-1, ``(m,)``.
        arc: Course arc length of the cell's lateral geodesic [m], ``(m,)``.
    """

    flat: IntArray
    tow: IntArray
    arc: FloatArray


@dataclass(frozen=True, eq=False)
class TowGeometry:
    """The parallels of one course at every half tow width.

    Attributes:
        s, phi, theta: ``(2 n + 1, samples)``: row ``2k`` is the boundary at
            offset ``(k - n/2) w``, row ``2k + 1`` the centre of tow k;
            theta is the fiber direction there [rad].
        arc: The course's arc length at each sample [m], ``(samples,)``.
    """

    s: FloatArray
    phi: FloatArray
    theta: FloatArray
    arc: FloatArray

    @property
    def tow_count(self) -> int:
        return (self.s.shape[0] - 1) // 2


def tow_geometries(duct: SDuct, courses: tuple[Course, ...] | list[Course]) -> list[TowGeometry]:
    """Tow boundaries of each course as geodesic parallels, all courses in one march; tow centres midway."""
    if not courses:
        return []
    process = courses[0].process
    n, w = process.tow_count, process.tow_width_m
    s, phi, theta = (np.concatenate([np.asarray(getattr(c, name)) for c in courses]) for name in ("s", "phi", "alpha"))
    bounds = parallels(duct, s, phi, theta, (np.arange(n + 1, dtype=float) - 0.5 * n) * w)
    rows = []
    for b in bounds:
        full = np.empty((2 * n + 1, b.shape[1]))
        full[0::2] = b
        full[1::2] = 0.5 * (b[:-1] + b[1:])  # O(w^2 kappa) ~ 0.01 mm from the exact centre parallel
        rows.append(full)
    out, first = [], 0
    for c in courses:
        part = slice(first, first + c.n_samples)
        out.append(TowGeometry(rows[0][:, part], rows[1][:, part], rows[2][:, part], np.asarray(c.arc_length)))
        first += c.n_samples
    return out


def _extended(u: FloatArray, v: FloatArray, arc: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Continue a boundary (u increasing) straight past both ends so interpolation extrapolates."""
    du0, du1 = u[1] - u[0], u[-1] - u[-2]
    k0, k1 = _EXTRAPOLATE_M / max(abs(du0), 1e-12), _EXTRAPOLATE_M / max(abs(du1), 1e-12)
    u_ext = np.concatenate([[u[0] - k0 * du0], u, [u[-1] + k1 * du1]])
    v_ext = np.concatenate([[v[0] - k0 * (v[1] - v[0])], v, [v[-1] + k1 * (v[-1] - v[-2])]])
    l_ext = np.concatenate([[arc[0] - k0 * (arc[1] - arc[0])], arc, [arc[-1] + k1 * (arc[-1] - arc[-2])]])
    return u_ext, v_ext, l_ext


def _intervals(u_q: FloatArray, U: FloatArray, V: FloatArray, L: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Each boundary's v and arc at the scan lines ``u_q``: two ``(boundaries, lines)`` arrays."""
    v_q = np.empty((U.shape[0], len(u_q)))
    l_q = np.empty_like(v_q)
    for b in range(U.shape[0]):
        u, v, arc = U[b], V[b], L
        if u[-1] < u[0]:
            u, v, arc = u[::-1], v[::-1], arc[::-1]
        if np.any(np.diff(u) <= 0.0):
            raise InfeasiblePathError(
                "a tow boundary turns back along the scan direction",
                hint="allowed: courses whose band stays monotone in s (|alpha| < 90 deg) or in phi (hoops)",
            )
        u_e, v_e, l_e = _extended(u, v, arc)
        v_q[b] = np.interp(u_q, u_e, v_e)
        l_q[b] = np.interp(u_q, u_e, l_e)
    return v_q, l_q


def _expand(lo_idx: IntArray, counts: IntArray) -> tuple[IntArray, IntArray]:
    """``(interval, index)`` of every integer in ``[lo_idx[k], lo_idx[k] + counts[k])``, all intervals at once."""
    counts = np.maximum(counts, 0)
    owner = np.repeat(np.arange(len(counts)), counts)
    offsets = np.cumsum(counts) - counts
    idx = lo_idx[owner] + (np.arange(int(counts.sum())) - offsets[owner])
    return owner, idx


def tow_cells(grid: PlyGrid, geom: TowGeometry, hoop: bool) -> TowCells:
    """Every cell covered by every tow of the course (its whole length; segments select later).

    Args:
        grid: The ply raster.
        geom: The course's tow boundaries.
        hoop: Scan along phi (columns) instead of along s (rows).
    """
    bounds = slice(0, None, 2)
    S, P, L = geom.s[bounds], geom.phi[bounds], geom.arc
    rows, cols = grid.shape
    if hoop:
        lo_u, hi_u = float(P.min()), float(P.max())
        turns = np.arange(math.floor(lo_u / (2 * math.pi)) - 1, math.ceil(hi_u / (2 * math.pi)) + 1)
        u_all = (grid.phi[None, :] + 2.0 * math.pi * turns[:, None]).ravel()
        line_all = np.tile(np.arange(cols), len(turns))
        keep = (u_all >= lo_u) & (u_all <= hi_u)
        u_q, line = u_all[keep], line_all[keep]
        v_q, l_q = _intervals(u_q, P, S, L)
        v0, dv = grid.s[0] - 0.5 * grid.ds, grid.ds
    else:
        keep = (grid.s >= S.min()) & (grid.s <= S.max())
        line = np.flatnonzero(keep)
        v_q, l_q = _intervals(grid.s[line], S, P, L)
        v0, dv = 0.0, grid.dphi
    a, b = v_q[:-1], v_q[1:]  # (tows, lines)
    la, lb = l_q[:-1], l_q[1:]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    j_lo = np.ceil((lo - v0) / dv - 0.5).astype(np.int64)
    j_hi = np.ceil((hi - v0) / dv - 0.5).astype(np.int64)
    owner, j = _expand(j_lo.ravel(), (j_hi - j_lo).ravel())
    centre = v0 + (j + 0.5) * dv
    aa, bb = a.ravel()[owner], b.ravel()[owner]
    t = (centre - aa) / np.where(bb == aa, 1.0, bb - aa)
    arc = la.ravel()[owner] + t * (lb.ravel()[owner] - la.ravel()[owner])
    tow, q = np.divmod(owner, a.shape[1])
    if hoop:
        ok = (j >= 0) & (j < rows)
        flat = j * cols + line[q]
    else:
        ok = np.ones(len(j), dtype=bool)
        flat = line[q] * cols + np.mod(j, cols)
    return TowCells(flat[ok].astype(np.int64), tow[ok].astype(np.int64), arc[ok])
