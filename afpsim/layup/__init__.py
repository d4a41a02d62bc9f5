"""Whole plies on the S-inlet: course strategies, tow cut/add against a coverage rule, coverage maps.

Layer: imports core modules (config, errors, mandrel, paths, ...) and itself only.
"""

from afpsim.layup.coverage import PlyCoverage, PlySummary, SteeringViolation, analyse_coverage
from afpsim.layup.plies import PlyLayout, build_plies, build_ply, lay_courses
from afpsim.layup.strategies import STRATEGIES
from afpsim.layup.tows import TowSegments

__all__ = [
    "STRATEGIES",
    "PlyCoverage",
    "PlyLayout",
    "PlySummary",
    "SteeringViolation",
    "TowSegments",
    "analyse_coverage",
    "build_plies",
    "build_ply",
    "lay_courses",
]
