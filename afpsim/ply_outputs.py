"""``afpsim ply --out DIR``: build the ply book, analyse its coverage, write the files of DESIGN.md section 7.

An app-layer module (it decides which files a command writes); it belongs in
``afpsim/app/`` once the package is layered.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np

from afpsim.config import Config
from afpsim.errors import ConfigError
from afpsim.io import OutputDir, write_csv, write_json
from afpsim.layup import PlyCoverage, PlyLayout, analyse_coverage, build_ply

COURSES_HEADER = ("ply", "course", "s", "x", "y", "z", "qw", "qx", "qy", "qz")
TOWS_HEADER = ("ply", "course", "tow", "s_start", "s_end")


def courses_table(layouts: list[PlyLayout]) -> np.ndarray:
    """Rows of ``courses.csv``: every course's tool poses in M, ``(rows, 10)``."""
    blocks = [
        np.column_stack(
            [np.full(c.n_samples, lay.index), np.full(c.n_samples, j), c.arc_length, c.p_mandrel_tcp, c.quat_wxyz]
        )
        for lay in layouts
        for j, c in enumerate(lay.courses)
    ]
    return np.concatenate(blocks) if blocks else np.zeros((0, len(COURSES_HEADER)))


def tows_table(layouts: list[PlyLayout]) -> np.ndarray:
    """Rows of ``tows.csv``: one laid tow segment per row, ``(rows, 5)``."""
    blocks = [
        np.column_stack(
            [np.full(len(lay.tows), lay.index), lay.tows.course, lay.tows.tow, lay.tows.s_start, lay.tows.s_end]
        )
        for lay in layouts
    ]
    return np.concatenate(blocks) if blocks else np.zeros((0, len(TOWS_HEADER)))


def part_report(cfg: Config, coverages: list[PlyCoverage], timings: dict[str, float]) -> dict[str, Any]:
    """``report.json`` of ``afpsim ply``: the ``part`` section (time keys null until the part is planned)."""
    plies = [{"index": c.index, **c.report()} for c in coverages]
    return {
        "part": {"plies": plies, "layup_time_s": None, "transit_time_s": None, "total_time_s": None},
        "timings": timings,
        "config": dataclasses.asdict(cfg),
    }


def write_ply_outputs(cfg: Config, out_dir: str | Path, ply: int | None = None) -> dict[str, Any]:
    """Build and analyse the plies (all, or only ``ply``) and write ``courses.csv``, ``tows.csv``,
    ``coverage.png`` and ``report.json`` into ``out_dir`` (published together, nothing on error).

    Raises:
        ConfigError: for a ply index outside the book.
    """
    from afpsim.output.coverage_figure import plot_coverage  # matplotlib is slow to import

    count = len(cfg.part.plies_deg)
    if ply is not None and not 0 <= ply < count:
        raise ConfigError(f"--ply = {ply} is out of range; allowed: 0 <= value <= {count - 1}")
    indices = list(range(count)) if ply is None else [ply]
    t0 = time.perf_counter()
    layouts = [build_ply(cfg, i) for i in indices]
    t1 = time.perf_counter()
    coverages = [analyse_coverage(cfg, lay) for lay in layouts]
    t2 = time.perf_counter()
    report = part_report(cfg, coverages, {"build_s": t1 - t0, "coverage_s": t2 - t1})
    with OutputDir(out_dir) as out:
        write_csv(out.path("courses.csv"), COURSES_HEADER, courses_table(layouts))
        write_csv(out.path("tows.csv"), TOWS_HEADER, tows_table(layouts))
        plot_coverage(coverages, out.path("coverage.png"))
        write_json(out.path("report.json"), report)
    return report
