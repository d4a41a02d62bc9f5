"""The numerical self-motion trace (locked-mandrel LM) against the closed form (the paper's Fig. 4 comparison)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from afpsim import kinematics as kin
from afpsim.app.cli import main
from afpsim.config import Config
from afpsim.files import jsonable
from afpsim.machine import Machine
from afpsim.paths import course_for
from afpsim.planning.manifold import N_SLOTS, ClosedFormIK
from afpsim.planning.numerical_ik import LockedMandrelIK, TraceSettings
from afpsim.planning.planner import course_poses, psi_grid
from afpsim.planning.selfmotion import REASONS, SelfMotionComparison, compare_self_motion

GRID = psi_grid(360)


def test_jacobian_equals_finite_differences(machine: Machine) -> None:
    """At the solution the pose error's derivative is minus the geometric Jacobian (central differences)."""
    rng = np.random.default_rng(51)
    q = rng.uniform(machine.lower, machine.upper, (5, 7))
    h = 1e-6
    for qi in q:
        lm = LockedMandrelIK(machine, kin.T_mandrel_tcp(machine, qi), TraceSettings())
        target = lm.target(qi[None, 0])
        e, J = lm.residual(qi[None], target)
        assert np.abs(e).max() < 1e-12
        for j in range(6):
            step = np.zeros(7)
            step[j + 1] = h
            e_plus, _ = lm.residual((qi + step)[None], target)
            e_minus, _ = lm.residual((qi - step)[None], target)
            np.testing.assert_allclose(-(e_plus[0] - e_minus[0]) / (2 * h), J[0, :, j], atol=1e-8)


def test_target_is_the_pose_in_the_gantry_frame(machine: Machine) -> None:
    rng = np.random.default_rng(52)
    q = rng.uniform(machine.lower, machine.upper, (20, 7))
    for qi in q:
        lm = LockedMandrelIK(machine, kin.T_mandrel_tcp(machine, qi), TraceSettings())
        dp, da = kin.pose_error(lm.target(qi[None, 0]), kin.T_base_frames(machine, qi[None])[:, 6])
        assert dp.max() < 1e-12 and da.max() < 1e-12


def test_lm_converges_to_the_configuration_it_started_near(machine: Machine) -> None:
    rng = np.random.default_rng(53)
    q = rng.uniform(0.8 * machine.lower, 0.8 * machine.upper, (50, 7))
    q[:, 5] = rng.uniform(0.3, 1.5, 50) * rng.choice([-1, 1], 50)  # away from the wrist singularity
    T = kin.T_mandrel_tcp(machine, q)
    for qi, Ti in zip(q, T, strict=True):
        lm = LockedMandrelIK(machine, Ti, TraceSettings())
        q0 = qi + rng.normal(0.0, 0.03, 7)
        out, ok, used = lm.solve(q0[None], qi[None, 0], 30)
        assert ok[0] and used[0] <= 10
        np.testing.assert_allclose(out[0], qi, atol=1e-9)


@pytest.fixture(scope="module")
def tightest(cfg: Config, machine: Machine) -> tuple[np.ndarray, SelfMotionComparison]:
    """Course sample 532 of the default course: the tightest pose, two components in the closed form."""
    T = course_poses(course_for(cfg))[532]
    sol = ClosedFormIK(machine).solve(T[None], GRID)
    feasible = sol.feasible() & (sol.sin_theta6 >= cfg.plan.min_sin_theta6)[None]
    return T, compare_self_motion(machine, T, GRID, feasible, TraceSettings(seeds=16))


def test_numerical_points_are_exact_and_on_the_closed_form(
    machine: Machine, tightest: tuple[np.ndarray, SelfMotionComparison]
) -> None:
    T, cmp = tightest
    assert len(cmp.points_q) > 200
    # every numerical point is a solution by the FK alone ...
    dp, da = kin.pose_error(kin.T_mandrel_tcp(machine, cmp.points_q), T[None])
    assert dp.max() <= 1e-11 and da.max() <= 1e-11
    assert np.all((cmp.points_q >= machine.lower - 1e-12) & (cmp.points_q <= machine.upper + 1e-12))
    # ... and the closed form holds it, to round-off
    worst = cmp.max_deviation()
    assert all(v is not None and v <= 1e-9 for v in worst.values())
    np.testing.assert_array_equal(cmp.points_q[:, 0], GRID[cmp.points_index])


def test_traces_cover_the_closed_form_and_stop_where_it_leaves_the_limits(
    machine: Machine, tightest: tuple[np.ndarray, SelfMotionComparison]
) -> None:
    _, cmp = tightest
    shares = cmp.slot_share()
    assert sum(s.found_samples for s in shares) == sum(s.feasible_samples for s in shares) > 0
    Q = cmp.closed_form.slot_q()[0]  # (M, S, 7)
    inside = np.all((Q >= machine.lower) & (Q <= machine.upper), axis=-1)  # (M, S)
    for f in cmp.failures:
        assert f.reason in REASONS
        if f.direction == 0 or f.reason != "limit":
            continue
        assert f.joint is not None
        # the last point the trace found, and the closed form one grid step on from it
        mine = (cmp.points_seed == f.seed) & (cmp.points_index == f.index - f.direction)
        assert mine.any()
        q_last = cmp.points_q[np.flatnonzero(mine)[0]]
        near = np.abs(Q[f.index, :, 1:] - q_last[1:]).max(axis=-1) < 0.2  # the same curve, one step on
        assert near.any() and not inside[f.index, near].any()


def test_a_trace_through_the_wrist_singularity_stops_there(machine: Machine) -> None:
    """wrist2 = 0.01 rad at psi = 0: the local method jumps the wrist flip (or stalls) there."""
    q = np.array([0.0, 0.1, 0.1, 0.1, 0.2, 0.01, 0.3])
    T = kin.T_mandrel_tcp(machine, q)
    sol = ClosedFormIK(machine).solve(T[None], GRID)
    cmp = compare_self_motion(machine, T, GRID, sol.feasible(), TraceSettings(seeds=8))
    at_singularity = [f for f in cmp.failures if f.reason in ("branch switch", "singularity")]
    assert at_singularity
    assert all(abs(f.psi_deg) <= 2.0 and f.sin_theta6 < 0.05 for f in at_singularity)


def test_summary_reports_every_item(tightest: tuple[np.ndarray, SelfMotionComparison]) -> None:
    _, cmp = tightest
    out = json.loads(json.dumps(jsonable(cmp.summary(532, 1.0))))
    assert set(out["max_deviation"]) == {"x", "y", "z", "wrist1", "wrist2", "wrist3"}
    assert len(out["branch_share"]) == N_SLOTS
    t = out["time_per_point"]
    assert t["closed_form_s"] > 0 and t["numerical_s"] > 0 and t["numerical_cold_start_s"] > 0
    assert sum(out["stops_by_reason"].values()) == len(out["stops"]) == len(cmp.failures)


def test_cli_writes_the_figure_and_the_json(tmp_path: Path) -> None:
    assert main(["selfmotion", "--pose", "532", "--seeds", "4", "--out", str(tmp_path), "--quiet"]) == 0
    assert (tmp_path / "selfmotion.png").stat().st_size > 10_000
    out = json.loads((tmp_path / "selfmotion.json").read_text())
    assert out["pose"] == 532 and out["seeds"] == 4 and out["psi_samples"] == 720
    assert main(["selfmotion", "--pose", "100000", "--out", str(tmp_path / "bad"), "--quiet"]) == 2
    assert main(["selfmotion", "--seeds", "0", "--out", str(tmp_path / "bad"), "--quiet"]) == 2
