"""Coverage of a laid ply on the analytic surface: gaps, overlaps, fiber-angle deviation, steering.

The laid tow segments are rasterised on the ply's (s, phi) grid
(:mod:`afpsim.layup.raster`), each cell weighted by its true area
``sqrt(E G) ds dphi``. A cell is a gap where no tow covers its centre and an
overlap where two or more tows of the ply do. Widths are measured across the
fiber along the scan lines: along phi for courses (times ``|cos alpha|``),
along s for hoops, on the rows at least one tow width inside the trims (the
saw-tooth of square tow ends on a trim is a ply-boundary tolerance, not a gap
between tows; its area still counts). The fiber angle of each laid tow is its own direction at
its own surface points (the geodesic parallel of the course at the tow's
centre) against the ply angle measured there from the local X_s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from afpsim.config import Config
from afpsim.layup.plies import PlyLayout, is_hoop, ply_raster
from afpsim.layup.raster import PlyGrid, TowCells, TowGeometry, tow_cells, tow_geometries
from afpsim.layup.tows import laid_mask
from afpsim.mandrel import SDuct
from afpsim.paths import Course

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class SteeringViolation:
    """A course stretch bent more tightly than the tows can be steered.

    Attributes:
        ply: Ply index.
        course: Course index in the ply.
        l_start_m, l_end_m: Arc-length interval on the course [m].
        radius_m: Smallest steering radius inside it [m].
    """

    ply: int
    course: int
    l_start_m: float
    l_end_m: float
    radius_m: float


@dataclass(frozen=True)
class PlySummary:
    """One ply's figures: the ``part.plies`` entry of report.json (DESIGN.md section 7).

    Shares are fractions of the ply area between the trims; the time keys stay
    None until the part is planned.
    """

    index: int
    angle_deg: float
    strategy: str
    courses: int
    ply_area_m2: float
    gap_area_share: float
    overlap_area_share: float
    max_gap_width_mm: float
    max_overlap_width_mm: float
    max_angle_deviation_deg: float
    rms_angle_deviation_deg: float
    tow_cuts: int
    tow_adds: int
    tow_segments: int
    short_segments_dropped: int
    short_segments_lengthened: int
    min_steering_radius_m: float
    steering_violations: tuple[SteeringViolation, ...]
    layup_time_s: float | None = None
    transit_time_s: float | None = None


@dataclass(frozen=True, eq=False)
class PlyCoverage:
    """Coverage of one ply: its figures (``summary``) and the maps behind them.

    The maps are on the rows between the trims: ``layers`` (rows, cols) int,
    the number of tows over each cell; ``deviation_deg`` (rows, cols), the
    angle deviation of the top tow (last in generation order; NaN where none).
    ``add_sphi`` / ``cut_sphi`` (k, 2): (s [m], phi [rad] in [0, 2 pi)) of tow
    adds and cuts inside the ply; ``violation_sphi`` (k, 2): centreline
    samples of the steering violations.

    Every :class:`PlySummary` field reads through (``cov.gap_area_share`` is
    ``cov.summary.gap_area_share``; ``cov.violations`` its ``steering_violations``).
    """

    summary: PlySummary
    s_m: FloatArray
    phi_rad: FloatArray
    layers: NDArray[np.int32]
    deviation_deg: FloatArray
    add_sphi: FloatArray
    cut_sphi: FloatArray
    violation_sphi: FloatArray

    def __getattr__(self, name: str) -> Any:
        # only reached for names that are not fields; never for 'summary' itself (unpickling asks first)
        if name.startswith("__") or name == "summary":
            raise AttributeError(name)
        return getattr(self.summary, "steering_violations" if name == "violations" else name)


def _tow_theta(geom: TowGeometry, cells: TowCells) -> FloatArray:
    """Fiber direction [rad] of each cell's tow at the cell's arc length."""
    theta = np.empty(len(cells.arc))
    for k in range(geom.tow_count):
        sel = cells.tow == k
        theta[sel] = np.interp(cells.arc[sel], geom.arc, geom.theta[2 * k + 1])
    return theta


def _max_run(mask: BoolArray, length: FloatArray, axis: int, periodic: bool) -> float:
    """Longest run of True along ``axis`` [m].

    Args:
        mask: ``(rows, cols)`` bool.
        length: Each cell's length along ``axis`` [m]: ``(lines,)`` where it is
            constant along each line, else the shape of ``mask``.
        axis: The axis the runs go along.
        periodic: Whether runs wrap round the end of a line.
    """
    if not mask.any():
        return 0.0
    m = np.moveaxis(mask, axis, -1)
    lines, n = m.shape
    per_line = length.ndim == 1
    w = None if per_line else np.moveaxis(length, axis, -1)
    full = float(np.max(length * n if w is None else np.sum(w, axis=-1)))
    if periodic:
        m = np.concatenate([m, m], axis=-1)
        w = None if w is None else np.concatenate([w, w], axis=-1)
    width = m.shape[1] + 2
    flags = np.zeros((lines, width), dtype=np.int8)
    flags[:, 1:-1] = m
    step = np.diff(flags.ravel())
    starts, ends = np.flatnonzero(step == 1), np.flatnonzero(step == -1)
    if w is None:
        runs = (ends - starts) * length[starts // width]
    else:
        padded = np.zeros((lines, width))
        padded[:, 1:-1] = w
        csum = np.cumsum(padded.ravel())
        runs = csum[ends] - csum[starts]
    return min(float(np.max(runs)), full)


def _widths(grid: PlyGrid, layers: NDArray[np.int32], angle_deg: float, edge_m: float) -> tuple[float, float]:
    """Widest gap and overlap across the fiber [m], on the rows at least ``edge_m`` inside the trims."""
    s = grid.s[grid.inside]
    keep = (s >= s[0] - 0.5 * grid.ds + edge_m) & (s <= s[-1] + 0.5 * grid.ds - edge_m)
    layers = layers[keep]
    if is_hoop(angle_deg):
        length, axis, periodic, factor = grid.col_length[grid.inside][keep], 0, False, 1.0
    else:
        length, axis, periodic = grid.row_length[grid.inside][keep], 1, True
        factor = abs(math.cos(math.radians(angle_deg)))
    gap = _max_run(layers == 0, length, axis, periodic) * factor
    over = _max_run(layers >= 2, length, axis, periodic) * factor
    return gap, over


def _sphi(geom: TowGeometry, tow: int, arc: float) -> tuple[float, float]:
    row = 2 * tow + 1
    return float(np.interp(arc, geom.arc, geom.s[row])), float(
        np.interp(arc, geom.arc, geom.phi[row]) % (2.0 * math.pi)
    )


def _violations(ply: int, index: int, course: Course) -> list[tuple[SteeringViolation, FloatArray]]:
    """The course's steering violations with their centreline samples ``(k, 2)`` of (s [m], phi [rad])."""
    out = []
    for lo, hi in course.violations:
        sel = (course.arc_length >= lo) & (course.arc_length <= hi)
        kappa = float(np.max(np.abs(course.kappa_g[sel]))) if sel.any() else 1.0 / course.min_radius_m
        mark = np.stack([course.s[sel], np.mod(course.phi[sel], 2.0 * math.pi)], axis=-1)
        out.append((SteeringViolation(ply, index, lo, hi, 1.0 / kappa), mark))
    return out


