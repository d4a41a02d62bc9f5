"""The manifold planner end to end: exact poses, limits, timing, outputs and failures."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from afpsim import kinematics as kin
from afpsim.app.commands import write_plan_outputs
from afpsim.config import Config
from afpsim.contracts import JOINT_NAMES
from afpsim.machine import Machine, default_machine_path
from afpsim.planning.planner import Plan, course_poses, plan_course


@pytest.fixture(scope="module")
def plan(cfg: Config, machine: Machine) -> Plan:
    return plan_course(cfg, machine)


@pytest.fixture(scope="module")
def plan_dir(tmp_path_factory: pytest.TempPathFactory, cfg: Config) -> Path:
    out = tmp_path_factory.mktemp("plan")
    write_plan_outputs(cfg, out)
    return out


def test_planned_joints_reproduce_every_desired_pose(plan: Plan, machine: Machine) -> None:
    desired = course_poses(plan.course)
    dp, da = kin.pose_error(kin.T_mandrel_tcp(machine, plan.q), desired)
    assert dp.max() <= 1e-9 and da.max() <= 1e-9
    # the time-parameterized trajectory passes every waypoint at its time
    q_t, _, _ = plan.trajectory.sample(plan.trajectory.t_waypoints)
    dp, da = kin.pose_error(kin.T_mandrel_tcp(machine, q_t), desired)
    assert dp.max() <= 1e-9 and da.max() <= 1e-9


def test_plan_stays_inside_the_joint_limits(plan: Plan, machine: Machine, cfg: Config) -> None:
    assert np.all(plan.q >= machine.lower) and np.all(plan.q <= machine.upper)
    _, q, _, _ = plan.trajectory.sample_uniform(cfg.plan.control_rate_hz)
    assert np.all(q >= machine.lower - 1e-12) and np.all(q <= machine.upper + 1e-12)
    assert plan.sin_theta6.min() >= cfg.plan.min_sin_theta6


def _read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    header = path.read_text().splitlines()[0].split(",")
    return header, np.loadtxt(path, delimiter=",", skiprows=1)


def test_trajectory_csv_respects_velocity_and_acceleration_limits(
    plan_dir: Path, machine: Machine, cfg: Config
) -> None:
    header, data = _read_csv(plan_dir / "joint_trajectory.csv")
    assert header == ["t", *JOINT_NAMES]
    t, q = data[:, 0], data[:, 1:]
    assert np.all(np.diff(t) > 0)
    assert np.diff(t).max() <= 1.0 / cfg.plan.control_rate_hz + 1e-9
    v = np.diff(q, axis=0) / np.diff(t)[:, None]
    tm = 0.5 * (t[1:] + t[:-1])
    a = np.diff(v, axis=0) / np.diff(tm)[:, None]
    assert np.all(np.abs(v).max(axis=0) <= machine.velocity_limits)
    assert np.all(np.abs(a).max(axis=0) <= machine.acceleration_limits)
    # and the tow never runs faster than the lay-up speed
    s = np.loadtxt(plan_dir / "desired_path.csv", delimiter=",", skiprows=1)[:, 0]
    assert s[-1] / t[-1] <= cfg.process.layup_speed_m_s


def test_plan_outputs_and_report(plan_dir: Path, plan: Plan) -> None:
    assert sorted(p.name for p in plan_dir.iterdir()) == [
        "desired_path.csv",
        "joint_trajectory.csv",
        "manifold.png",
        "report.json",
    ]
    header, desired = _read_csv(plan_dir / "desired_path.csv")
    assert header == ["s", "x", "y", "z", "qw", "qx", "qy", "qz"]
    assert len(desired) == plan.course.n_samples
    report = json.loads((plan_dir / "report.json").read_text())["plan"]
    for key in (
        "n_poses",
        "psi_samples",
        "feasible_share_per_slot",
        "branches_feasible",
        "limit_margins",
        "min_sin_theta6",
        "max_velocity_fraction",
        "max_acceleration_fraction",
        "layup_time_s",
        "timings",
    ):
        assert key in report
    assert report["psi_samples"] == 720
    assert set(report["limit_margins"]) == set(JOINT_NAMES)
    assert all(0.0 < f <= 1.0 for f in report["max_velocity_fraction"].values())
    for stage in ("manifold_s", "dp_s", "refine_s", "timing_s", "total_s"):
        assert report["timings"][stage] > 0.0
    assert (plan_dir / "manifold.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_smooth_route_is_no_staircase(plan: Plan) -> None:
    """Refinement leaves no grid steps: psi(s) bends by far less than a grid step per sample."""
    assert plan.psi_grid is not None and plan.route is not None and plan.route_index is not None
    step = float(plan.psi_grid[1] - plan.psi_grid[0])
    raw = plan.route.psi(plan.psi_grid)
    assert np.max(np.abs(np.diff(raw, 2))) >= step * (1 - 1e-9)  # the DP route itself is a staircase on the grid
    assert np.max(np.abs(np.diff(plan.q[:, 0], 2))) < 0.05 * step


def _afpsim(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "afpsim", *args], capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize(
    ("toml", "joint"),
    [
        ("[mandrel]\nscale = 7.0\n", "'x'"),  # the part is longer than the carriage's travel
        ("TIGHT", "'z'"),  # a ram stroke of +-0.2 m cannot follow the S-bend
    ],
)
def test_impossible_request_exits_3_naming_interval_and_joint(tmp_path: Path, toml: str, joint: str) -> None:
    if toml == "TIGHT":
        machine = tmp_path / "machine.toml"
        machine.write_text(default_machine_path().read_text().replace("range_m = [-1.0, 1.0]", "range_m = [-0.2, 0.2]"))
        toml = f'[machine]\nfile = "{machine}"\n'
    cfg = tmp_path / "c.toml"
    cfg.write_text(toml)
    out = tmp_path / "out"
    res = _afpsim("plan", "--config", str(cfg), "--out", str(out))
    assert res.returncode == 3, res.stderr
    line = res.stderr.strip()
    assert "\n" not in line and "Traceback" not in line
    assert "s = " in line and " m " in line and joint in line
    assert not out.exists() or list(out.iterdir()) == []


def test_manifold_command_draws_one_pose(tmp_path: Path) -> None:
    res = _afpsim("manifold", "--pose", "100", "--out", str(tmp_path), "--quiet")
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "manifold.json").read_text())
    assert summary["pose"] == 100 and summary["feasible_intervals_deg"]
    assert (tmp_path / "manifold.png").stat().st_size > 10_000
    res = _afpsim("manifold", "--pose", "-1", "--out", str(tmp_path / "x"))
    assert res.returncode == 2 and "--pose" in res.stderr
