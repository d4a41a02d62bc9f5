"""``afpsim ply --out DIR``: build the ply book, analyse its coverage, write the files of DESIGN.md section 7."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from afpsim.budgets import check_plies
from afpsim.config import Config
from afpsim.contracts import COURSES_FILE, COURSES_HEADER, COVERAGE_FIGURE, REPORT_FILE, TOWS_FILE, TOWS_HEADER
from afpsim.errors import ConfigError
from afpsim.files import OutputDir, write_csv, write_json
from afpsim.layup import PlyCoverage, PlyLayout, PlySummary, SteeringViolation, analyse_coverage, build_ply
from afpsim.output.coverage_figure import plot_coverage


@dataclass(frozen=True)
class PartSection:
    """The ``part`` section of report.json; the time keys stay None until the part is planned (the part issue)."""

    plies: tuple[PlySummary, ...]
    layup_time_s: float | None = None
    transit_time_s: float | None = None
    total_time_s: float | None = None


@dataclass(frozen=True, eq=False)
class PlyOutputs:
    """What ``afpsim ply`` computed: the part section, the analysed plies and the wall times [s]."""

    part: PartSection
    coverages: tuple[PlyCoverage, ...]
    build_s: float
    coverage_s: float

    @property
    def violations(self) -> tuple[SteeringViolation, ...]:
        """Every steering violation of every ply."""
        return tuple(v for p in self.part.plies for v in p.steering_violations)


def courses_table(layouts: list[PlyLayout]) -> NDArray[np.float64]:
    """Rows of ``courses.csv``: every course's tool poses in M, ``(rows, 10)``."""
    blocks = [
        np.column_stack(
            [np.full(c.n_samples, lay.index), np.full(c.n_samples, j), c.arc_length, c.p_mandrel_tcp, c.quat_wxyz]
        )
        for lay in layouts
        for j, c in enumerate(lay.courses)
    ]
    return np.concatenate(blocks) if blocks else np.zeros((0, len(COURSES_HEADER)))


def tows_table(layouts: list[PlyLayout]) -> NDArray[np.float64]:
    """Rows of ``tows.csv``: one laid tow segment per row, ``(rows, 5)``."""
    blocks = [
        np.column_stack(
            [np.full(len(lay.tows), lay.index), lay.tows.course, lay.tows.tow, lay.tows.s_start, lay.tows.s_end]
        )
        for lay in layouts
    ]
    return np.concatenate(blocks) if blocks else np.zeros((0, len(TOWS_HEADER)))


def write_ply_outputs(cfg: Config, out_dir: str | Path, ply: int | None = None) -> PlyOutputs:
    """Build and analyse the plies (all, or only ``ply``) and write ``courses.csv``, ``tows.csv``,
    ``coverage.png`` and ``report.json`` into ``out_dir`` (published together, nothing on error).

    Raises:
        ConfigError: for a ply index outside the book.
    """
    count = len(cfg.part.plies_deg)
    if ply is not None and not 0 <= ply < count:
        raise ConfigError(key="--ply", value=ply, allowed=f"0 <= value <= {count - 1}")
    indices = list(range(count)) if ply is None else [ply]
    check_plies(cfg, len(indices))
    t0 = time.perf_counter()
    layouts = [build_ply(cfg, i) for i in indices]
    t1 = time.perf_counter()
    coverages = tuple(analyse_coverage(cfg, lay) for lay in layouts)
    t2 = time.perf_counter()
    result = PlyOutputs(PartSection(tuple(c.summary for c in coverages)), coverages, t1 - t0, t2 - t1)
    report: dict[str, Any] = {
        "part": result.part,
        "timings": {"build_s": result.build_s, "coverage_s": result.coverage_s},
        "config": dataclasses.asdict(cfg),
    }
    with OutputDir(out_dir) as out:
        write_csv(out.path(COURSES_FILE), COURSES_HEADER, courses_table(layouts))
        write_csv(out.path(TOWS_FILE), TOWS_HEADER, tows_table(layouts))
        plot_coverage(coverages, out.path(COVERAGE_FIGURE))
        write_json(out.path(REPORT_FILE), report)
    return result
