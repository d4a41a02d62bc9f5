"""Tow cut and add against the coverage rule (DESIGN.md section 7).

Courses are taken in generation order. Along each tow, in bins of ``bin_m`` of
course arc length, the share f of the tow's area that would lie over material
already there (tows of earlier courses of the ply, or ghost rows beyond the
trims, which are trimmed off) decides: the tow is laid where ``f <= c`` and
``f < 1``, so c = 0 cuts as soon as any of its width would overlap (gaps, no
overlaps), c = 1 only when all of it would (overlaps, no gaps) and c = 0.5
when its centreline would. On the trims the same rule gives a boundary
coverage of c. A hoop's lap is decided against its own first turn.

No tow segment is shorter than ``min_tow_length_m``: a short one is dropped (a
gap) or lengthened to the minimum about its middle and merged with a neighbour
it then reaches (an overlap), whichever the rule weighs cheaper (c = 0 always
drops, c = 1 always lengthens). Both are counted. On the trims a tow ends
exactly where the share of its square end beyond the trim is c.

The segments are a property of the ply: laying its courses in another order or
direction gives the same laminate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from afpsim.layup.raster import PlyGrid, TowCells, TowGeometry

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

_WINDOW = 6
"""Bins each side over which the covered share is averaged (steadies point-sampling noise)."""


@dataclass(frozen=True, eq=False)
class TowSegments:
    """The laid tow segments of a ply, one entry per segment (equal-length arrays).

    Attributes:
        course: Index into ``PlyLayout.courses``, ``(m,)`` int.
        tow: Tow index across the band, 0-based, ``(m,)`` int (tow 0 on the
            ``N x t`` side, offset ``-n/2 w`` along ``y_T``).
        s_start, s_end: Arc lengths on that course [m], ``(m,)``.
        add: True where the segment starts with a tow add inside the ply (not
            on a trim, not at the course start), ``(m,)`` bool.
        cut: True where it ends with a tow cut inside the ply, ``(m,)`` bool.
    """

    course: IntArray
    tow: IntArray
    s_start: FloatArray
    s_end: FloatArray
    add: BoolArray
    cut: BoolArray

    def __len__(self) -> int:
        return int(self.course.shape[0])

    @property
    def tow_cuts(self) -> int:
        """Tow cuts inside the ply."""
        return int(np.count_nonzero(self.cut))

    @property
    def tow_adds(self) -> int:
        """Tow adds (restarts) inside the ply."""
        return int(np.count_nonzero(self.add))


@dataclass(frozen=True)
class CourseTows:
    """The decision for one course.

    Attributes:
        tow, start, end: Per laid segment: its tow and arc-length interval [m].
        add, cut: Per segment, whether its start / end is a tow add / cut inside the ply.
        short_dropped, short_lengthened: Segments below the minimum length.
    """

    tow: tuple[int, ...]
    start: tuple[float, ...]
    end: tuple[float, ...]
    add: tuple[bool, ...]
    cut: tuple[bool, ...]
    short_dropped: int
    short_lengthened: int


@dataclass(frozen=True)
class CutRule:
    """The tow cut rule of a ply.

    Attributes:
        coverage: c in [0, 1], the share of a tow's width allowed over other material.
        bin_m: Arc-length resolution of cuts [m].
        min_tow_length_m: Shortest segment [m].
        s_lo, s_hi: The trims [m].
    """

    coverage: float
    bin_m: float
    min_tow_length_m: float
    s_lo: float
    s_hi: float


def _runs(row: BoolArray) -> list[list[int]]:
    """``[start, end)`` of every run of True."""
    edges = np.diff(np.concatenate([[0], row.astype(np.int8), [0]]))
    return [[int(a), int(b)] for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True)]


Segment = list[Any]
"""``[start_m, end_m, add, cut]`` of one laid segment."""


def _min_length(
    segments: list[Segment], min_m: float, length_m: float, coverage: float
) -> tuple[list[Segment], int, int]:
    """Drop or lengthen one tow's segments shorter than ``min_m``; return them and the dropped / lengthened counts.

    A segment of length x is dropped where ``x c < (min_m - x)(1 - c)`` (c = 0
    always drops, c = 1 always lengthens, c = 0.5 drops those under half the
    minimum). Lengthening moves the ends that are tow cuts or adds inside the
    ply, sharing the growth between them, and merges segments that then meet.
    """
    kept: list[Segment] = []
    dropped = lengthened = 0
    for a, e, add, cut in segments:
        x = e - a
        if x >= min_m - 1e-12:
            kept.append([a, e, add, cut])
            continue
        if x * coverage < (min_m - x) * (1.0 - coverage):
            dropped += 1
            continue
        lengthened += 1
        grow = min_m - x
        back = grow if (add and not cut) else 0.0 if (cut and not add) else 0.5 * grow
        a = max(0.0, a - back)
        e = min(length_m, a + min_m)
        a = max(0.0, e - min_m)
        kept.append([a, e, add, cut])
    merged: list[Segment] = []
    for seg in sorted(kept, key=lambda s: s[0]):
        if merged and seg[0] <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], seg[1])
            merged[-1][3] = seg[3]
        else:
            merged.append(seg)
    return merged, dropped, lengthened


def boundary_margin(geom: TowGeometry, edges: FloatArray, rule: CutRule) -> FloatArray:
    """How far [m] in s each tow's cross-section at ``edges`` is inside the trim rule, ``(tows, edges)``.

    The share of a square tow cross-section beyond a trim is at most c exactly
    where the point at fraction c across it (from the inner side) is on the
    ply: a smooth function of arc length whose zero is the exact tow end.
    """
    s_b = np.stack([np.interp(edges, geom.arc, geom.s[2 * k]) for k in range(geom.tow_count + 1)])
    s_min, s_max = np.minimum(s_b[:-1], s_b[1:]), np.maximum(s_b[:-1], s_b[1:])
    c = rule.coverage
    margin: FloatArray = np.minimum(s_min + c * (s_max - s_min) - rule.s_lo, rule.s_hi - (s_max - c * (s_max - s_min)))
    return margin


def _crossing(edges: FloatArray, h: FloatArray, i: int) -> float:
    """Arc length [m] where h changes sign between ``edges[i]`` and ``edges[i + 1]``."""
    return float(edges[i] + (edges[i + 1] - edges[i]) * h[i] / (h[i] - h[i + 1]))


def _window(x: FloatArray, half: int) -> FloatArray:
    """Sum over ``2 half + 1`` neighbouring bins along the last axis."""
    c = np.cumsum(np.pad(x, ((0, 0), (half + 1, half))), axis=1)
    out: FloatArray = c[:, 2 * half + 1 :] - c[:, : -2 * half - 1]
    return out


def cut_course(
    grid: PlyGrid,
    occupied: BoolArray,
    geom: TowGeometry,
    cells: TowCells,
    length_m: float,
    turn_m: float,
    rule: CutRule,
) -> CourseTows:
    """Decide where each tow of one course is laid, and mark its cells in ``occupied`` (updated in place).

    Args:
        grid: The ply raster.
        occupied: Per flat cell: material of earlier courses there, ``(rows * cols,)`` bool.
        geom: The course's tow boundaries.
        cells: The course's tow cells.
        length_m: Course length [m].
        turn_m: Arc length of one turn for a hoop (its lap is decided after
            the first turn is laid); ``inf`` otherwise.
        rule: The cut rule.
    """
    tows = geom.tow_count
    # a hoop's turns split the bins exactly, so its seam is an exact butt joint
    turn_ends = turn_m * np.arange(1, math.ceil(length_m / turn_m)) if math.isfinite(turn_m) else np.zeros(0)
    edges = np.unique(np.concatenate([np.arange(0.0, length_m, rule.bin_m), turn_ends, [length_m]], dtype=np.float64))
    bins = len(edges) - 1
    h = boundary_margin(geom, edges, rule)
    allowed = (h[:, :-1] >= 0.0) | (h[:, 1:] >= 0.0)
    valid = (cells.arc >= 0.0) & (cells.arc <= length_m)
    flat, tow = cells.flat[valid], cells.tow[valid]
    b = np.clip(np.searchsorted(edges, cells.arc[valid], side="right") - 1, 0, bins - 1)
    key = tow * bins + b
    area = np.where(grid.ghost[flat], 0.0, grid.area.ravel()[flat])
    total = np.bincount(key, area, tows * bins).astype(float).reshape(tows, bins)
    bin_pass = np.searchsorted(turn_ends, edges[:-1], side="right")
    laid = np.zeros((tows, bins), dtype=bool)
    segments: list[list[Segment]] = []
    dropped = lengthened = 0
    for p in range(len(turn_ends) + 1):
        mine = bin_pass[b] == p
        covered = (
            np.bincount(key[mine], area[mine] * occupied[flat[mine]], tows * bins).astype(float).reshape(tows, bins)
        )
        here = bin_pass == p
        window = _window(np.where(here[None, :], total, 0.0), _WINDOW)
        with np.errstate(invalid="ignore", divide="ignore"):
            share = np.where(window > 0.0, _window(covered, _WINDOW) / window, 0.0)
        laid |= allowed & (share <= rule.coverage) & (share < 1.0) & here[None, :]
        segments, dropped, lengthened = [], 0, 0
        for k in range(tows):
            segs, d, g = _min_length(
                _segments(_runs(laid[k]), edges, h[k]), rule.min_tow_length_m, length_m, rule.coverage
            )
            segments.append(segs)
            dropped, lengthened = dropped + d, lengthened + g
        tow_k = [k for k, segs in enumerate(segments) for _ in segs]
        mask = laid_mask(
            TowCells(flat, tow, cells.arc[valid]),
            tow_k,
            [s[0] for x in segments for s in x],
            [s[1] for x in segments for s in x],
        )
        occupied[flat[mask]] = True
    flat_segs = [(k, s) for k, segs in enumerate(segments) for s in segs]
    return CourseTows(
        tuple(k for k, _ in flat_segs),
        tuple(float(s[0]) for _, s in flat_segs),
        tuple(float(s[1]) for _, s in flat_segs),
        tuple(bool(s[2]) for _, s in flat_segs),
        tuple(bool(s[3]) for _, s in flat_segs),
        dropped,
        lengthened,
    )


def _segments(runs: list[list[int]], edges: FloatArray, h: FloatArray) -> list[Segment]:
    """One tow's bin runs as segments with exact ends on the trims, adds and cuts inside the ply flagged.

    Args:
        runs: ``[first_bin, end_bin)`` of each run.
        edges: Bin edges in arc length [m], ``(bins + 1,)``.
        h: :func:`boundary_margin` of the tow at the edges, ``(bins + 1,)``.
    """
    bins = len(edges) - 1
    out: list[Segment] = []
    for a, e in runs:
        start = _crossing(edges, h, a) if h[a] < 0.0 else float(edges[a])
        end = _crossing(edges, h, e - 1) if h[e] < 0.0 else float(edges[e])
        add = bool(a > 0 and h[a - 1] >= 0.0 and h[a] >= 0.0)
        cut = bool(e < bins and h[e] >= 0.0 and h[e + 1] >= 0.0)
        out.append([start, end, add, cut])
    return out


def laid_mask(cells: TowCells, tows: Sequence[int], starts: Sequence[float], ends: Sequence[float]) -> BoolArray:
    """Which cells lie on one of the given segments of their tow (segments of one course)."""
    if len(starts) == 0:
        return np.zeros(len(cells.arc), dtype=bool)
    t, a, e = np.asarray(tows, dtype=float), np.asarray(starts, dtype=float), np.asarray(ends, dtype=float)
    span = float(max(np.max(e), np.max(np.abs(cells.arc)))) * 2.0 + 1.0
    key_start = t * span + a
    order = np.argsort(key_start)
    key_start, key_end = key_start[order], (t * span + e)[order]
    key = cells.tow * span + cells.arc
    i = np.searchsorted(key_start, key, side="right") - 1
    hit = np.zeros(len(key), dtype=bool)
    ok = i >= 0
    hit[ok] = key[ok] < key_end[i[ok]]
    return hit


def segments_of(decisions: list[CourseTows]) -> TowSegments:
    """Collect the courses' segments into one :class:`TowSegments`."""
    course = [c for c, d in enumerate(decisions) for _ in d.tow]
    return TowSegments(
        np.array(course, dtype=np.int64),
        np.array([k for d in decisions for k in d.tow], dtype=np.int64),
        np.array([x for d in decisions for x in d.start], dtype=float),
        np.array([x for d in decisions for x in d.end], dtype=float),
        np.array([x for d in decisions for x in d.add], dtype=bool),
        np.array([x for d in decisions for x in d.cut], dtype=bool),
    )
