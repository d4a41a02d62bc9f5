"""``afpsim selfmotion --pose K``: the paper's Fig. 4 comparison, numerical against closed-form self-motion.

Writes ``selfmotion.png`` (each joint against psi, both methods overlaid) and
``selfmotion.json`` (max deviation per joint, the share of each closed-form
slot the numerical traces found, time per point of each method, and where and
why every numerical trace stopped), published together.

``afpsim selfmotion --family``: the paper's Fig. 3 / Fig. 4, the self-motion
family of the four revolute joints over the effective distance r
(``selfmotion_family.png``, ``selfmotion_family.json``; docs/selfmotion_family.md).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from afpsim.budgets import check_seeds
from afpsim.config import Config
from afpsim.contracts import SELFMOTION_FAMILY_FIGURE, SELFMOTION_FAMILY_JSON, SELFMOTION_FIGURE, SELFMOTION_JSON
from afpsim.errors import ConfigError
from afpsim.files import OutputDir, write_json
from afpsim.machine import machine_for
from afpsim.output.selfmotion_family_figure import plot_selfmotion_family
from afpsim.output.selfmotion_figure import plot_self_motion
from afpsim.paths import course_for
from afpsim.planning.numerical_ik import TraceSettings
from afpsim.planning.planner import course_poses, pose_manifold, psi_grid
from afpsim.planning.selfmotion import SelfMotionSummary, compare_self_motion
from afpsim.planning.selfmotion_family import FamilySettings, SelfMotionFamily, selfmotion_family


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


def write_selfmotion_family(
    cfg: Config,
    out_dir: str | Path,
    a0: float | None = None,
    axis_angle_deg: float | None = None,
    n_r: int | None = None,
) -> SelfMotionFamily:
    """The paper's Fig. 3 / Fig. 4: the self-motion family of the four revolute joints over r, written to ``out_dir``.

    Writes ``selfmotion_family.png`` and ``selfmotion_family.json``, published together.

    Args:
        cfg: The configuration (its ``machine.file``; a0 is that file's mandrel ``a_prev_m``).
        out_dir: Target folder.
        a0: Override of the machine file's a0 [m] for this analysis (``--a0``).
        axis_angle_deg: beta, SP's angle from the first joint axis [deg] (default :class:`FamilySettings`'s).
        n_r: Number of curves (default :class:`FamilySettings`'s).

    Raises:
        ConfigError: a0 = 0 (no family), or a setting out of range.
    """
    machine = machine_for(cfg)
    if a0 is not None:
        if not math.isfinite(a0) or a0 <= 0.0:
            raise ConfigError(f"--a0 {a0:g} is out of range; allowed: value > 0 [m]")
        mandrel = dataclasses.replace(machine.joints[0], a_prev=a0)
        machine = dataclasses.replace(machine, joints=(mandrel, *machine.joints[1:]))
    settings = FamilySettings()
    if axis_angle_deg is not None:
        settings = dataclasses.replace(settings, axis_angle_deg=axis_angle_deg)
    if n_r is not None:
        settings = dataclasses.replace(settings, n_r=n_r)
    family = selfmotion_family(machine, settings)
    with OutputDir(out_dir) as out:
        plot_selfmotion_family(family, machine, out.path(SELFMOTION_FAMILY_FIGURE))
        write_json(out.path(SELFMOTION_FAMILY_JSON), family)
    return family