def analyse_coverage(cfg: Config, layout: PlyLayout) -> PlyCoverage:
    """Rasterise the laid tows of a ply and measure gaps, overlaps, angle deviation and steering.

    Pure: the result depends on the arguments only.
    """
    duct = SDuct.from_config(cfg.mandrel)
    grid = ply_raster(duct, cfg, layout.angle_deg)
    hoop = is_hoop(layout.angle_deg)
    alpha = math.radians(layout.angle_deg)
    top = np.full(grid.size, np.nan)
    area_flat = grid.area.ravel()
    in_ply = ~grid.ghost
    sum_sq = sum_area = dev_max = 0.0
    adds: list[tuple[float, float]] = []
    cuts: list[tuple[float, float]] = []
    marks: list[FloatArray] = []
    violations = []
    t = layout.tows
    laid_flat = []
    for c, (course, geom) in enumerate(zip(layout.courses, tow_geometries(duct, layout.courses), strict=True)):
        cells = tow_cells(grid, geom, hoop)
        mine = t.course == c
        laid = laid_mask(cells, t.tow[mine], t.s_start[mine], t.s_end[mine])
        flat = cells.flat[laid]
        laid_flat.append(flat)
        dev = (_tow_theta(geom, cells)[laid] - alpha + 0.5 * math.pi) % math.pi - 0.5 * math.pi
        top[flat] = np.degrees(dev)
        w = area_flat[flat] * in_ply[flat]
        sum_sq += float(np.sum(w * dev**2))
        sum_area += float(np.sum(w))
        if np.any(in_ply[flat]):
            dev_max = max(dev_max, float(np.max(np.abs(dev[in_ply[flat]]))))
        adds += [
            _sphi(geom, int(k), float(a)) for k, a in zip(t.tow[mine & t.add], t.s_start[mine & t.add], strict=True)
        ]
        cuts += [_sphi(geom, int(k), float(e)) for k, e in zip(t.tow[mine & t.cut], t.s_end[mine & t.cut], strict=True)]
        for v, mark in _violations(layout.index, c, course):
            violations.append(v)
            marks.append(mark)
    rows = grid.shape
    counts = np.bincount(np.concatenate(laid_flat), minlength=grid.size) if laid_flat else np.zeros(grid.size, int)
    layers = counts.reshape(rows)[grid.inside].astype(np.int32)
    area = grid.area[grid.inside]
    ply_area = float(area.sum())
    gap_w, over_w = _widths(grid, layers, layout.angle_deg, cfg.process.tow_width_m)
    radii = [c.min_radius_m for c in layout.courses]
    summary = PlySummary(
        index=layout.index,
        angle_deg=layout.angle_deg,
        strategy=layout.strategy,
        courses=len(layout.courses),
        ply_area_m2=ply_area,
        gap_area_share=float(area[layers == 0].sum() / ply_area),
        overlap_area_share=float(area[layers >= 2].sum() / ply_area),
        max_gap_width_mm=1e3 * gap_w,
        max_overlap_width_mm=1e3 * over_w,
        max_angle_deviation_deg=math.degrees(dev_max),
        rms_angle_deviation_deg=math.degrees(math.sqrt(sum_sq / sum_area)) if sum_area > 0 else 0.0,
        tow_cuts=t.tow_cuts,
        tow_adds=t.tow_adds,
        tow_segments=len(t),
        short_segments_dropped=layout.short_dropped,
        short_segments_lengthened=layout.short_lengthened,
        min_steering_radius_m=min(radii) if radii else math.inf,
        steering_violations=tuple(violations),
    )
    return PlyCoverage(
        summary=summary,
        s_m=grid.s[grid.inside],
        phi_rad=grid.phi,
        layers=layers,
        deviation_deg=top.reshape(rows)[grid.inside],
        add_sphi=np.array(adds, dtype=float).reshape(-1, 2),
        cut_sphi=np.array(cuts, dtype=float).reshape(-1, 2),
        violation_sphi=np.concatenate(marks) if marks else np.zeros((0, 2)),
    )
