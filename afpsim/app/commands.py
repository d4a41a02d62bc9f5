"""One function per file-writing subcommand that has no module of its own.

``afpsim path``, ``afpsim plan`` and ``afpsim manifold``: each computes its
result through the lower layers and decides which files the command writes;
the files of one command are published together (:class:`afpsim.files.OutputDir`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Any

from afpsim.config import Config
from afpsim.contracts import (
    COURSE_FIGURE,
    DESIRED_PATH_FILE,
    MANIFOLD_FIGURE,
    MANIFOLD_JSON,
    REPORT_FILE,
    TRAJECTORY_FILE,
)
from afpsim.errors import ConfigError
from afpsim.files import OutputDir, write_json
from afpsim.machine import machine_for
from afpsim.mandrel import SDuct
from afpsim.output.figures import plot_course, plot_manifold_map, plot_pose_manifold
from afpsim.paths import course_for, course_summary, generate_course, write_desired_path_csv
from afpsim.planning.manifold import N_SLOTS, feasible_intervals
from afpsim.planning.metrics import PlanMetrics
from afpsim.planning.planner import course_poses, plan_course, pose_manifold, psi_grid, write_trajectory_csv


def write_path_outputs(cfg: Config, out_dir: str | Path) -> dict[str, Any]:
    """Generate the configured course and write ``desired_path.csv`` and ``course.png``.

    The files are published together (:class:`afpsim.files.OutputDir`): on any
    error nothing is added to ``out_dir``.

    Args:
        cfg: The run configuration (mandrel, course, process).
        out_dir: Target folder.

    Returns:
        :func:`course_summary` of the course, with its generation time.
    """

    duct = SDuct.from_config(cfg.mandrel)
    t0 = time.perf_counter()
    course = generate_course(duct, cfg.course, cfg.process)
    elapsed = time.perf_counter() - t0
    with OutputDir(out_dir) as out:
        write_desired_path_csv(out.path(DESIRED_PATH_FILE), course)
        plot_course(duct, course, out.path(COURSE_FIGURE))
    return course_summary(course, elapsed)


def write_plan_outputs(cfg: Config, out_dir: str | Path) -> PlanMetrics:
    """``afpsim plan``: desired_path.csv, joint_trajectory.csv, manifold.png, report.json; returns the metrics."""
    machine = machine_for(cfg)
    plan = plan_course(cfg, machine)
    report = {"plan": plan.report, "course": course_summary(plan.course), "config": dataclasses.asdict(cfg)}
    with OutputDir(out_dir) as out:
        write_desired_path_csv(out.path(DESIRED_PATH_FILE), plan.course)
        write_trajectory_csv(out.path(TRAJECTORY_FILE), plan.trajectory, cfg.plan.control_rate_hz)
        plot_manifold_map(machine, plan, out.path(MANIFOLD_FIGURE))
        write_json(out.path(REPORT_FILE), report)
    if not isinstance(plan.metrics, PlanMetrics):
        raise TypeError("plan_course returned a plan without manifold metrics")
    return plan.metrics


def write_pose_manifold(cfg: Config, out_dir: str | Path, pose: int) -> dict[str, Any]:
    """``afpsim manifold --pose K``: the Fig. 4 analogue of one course sample.

    Raises:
        ConfigError: if ``pose`` is not a sample index of the course.
    """
    machine = machine_for(cfg)
    course = course_for(cfg)
    if not 0 <= pose < course.n_samples:
        raise ConfigError(key="--pose", value=pose, allowed=f"0 <= value <= {course.n_samples - 1}")
    grid = psi_grid(cfg.plan.psi_samples)
    sol, feasible = pose_manifold(cfg, machine, course_poses(course)[pose : pose + 1])
    intervals = {
        f"slot{s}": [[math.degrees(a), math.degrees(b)] for a, b in feasible_intervals(grid, feasible[s, 0])]
        for s in range(N_SLOTS)
    }
    summary = {"pose": pose, "s_m": float(course.arc_length[pose]), "feasible_intervals_deg": intervals}
    with OutputDir(out_dir) as out:
        plot_pose_manifold(
            grid,
            sol,
            feasible,
            machine,
            out.path(MANIFOLD_FIGURE),
            title=f"self-motion manifold of sample {pose} (s = {course.arc_length[pose]:.3f} m); faded: infeasible",
        )
        write_json(out.path(MANIFOLD_JSON), summary)
    return summary
