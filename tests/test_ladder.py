"""The ladder-graph baseline: its numerical IK round-trips the FK, and it lays an easy course."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from afpsim.config import Config
from afpsim.kinematics import T_mandrel_tcp, pose_error
from afpsim.machine import Machine
from afpsim.planning.ladder import plan_course_ladder, solve_arm_ik


def test_arm_ik_reaches_fk_poses_from_perturbed_seeds_with_the_mandrel_locked(machine: Machine) -> None:
    rng = np.random.default_rng(0)
    lo, hi = machine.lower.copy(), machine.upper.copy()
    lo[0], hi[0] = -np.pi, np.pi
    q = rng.uniform(0.6 * lo, 0.6 * hi, size=(200, 7))
    q[:, 5] = np.where(np.abs(q[:, 5]) < 0.3, 0.3, q[:, 5])  # away from the wrist singularity
    T = T_mandrel_tcp(machine, q)
    seed = q + rng.normal(0.0, 0.05, q.shape)
    seed[:, 0] = q[:, 0]
    res = solve_arm_ik(machine, T, seed, 1e-9, 1e-9)
    assert res.converged.all()
    dp, da = pose_error(T_mandrel_tcp(machine, res.q), T)
    assert dp.max() < 1e-9 and da.max() < 1e-9
    assert np.array_equal(res.q[:, 0], q[:, 0])


def test_ladder_lays_an_easy_course_within_the_ik_tolerance(cfg: Config, machine: Machine) -> None:
    L = cfg.mandrel.base_length_m * cfg.mandrel.scale
    course = dataclasses.replace(cfg.course, alpha_deg=30.0, s0_m=0.5, trim_end_m=L - 0.7, phi0_deg=0.0)
    plan = plan_course_ladder(dataclasses.replace(cfg, course=course))
    r = plan.report
    assert r["method"] == "ladder" and r["max_pos_err_mm"] <= cfg.baseline.position_tolerance_m * 1e3
    assert np.all(plan.q >= machine.lower - 1e-9) and np.all(plan.q <= machine.upper + 1e-9)
    ext = r["extrapolated"]
    assert ext["psi_samples"] == cfg.plan.psi_samples and ext["ik_solves"] > r["ik_solves"]
    assert ext["dp_s"] > r["timings"]["dp_s"]
    assert r["layup_time_s"] == pytest.approx(plan.trajectory.duration)
