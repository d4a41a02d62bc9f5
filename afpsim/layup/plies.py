"""The ply book: build every ply's courses and laid tow segments (pure, picklable results)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from afpsim.budgets import check_plies, check_raster
from afpsim.config import Config
from afpsim.errors import ConfigError
from afpsim.layup.raster import PlyGrid, ply_grid, tow_cells, tow_geometries
from afpsim.layup.strategies import (
    band_width,
    hoop_courses,
    offset_courses,
    ply_limits,
    rotational_courses,
    trim_margin,
)
from afpsim.layup.tows import CutRule, TowSegments, cut_course, segments_of
from afpsim.mandrel import SDuct
from afpsim.paths import Course


@dataclass(frozen=True, eq=False)
class PlyLayout:
    """One ply: its courses in generation order and the tow segments laid on them.

    Attributes:
        index: Position in ``part.plies_deg`` (lay-up order), 0-based.
        angle_deg: Ply angle from the local axial direction X_s [deg].
        strategy: How the courses were made: ``rotational``, ``steered``,
            ``offset``, ``geodesic`` or ``hoop``.
        courses: The courses (poses in M, sampled by arc length).
        tows: The laid tow segments.
        short_dropped: Segments shorter than ``part.min_tow_length_m`` dropped (c < 0.5).
        short_lengthened: Segments lengthened to the minimum (c >= 0.5).
    """

    index: int
    angle_deg: float
    strategy: str
    courses: tuple[Course, ...]
    tows: TowSegments
    short_dropped: int = 0
    short_lengthened: int = 0

    @property
    def is_hoop(self) -> bool:
        return self.strategy == "hoop"


def is_hoop(angle_deg: float) -> bool:
    """A +-90 deg ply is wound as hoops."""
    return abs(angle_deg) == 90.0


def ply_raster(duct: SDuct, cfg: Config, angle_deg: float) -> PlyGrid:
    """The coverage raster of a ply at this angle (ghost rows wide enough for its courses' overhang).

    Cached: the plies of a book, and a ply's build and its analysis, share one
    raster (read-only arrays).
    """
    s_lo, s_hi = ply_limits(duct, cfg)
    ghost = max(trim_margin(cfg, angle_deg), 0.65 * band_width(cfg)) + 2.0 * cfg.part.raster_cell_m
    return _cached_grid(duct, s_lo, s_hi, ghost, cfg.part.raster_cell_m)


@lru_cache(maxsize=2)
def _cached_grid(duct: SDuct, s_lo: float, s_hi: float, ghost: float, cell_m: float) -> PlyGrid:
    return ply_grid(duct, s_lo, s_hi, ghost, cell_m)


def cut_bin_m(cfg: Config) -> float:
    """Arc-length resolution of tow cuts [m]: the course sample spacing, at least two raster cells."""
    return max(cfg.course.spacing_m, 2.0 * cfg.part.raster_cell_m)


def hoop_turn_m(course: Course) -> float:
    """Arc length of a course's first full turn round the part [m] (inf for a course that never turns fully)."""
    wound = np.abs(np.asarray(course.phi) - course.phi[0])
    if wound[-1] < 2.0 * math.pi:
        return math.inf
    return float(np.interp(2.0 * math.pi, wound, course.arc_length))


def ply_courses(duct: SDuct, cfg: Config, angle_deg: float) -> tuple[str, tuple[Course, ...]]:
    """The strategy used and the courses of a ply at ``angle_deg``, before tow cuts."""
    if is_hoop(angle_deg):
        return "hoop", hoop_courses(duct, cfg, angle_deg)
    strategy = cfg.part.strategy
    if strategy == "offset":
        return strategy, offset_courses(duct, cfg, angle_deg)
    if strategy == "geodesic":
        return strategy, rotational_courses(duct, cfg, angle_deg, "geodesic")
    if strategy == "rotational":
        return strategy, rotational_courses(duct, cfg, angle_deg, "constant_angle")
    courses = rotational_courses(duct, cfg, angle_deg, "steered")
    if strategy == "auto" and all(np.all(c.alpha == math.radians(angle_deg)) for c in courses):
        return "rotational", courses
    return "steered", courses


def build_ply(cfg: Config, index: int) -> PlyLayout:
    """Courses and laid tow segments of ply ``index`` of ``cfg.part.plies_deg``.

    Pure: the result depends on ``cfg`` and ``index`` only.

    Raises:
        ConfigError: for an index outside the ply book.
        InfeasiblePathError: when the strategy cannot make the ply's courses.
    """
    plies = cfg.part.plies_deg
    if not 0 <= index < len(plies):
        raise ConfigError(key="--ply", value=index, allowed=f"0 <= value <= {len(plies) - 1}")
    check_raster(cfg)
    strategy, courses = ply_courses(SDuct.from_config(cfg.mandrel), cfg, plies[index])
    return lay_courses(cfg, index, strategy, courses)


def lay_courses(cfg: Config, index: int, strategy: str, courses: tuple[Course, ...]) -> PlyLayout:
    """Cut the tows of the given courses (in this order) as ply ``index`` of the book; see :func:`build_ply`."""
    angle = cfg.part.plies_deg[index]
    duct = SDuct.from_config(cfg.mandrel)
    grid = ply_raster(duct, cfg, angle)
    occupied = np.zeros(grid.size, dtype=bool)
    s_lo, s_hi = ply_limits(duct, cfg)
    rule = CutRule(cfg.part.coverage, cut_bin_m(cfg), cfg.part.min_tow_length_m, s_lo, s_hi)
    decisions = []
    for course, geom in zip(courses, tow_geometries(duct, courses), strict=True):
        cells = tow_cells(grid, geom, is_hoop(angle))
        turn = hoop_turn_m(course) if is_hoop(angle) else math.inf
        decisions.append(cut_course(grid, occupied, geom, cells, course.length_m, turn, rule))
    tows = segments_of(decisions)
    return PlyLayout(
        index=index,
        angle_deg=angle,
        strategy=strategy,
        courses=courses,
        tows=tows,
        short_dropped=sum(d.short_dropped for d in decisions),
        short_lengthened=sum(d.short_lengthened for d in decisions),
    )


def build_plies(cfg: Config) -> tuple[PlyLayout, ...]:
    """Every ply of the book, in lay-up order; first refused beyond the memory budget (:mod:`afpsim.budgets`)."""
    check_plies(cfg)
    return tuple(build_ply(cfg, i) for i in range(len(cfg.part.plies_deg)))
