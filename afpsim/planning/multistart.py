"""Stronger mink baselines: many seeds, or the manifold route's start.

mink tracks a course from one seed and cannot plan the winding ahead: from
``baseline.home`` the mandrel starts where a ~360 deg course no longer fits
the +-180 deg range. Two fair repairs a numerical user would try:

- ``mink-multistart``: ``baseline.multistart_seeds`` seeds, the mandrel spread
  evenly over its range (the rest of ``home`` unchanged), each tracked over
  the whole course; the successful plan with the shortest lay-up is kept and
  the time of all seeds is counted;
- ``mink-seeded``: one seed, the manifold route's first configuration: what
  the global choice of the start is worth to a local method.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from afpsim.config import Config
from afpsim.errors import InfeasiblePathError
from afpsim.machine import Machine, machine_for
from afpsim.paths import Course, course_for
from afpsim.planning.baseline import plan_course_mink
from afpsim.planning.metrics import MinkMetrics
from afpsim.planning.planner import Plan


def seed_angles(machine: Machine, count: int) -> NDArray[np.float64]:
    """Mandrel angles of the seeds [rad], ``(count,)``: cell centres of the range split evenly."""
    j = machine.joints[0]
    lo, hi = (j.lower, j.upper) if j.limited else (-np.pi, np.pi)
    out: NDArray[np.float64] = lo + (np.arange(count) + 0.5) * (hi - lo) / count
    return out


def _mink(plan: Plan) -> MinkMetrics:
    """The typed metrics of a mink plan."""
    if not isinstance(plan.metrics, MinkMetrics):
        raise TypeError("a mink plan without mink metrics")
    return plan.metrics


def _ok(plan: Plan) -> bool:
    m = _mink(plan)
    return m.failure is None and m.limit_violations == 0


def plan_course_mink_multistart(
    cfg: Config,
    machine: Machine | None = None,
    course: Course | None = None,
    *,
    model: mujoco.MjModel | None = None,
    strict: bool = True,
    **_: Any,
) -> Plan:
    """mink from ``baseline.multistart_seeds`` mandrel seeds; the best successful plan.

    Returns:
        The successful plan with the shortest lay-up (else, with ``strict`` False,
        the one with the fewest unconverged poses); its report has
        ``method = 'mink-multistart'``, one entry per seed under ``seeds`` and
        timings summed over all seeds.

    Raises:
        InfeasiblePathError: (``strict``) no seed tracks the course.
    """
    from afpsim.scene import build_model

    t_start = time.perf_counter()
    machine = machine or machine_for(cfg)
    course = course or course_for(cfg)
    model = model if model is not None else build_model(cfg, machine)[0]
    plans: list[Plan] = []
    for psi in seed_angles(machine, cfg.baseline.multistart_seeds):
        home = (float(psi), *cfg.baseline.home[1:])
        seeded = dataclasses.replace(cfg, baseline=dataclasses.replace(cfg.baseline, home=home))
        plans.append(plan_course_mink(seeded, machine, course, model=model, strict=False))
    good = [p for p in plans if _ok(p)]
    if strict and not good:
        raise InfeasiblePathError(f"mink-multistart: none of {len(plans)} seeds tracks the course")
    best = (
        min(good, key=lambda p: p.trajectory.duration)
        if good
        else min(plans, key=lambda p: _mink(p).non_converged_poses)
    )
    timings = {k: float(sum(_mink(p).timings.get(k, 0.0) for p in plans)) for k in ("track_s", "timing_s", "model_s")}
    timings["total_s"] = time.perf_counter() - t_start
    seeds = [
        {
            "mandrel_deg": float(np.degrees(psi)),
            "success": _ok(p),
            "layup_time_s": float(p.trajectory.duration),
            "non_converged_poses": _mink(p).non_converged_poses,
            "track_s": float(_mink(p).timings["track_s"]),
        }
        for p, psi in zip(plans, seed_angles(machine, len(plans)), strict=True)
    ]
    metrics = dataclasses.replace(_mink(best), method="mink-multistart", seeds=seeds, timings=timings)
    return dataclasses.replace(best, metrics=metrics)


def plan_course_mink_seeded(
    cfg: Config,
    machine: Machine | None = None,
    course: Course | None = None,
    *,
    model: mujoco.MjModel | None = None,
    strict: bool = True,
    seed: NDArray[np.float64] | None = None,
    **_: Any,
) -> Plan:
    """mink from the manifold route's first configuration (``seed``, default: planned here).

    The seed is also the posture target, as ``home`` is for plain mink.
    """
    from afpsim.planning.planner import plan_course

    machine = machine or machine_for(cfg)
    course = course or course_for(cfg)
    if seed is None:
        seed = plan_course(cfg, machine, course).q[0]
    seeded = dataclasses.replace(cfg, baseline=dataclasses.replace(cfg.baseline, home=tuple(map(float, seed))))
    plan = plan_course_mink(seeded, machine, course, model=model, strict=strict)
    assert isinstance(plan.metrics, MinkMetrics)
    metrics = dataclasses.replace(plan.metrics, method="mink-seeded", seed=[float(v) for v in seed])
    return dataclasses.replace(plan, metrics=metrics)
