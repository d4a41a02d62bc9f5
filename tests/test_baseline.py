"""The mink baseline: it tracks an easy course exactly, inside the limits, with mink really iterating."""

from __future__ import annotations

import dataclasses

import mink
import numpy as np
import pytest

from afpsim.config import BaselineConfig, Config, CourseConfig, MachineConfig
from afpsim.contracts import JOINT_NAMES
from afpsim.errors import ConfigError, InfeasiblePathError
from afpsim.kinematics import T_mandrel_tcp, pose_error
from afpsim.machine import Machine, machine_for
from afpsim.planning.baseline import PoseVelocityLimit, plan_course_mink, track_poses
from afpsim.planning.planner import course_poses, step_times
from afpsim.planning.timing import time_parameterize
from afpsim.scene import build_model


def _easy(cfg: Config) -> Config:
    """0 deg course at mid-duct, stations 0.5..0.7 m."""
    L = cfg.mandrel.base_length_m * cfg.mandrel.scale
    course = dataclasses.replace(cfg.course, alpha_deg=0.0, s0_m=0.5, trim_end_m=L - 0.7, phi0_deg=0.0)
    return dataclasses.replace(cfg, course=course)


@pytest.fixture(scope="module")
def easy_cfg(cfg: Config) -> Config:
    return _easy(cfg)


@pytest.fixture(scope="module")
def easy_plan(easy_cfg: Config):  # type: ignore[no-untyped-def]
    return plan_course_mink(easy_cfg)


def test_tracks_the_easy_course_to_a_hundredth_of_a_millimetre_inside_the_limits(easy_plan, machine: Machine) -> None:  # type: ignore[no-untyped-def]
    plan = easy_plan
    assert 0.15 < plan.course.length_m < 0.3
    # judged independently of mink: analytic FK against the desired poses
    dp, da = pose_error(T_mandrel_tcp(machine, plan.q), course_poses(plan.course))
    assert dp.max() <= 1e-5
    assert np.degrees(da.max()) <= 1e-3
    assert np.all(plan.q >= machine.lower - 1e-9) and np.all(plan.q <= machine.upper + 1e-9)
    r = plan.report
    assert r["limit_violations"] == 0 and r["non_converged_poses"] == 0
    assert r["max_pos_err_mm"] == pytest.approx(dp.max() * 1e3)


def test_mink_really_iterates_every_pose(easy_plan) -> None:  # type: ignore[no-untyped-def]
    it = easy_plan.report["iterations"]
    assert it["total"] > 0 and it["first_pose"] > 1
    assert it["mean_after_first"] >= 1.0
    assert easy_plan.report["solver"] == "daqp"


def test_the_plan_has_the_manifold_planners_shape_and_shared_timing(easy_plan, machine: Machine) -> None:  # type: ignore[no-untyped-def]
    plan, cfg = easy_plan, Config()
    n = plan.course.n_samples
    assert plan.q.shape == (n, len(JOINT_NAMES))
    assert plan.route is None and plan.psi_grid is None
    np.testing.assert_allclose(plan.sin_theta6, np.abs(np.sin(plan.q[:, 5])))
    ref = time_parameterize(
        plan.course.arc_length,
        plan.q,
        machine.velocity_limits,
        machine.acceleration_limits,
        cfg.process.layup_speed_m_s,
        limit_fraction=cfg.plan.limit_fraction,
    )
    assert plan.trajectory.duration == pytest.approx(ref.duration, rel=1e-12)
    np.testing.assert_array_equal(plan.trajectory.s, plan.course.arc_length)
    r = plan.report
    assert r["method"] == "mink" and r["n_poses"] == n
    assert r["layup_time_s"] == pytest.approx(plan.trajectory.duration)
    for key in ("limit_margins", "min_sin_theta6", "max_velocity_fraction", "max_acceleration_fraction"):
        assert key in r
    assert set(r["joint_travel"]) == set(JOINT_NAMES)
    assert r["timings"]["total_s"] > r["timings"]["track_s"] > 0.0


def test_consecutive_poses_keep_the_joint_velocity_limits(easy_plan, machine: Machine) -> None:  # type: ignore[no-untyped-def]
    plan = easy_plan
    dt = step_times(plan.course, Config().process.layup_speed_m_s)
    step = np.abs(np.diff(plan.q, axis=0))
    assert np.all(step <= dt[:, None] * machine.velocity_limits * (1.0 + 1e-9))


