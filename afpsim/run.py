"""``afpsim run``: the whole pipeline on one configuration.

Stages so far: scene -> desired course. Each stage writes into one staged
output folder, published only when every stage succeeded, and ``report.json``
records the configuration, versions and the time of every stage.
"""

from __future__ import annotations

import dataclasses
import platform
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from afpsim import __version__
from afpsim.config import Config
from afpsim.io import OutputDir, write_json
from afpsim.machine import load_machine


def versions() -> dict[str, str]:
    """Versions of afpsim and the packages that decide its numbers."""
    import trimesh

    return {
        "afpsim": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "mujoco": mujoco.__version__,
        "trimesh": trimesh.__version__,
    }


def run_pipeline(
    cfg: Config, out_dir: str | Path, *, ik: str = "manifold", quiet: bool = True, spawn: bool = False
) -> dict[str, Any]:
    """Run every stage that exists and write its outputs and ``report.json``.

    Args:
        cfg: The validated configuration.
        out_dir: Output folder; created if missing.
        quiet: No progress output.

    Returns:
        The report written to ``report.json``.
    """
    from afpsim.paths import course_summary, generate_course, write_desired_path_csv
    from afpsim.scene import MESH_FILE, SCENE_FILE, build_spec, compile_spec, make_assets, scene_xml

    timings: dict[str, float] = {}
    report: dict[str, Any] = {"config": dataclasses.asdict(cfg), "versions": versions()}
    machine = load_machine(cfg.machine.file or None, continuous_mandrel=cfg.machine.continuous_mandrel)
    with OutputDir(out_dir) as out:
        t0 = time.perf_counter()
        assets = make_assets(cfg)
        spec = build_spec(cfg, machine, assets)
        compile_spec(spec)
        out.path(MESH_FILE).write_bytes(assets.mesh_stl)
        out.path(SCENE_FILE).write_text(scene_xml(spec), encoding="utf-8")
        timings["scene_s"] = time.perf_counter() - t0
        report["scene"] = {
            "mesh_faces": assets.n_faces,
            "mesh_bytes": len(assets.mesh_stl),
            "chordal_error_m": assets.chordal_error_m,
        }

        t0 = time.perf_counter()
        course = generate_course(assets.duct, cfg.course, cfg.process)
        write_desired_path_csv(out.path("desired_path.csv"), course)
        timings["path_s"] = time.perf_counter() - t0
        report["course"] = course_summary(course)

        report["timings"] = timings
        write_json(out.path("report.json"), report)
    return report


def summary_table(report: dict[str, Any]) -> str:
    """A short plain-text table of the headline figures of a report."""
    rows = [
        ("course length", f"{report['course']['length_m']:.3f} m"),
        ("samples", str(report["course"]["n_samples"])),
        ("mesh faces", str(report["scene"]["mesh_faces"])),
    ]
    rows += [(f"time {k[:-2]}", f"{v:.3f} s") for k, v in report["timings"].items()]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k.ljust(width)}  {v}" for k, v in rows)
