"""``afpsim selfmotion --pose K``: the paper's Fig. 4 comparison, numerical against closed-form self-motion.

Writes ``selfmotion.png`` (each joint against psi, both methods overlaid) and
``selfmotion.json`` (max deviation per joint, the share of each closed-form
slot the numerical traces found, time per point of each method, and where and
why every numerical trace stopped), published together.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from afpsim.budgets import check_seeds
from afpsim.config import Config
from afpsim.contracts import SELFMOTION_FIGURE, SELFMOTION_JSON
from afpsim.errors import ConfigError
from afpsim.files import OutputDir, write_json
from afpsim.machine import machine_for
from afpsim.output.selfmotion_figure import plot_self_motion
from afpsim.paths import course_for
from afpsim.planning.numerical_ik import TraceSettings
from afpsim.planning.planner import course_poses, pose_manifold, psi_grid
from afpsim.planning.selfmotion import SelfMotionSummary, compare_self_motion


def write_selfmotion(cfg: Config, out_dir: str | Path, pose: int, seeds: int | None = None) -> SelfMotionSummary:
    """Trace course sample ``pose``'s self-motion both ways and write the comparison.

    Args:
        cfg: The configuration (course, machine, ``plan.psi_samples`` grid, ``plan.min_sin_theta6``).
        out_dir: Target folder.
        pose: Course sample index.
        seeds: Random starts of the numerical trace (default :class:`TraceSettings`'s).

    Raises:
        ConfigError: ``pose`` is not a sample of the course, or ``seeds`` < 1.
        BudgetError: ``seeds`` beyond ``plan.time_budget_s`` (:func:`afpsim.budgets.check_seeds`).
    """
    machine = machine_for(cfg)
    course = course_for(cfg)
    if not 0 <= pose < course.n_samples:
        raise ConfigError(f"--pose {pose} is out of range; allowed: 0 <= value <= {course.n_samples - 1}")
    settings = TraceSettings()
    if seeds is not None:
        if seeds < 1:
            raise ConfigError(f"--seeds {seeds} is out of range; allowed: value >= 1")
        settings = dataclasses.replace(settings, seeds=seeds)
    check_seeds(cfg, settings.seeds)
    T = course_poses(course)[pose]
    grid = psi_grid(cfg.plan.psi_samples)
    _, feasible = pose_manifold(cfg, machine, T[None])
    cmp = compare_self_motion(machine, T, grid, feasible, settings)
    s_m = float(course.arc_length[pose])
    summary = cmp.summary(pose, s_m)
    with OutputDir(out_dir) as out:
        plot_self_motion(
            cmp,
            out.path(SELFMOTION_FIGURE),
            title=f"self-motion of course sample {pose} (s = {s_m:.3f} m): closed form vs numerical trace",
        )
        write_json(out.path(SELFMOTION_JSON), summary)
    return summary