def test_pose_velocity_limit_is_the_velocity_box_about_the_previous_pose(machine: Machine) -> None:
    model, _ = build_model(Config(), machine)
    limit = PoseVelocityLimit(model, {j.name: j.velocity_limit for j in machine.joints})
    q = np.zeros(model.nq)
    q[:7] = [0.1, 0.02, -0.03, 0.01, 0.2, -1.0, 0.3]
    configuration = mink.Configuration(model, q)
    dt = 0.004
    _, h_plain = limit.compute_qp_inequalities(configuration, dt)
    assert h_plain is not None
    np.testing.assert_allclose(h_plain, dt * np.tile(machine.velocity_limits, 2))
    anchor = q.copy()
    anchor[:7] += 0.5 * dt * machine.velocity_limits
    limit.anchor = anchor
    G, h = limit.compute_qp_inequalities(configuration, dt)
    # the step that lands on the upper corner of the box about the anchor is feasible and tight
    corner = (anchor - q)[:7] + dt * machine.velocity_limits
    dq = np.zeros(model.nv)
    dq[:7] = corner
    assert G is not None and h is not None
    slack = h - G @ dq
    assert slack[:7] == pytest.approx(np.zeros(7), abs=1e-15)
    assert np.all(slack >= -1e-15)


def test_an_untrackable_course_raises_with_the_interval_and_is_recorded_when_not_strict(easy_cfg: Config) -> None:
    cfg = dataclasses.replace(easy_cfg, baseline=dataclasses.replace(easy_cfg.baseline, max_iterations=1))
    with pytest.raises(InfeasiblePathError, match=r"s = \d+\.\d+\.\.\d+\.\d+ m"):
        plan_course_mink(cfg)
    plan = plan_course_mink(cfg, strict=False)
    assert plan.report["non_converged_poses"] > 0
    assert plan.report["capped_poses"] + plan.report["stalled_poses"] == plan.report["non_converged_poses"]
    assert "failure" in plan.report


def test_a_continuous_mandrel_hoop_winds_past_half_a_turn() -> None:
    cfg = Config(
        machine=MachineConfig(continuous_mandrel=True),
        course=CourseConfig(alpha_deg=90.0, s0_m=0.2, phi0_deg=-175.0, turns=0.6),
    )
    plan = plan_course_mink(cfg)
    machine = machine_for(cfg)
    dp, _ = pose_error(T_mandrel_tcp(machine, plan.q), course_poses(plan.course))
    assert dp.max() <= 1e-5
    assert np.ptp(plan.q[:, 0]) > np.radians(180.0)


def test_a_home_outside_the_joint_ranges_is_bad_input(machine: Machine) -> None:
    model, _ = build_model(Config(), machine)
    T = np.broadcast_to(np.eye(4), (2, 4, 4)).copy()
    bc = BaselineConfig(home=(0.0, 0.0, 0.0, 0.0, 0.0, -3.0, 0.0))
    with pytest.raises(ConfigError, match=r"baseline.home\[5\] \(wrist2\)"):
        track_poses(model, machine, T, np.array([0.01]), bc)
    with pytest.raises(ConfigError, match="7"):
        track_poses(model, machine, T, np.array([0.01]), BaselineConfig(home=(0.0,) * 6))


def test_multistart_seeds_spread_over_the_mandrel_range_and_count_every_seed(
    easy_cfg: Config, machine: Machine
) -> None:
    from afpsim.planning.multistart import plan_course_mink_multistart, seed_angles

    psi = seed_angles(machine, 4)
    assert np.allclose(np.degrees(psi), [-135.0, -45.0, 45.0, 135.0])
    cfg = dataclasses.replace(easy_cfg, baseline=dataclasses.replace(easy_cfg.baseline, multistart_seeds=3))
    plan = plan_course_mink_multistart(cfg)
    r = plan.report
    assert r["method"] == "mink-multistart" and len(r["seeds"]) == 3
    assert r["timings"]["track_s"] == pytest.approx(sum(s["track_s"] for s in r["seeds"]))
    ok = [s for s in r["seeds"] if s["success"]]
    assert ok and plan.trajectory.duration == pytest.approx(min(s["layup_time_s"] for s in ok))


def test_seeded_mink_starts_at_the_given_configuration(easy_cfg: Config) -> None:
    from afpsim.planning.multistart import plan_course_mink_seeded
    from afpsim.planning.planner import plan_course

    seed = plan_course(easy_cfg).q[0]
    plan = plan_course_mink_seeded(easy_cfg, seed=seed)
    assert plan.report["method"] == "mink-seeded"
    assert plan.report["iterations"]["first_pose"] <= 2  # the seed already sits on the first pose
    assert np.allclose(plan.q[0], seed, atol=1e-6)


def test_the_registry_names_every_planner_and_refuses_others() -> None:
    from afpsim.planning.registry import METHODS, get_planner

    assert METHODS == ("manifold", "mink", "mink-multistart", "mink-seeded", "ladder")
    assert all(callable(get_planner(m)) for m in METHODS)
    with pytest.raises(ConfigError, match="'ladder'"):
        get_planner("descartes")
