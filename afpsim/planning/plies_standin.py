"""A stand-in for the ply builder (``afpsim.layup``) until it lands: same interface, simplest plies.

Rotational plies of constant-angle courses at ``phi0 = -175 deg + k 360/n``,
``n = ceil(2 pi R_f cos(alpha) / w)`` courses of band width w; 90 deg plies are
one-turn hoops at stations a band width apart. Every tow is laid the full
length of its course (no tow cuts), so coverage figures are not computed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from afpsim.config import Config
from afpsim.mandrel import SDuct
from afpsim.paths import Course, generate_course

FloatArray = NDArray[np.float64]

DEFAULT_PLIES_DEG = (45.0, -45.0, 0.0, 90.0)


@dataclass(frozen=True)
class TowSegments:
    """Laid tow segments of a ply: one entry per segment, arc lengths on its course [m]."""

    course: NDArray[np.int64]
    tow: NDArray[np.int64]
    s_start: FloatArray
    s_end: FloatArray


@dataclass(frozen=True)
class PlyLayout:
    """One ply: its courses and the tow segments laid on them."""

    index: int
    angle_deg: float
    strategy: str
    courses: tuple[Course, ...]
    tows: TowSegments


def _courses(cfg: Config, duct: SDuct, angle: float, max_courses: int) -> list[Course]:
    width = cfg.process.tow_count * cfg.process.tow_width_m
    lo, hi = cfg.course.trim_start_m, duct.length_m - cfg.course.trim_end_m
    if abs(angle) == 90.0:
        n = max(1, math.floor((hi - lo) / width))
        stations = lo + (np.arange(n) + 0.5) * (hi - lo) / n
        cfgs = [
            dataclasses.replace(cfg.course, alpha_deg=angle, s0_m=float(s0), phi0_deg=0.0, turns=1.0) for s0 in stations
        ]
    else:
        n = math.ceil(2.0 * math.pi * duct.face_radius_m * math.cos(math.radians(angle)) / width)
        cfgs = [
            dataclasses.replace(cfg.course, alpha_deg=angle, s0_m=lo, phi0_deg=-175.0 + 360.0 * k / n, turns=0.0)
            for k in range(n)
        ]
    return [generate_course(duct, c, cfg.process) for c in cfgs[:max_courses]]


def build_ply(cfg: Config, index: int, angle_deg: float | None = None, max_courses: int = 10_000) -> PlyLayout:
    """The stand-in ply ``index`` of :data:`DEFAULT_PLIES_DEG` (or at ``angle_deg``)."""
    angle = DEFAULT_PLIES_DEG[index] if angle_deg is None else angle_deg
    duct = SDuct.from_config(cfg.mandrel)
    courses = tuple(_courses(cfg, duct, angle, max_courses))
    n_tows = cfg.process.tow_count
    course_idx = np.repeat(np.arange(len(courses)), n_tows)
    tow = np.tile(np.arange(n_tows), len(courses))
    ends = np.repeat([c.arc_length[-1] for c in courses], n_tows)
    tows = TowSegments(course_idx, tow, np.zeros(len(ends)), ends)
    return PlyLayout(index, angle, "rotational", courses, tows)


def build_plies(
    cfg: Config, plies_deg: tuple[float, ...] = DEFAULT_PLIES_DEG, max_courses: int = 10_000
) -> list[PlyLayout]:
    """Every stand-in ply, in lay-up order."""
    return [build_ply(cfg, i, a, max_courses) for i, a in enumerate(plies_deg)]
