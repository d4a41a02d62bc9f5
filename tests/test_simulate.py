"""The placement simulation: feedforward, plan files, measurement from MuJoCo, and the bounds on a short course."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import short_course

from afpsim.config import Config, ProcessConfig, SimConfig
from afpsim.contracts import JOINT_NAMES, SIMULATED_PATH_HEADER
from afpsim.errors import ConfigError
from afpsim.kinematics import T_mandrel_tcp
from afpsim.machine import Machine
from afpsim.planning.planner import Plan, plan_course, write_trajectory_csv
from afpsim.planning.transit import standoff_direction
from afpsim.scene import SceneAssets, build_model, make_assets
from afpsim.sim.plan_file import read_plan_file
from afpsim.sim.program import COURSE, build_program, feedforward
from afpsim.sim.simulate import SimResult, sim_metrics, simulate, write_simulated_path_csv

pytestmark = pytest.mark.slow  # planning + MuJoCo pipelines

# about 0.2 m at 45 deg across the middle of the duct, as in tests/test_run.py
SHORT_COURSE = short_course()


@pytest.fixture(scope="module")
def short_cfg() -> Config:
    return Config(course=SHORT_COURSE)


@pytest.fixture(scope="module")
def short_plan(short_cfg: Config, machine: Machine) -> Plan:
    return plan_course(short_cfg, machine)


@pytest.fixture(scope="module")
def scene(short_cfg: Config, machine: Machine) -> tuple[mujoco.MjModel, SceneAssets]:
    assets = make_assets(short_cfg)
    return build_model(short_cfg, machine, assets)


@pytest.fixture(scope="module")
def result(
    short_cfg: Config, machine: Machine, short_plan: Plan, scene: tuple[mujoco.MjModel, SceneAssets]
) -> SimResult:
    model, assets = scene
    return simulate(model, machine, short_plan.trajectory, short_cfg, duct=assets.duct)


def test_short_course_meets_the_error_and_force_bounds(result: SimResult) -> None:
    m = sim_metrics(result)
    assert m["max_in_plane_err_mm"] <= 0.1
    assert m["max_tool_axis_err_deg"] <= 0.05
    assert m["max_normal_offset_mm"] <= 0.5
    assert m["force_within_band_share"] >= 0.95
    assert m["liftoff_intervals_s"] == []
    assert m["mujoco_warnings"] == {}
    assert 0.9 * 300.0 <= m["force_n"]["min"] and m["force_n"]["max"] <= 1.1 * 300.0


def test_tcp_is_measured_from_mujoco_not_from_the_plan(
    result: SimResult, machine: Machine, scene: tuple[mujoco.MjModel, SceneAssets]
) -> None:
    # the recorded nip is the FK of the *measured* joints with the measured slide, and it differs from the plan
    T = T_mandrel_tcp(machine, result.q)
    expected = T[:, :3, 3] + result.slide[:, None] * T[:, :3, 2]
    np.testing.assert_allclose(result.p_mandrel_tcp, expected, atol=1e-9)
    c = result.course
    assert np.abs(result.q[c] - result.q_ref[c]).max() > 0.0
    assert result.in_plane_error[c].max() > 0.0
    # the slide is off its nominal by what the contact takes up, and the force is MuJoCo's
    assert np.all(result.in_contact[c])
    assert np.all(np.abs(result.slide[c]) < 1e-3)


def test_program_phases_and_standoff(result: SimResult, short_plan: Plan, short_cfg: Config) -> None:
    t = result.t
    h = t[1] - t[0]
    course = result.phase == COURSE
    assert t[course][0] == pytest.approx(0.0, abs=1e-12)
    assert t[course][-1] == pytest.approx(short_plan.trajectory.duration, abs=h)
    sim = short_cfg.sim
    assert t[0] == pytest.approx(-(sim.approach_time_s + sim.settle_time_s), abs=1e-9)
    # off the part at the very start and end: no contact, slide on its end stop
    assert not result.in_contact[0] and not result.in_contact[-1]
    assert result.slide[0] == pytest.approx(0.5 * sim.compaction_stroke_m, abs=1e-4)
    assert list(np.unique(result.phase)) == [0, 1, 2, 3]


def test_standoff_direction_backs_the_tool_off_along_its_axis(short_plan: Plan, machine: Machine) -> None:
    q = short_plan.q[0]
    d = 0.03
    T0, T1 = T_mandrel_tcp(machine, np.vstack([q, q + d * standoff_direction(machine, q)]))
    np.testing.assert_allclose(T1[:3, 3], T0[:3, 3] - d * T0[:3, 2], atol=1e-12)
    np.testing.assert_allclose(T1[:3, :3], T0[:3, :3], atol=1e-12)


def test_feedforward_alone_follows_the_plan_exactly(
    short_cfg: Config, machine: Machine, short_plan: Plan, scene: tuple[mujoco.MjModel, SceneAssets]
) -> None:
    """Without contact and limits the inverse dynamics lands every step on the next reference sample.

    With no part to push on, holding the slide at mid-stroke needs a pulling
    cylinder, so the cylinder's push-only control range is lifted as well.
    """
    model, _ = scene
    cfg = dataclasses.replace(short_cfg, sim=SimConfig(approach_m=0.0))
    program = build_program(short_plan.trajectory, machine, cfg, model.opt.timestep)
    qfrc, cylinder = feedforward(model, program, 0.0, cfg.sim.compaction_stroke_m)
    flags = model.opt.disableflags
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT | mujoco.mjtDisableBit.mjDSBL_CLAMPCTRL)
    try:
        data = mujoco.MjData(model)
        data.qpos[:7] = program.q[0]
        err = 0.0
        for k in range(program.n_steps):
            err = max(err, float(np.abs(data.qpos[:7] - program.q[k]).max()), abs(float(data.qpos[7])))
            data.ctrl[:7] = program.q[k]
            data.ctrl[7] = cylinder[k]
            data.qfrc_applied[:] = qfrc[k]
            mujoco.mj_step(model, data)
    finally:
        model.opt.disableflags = flags
    assert err < 1e-9


def test_contact_force_follows_the_set_point(machine: Machine) -> None:
    cfg = Config(course=SHORT_COURSE, process=ProcessConfig(compaction_force_n=150.0))
    plan = plan_course(cfg, machine)
    assets = make_assets(cfg)
    model, _ = build_model(cfg, machine, assets)
    res = simulate(model, machine, plan.trajectory, cfg, duct=assets.duct)
    settle = res.phase == 1
    late = settle & (res.t > res.t[settle][0] + 0.1)
    assert res.force[late].mean() == pytest.approx(150.0, rel=0.01)
    m = sim_metrics(res)
    assert m["force_within_band_share"] >= 0.95 and m["force_set_n"] == 150.0


def test_liftoff_intervals_are_reported(result: SimResult) -> None:
    c = np.flatnonzero(result.course)
    gap = c[100:120]
    force = result.force.copy()
    force[gap] = 0.0
    contact = result.in_contact.copy()
    contact[gap] = False
    m = sim_metrics(dataclasses.replace(result, force=force, in_contact=contact))
    assert m["liftoff_intervals_s"] == [[pytest.approx(result.t[gap[0]]), pytest.approx(result.t[gap[-1]])]]
    assert m["force_within_band_share"] == pytest.approx(1.0 - 20 / c.size)


def test_simulated_path_csv(result: SimResult, tmp_path: Path) -> None:
    path = tmp_path / "simulated_path.csv"
    write_simulated_path_csv(path, result)
    assert path.read_text().splitlines()[0] == ",".join(SIMULATED_PATH_HEADER)
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert data.shape == (result.t.size, 9)
    np.testing.assert_allclose(data[:, 1:4], result.p_mandrel_tcp, atol=1e-11)
    np.testing.assert_allclose(np.linalg.norm(data[:, 4:8], axis=1), 1.0, atol=1e-9)
    assert np.all(data[:, 4] >= 0.0)


# ------------------------------------------------------------------ plan files
def _write_plan(tmp_path: Path, plan: Plan) -> Path:
    path = tmp_path / "joint_trajectory.csv"
    write_trajectory_csv(path, plan.trajectory, 1000.0)
    return path


def test_plan_file_round_trip(tmp_path: Path, short_plan: Plan, machine: Machine) -> None:
    """The file holds the trajectory at its 1 ms rows to its 12 digits and reads back as the not-a-knot cubic
    through them. So: at the rows, the trajectory; between them, the cubic through the trajectory's own rows
    (the file adds only rounding); and that cubic is within its interpolation error of the trajectory, whose
    acceleration jumps (at most 2 a_j, TOPP's bang-bang) bound it by a_j h^2 / 8 and its rate by a_j h / 4."""
    from scipy.interpolate import CubicSpline

    traj = short_plan.trajectory
    pf = read_plan_file(_write_plan(tmp_path, short_plan), machine)
    assert pf.duration == pytest.approx(traj.duration, abs=1e-9)
    q_rows = traj.sample(pf.t)[0]
    np.testing.assert_allclose(pf.q, q_rows, rtol=0.0, atol=5e-11)
    t = np.linspace(0.0, traj.duration, 4001)
    q, qd, _ = pf.sample(t)
    rows = CubicSpline(pf.t, q_rows, axis=0, bc_type="not-a-knot")
    np.testing.assert_allclose(q, rows(t), rtol=0.0, atol=5e-11)
    np.testing.assert_allclose(qd, rows(t, 1), rtol=0.0, atol=1e-7)
    h = float(np.diff(pf.t).max())
    q_ref, qd_ref, _ = traj.sample(t)
    a = machine.acceleration_limits
    assert np.all(np.abs(q - q_ref) <= a * h * h / 8.0)
    assert np.all(np.abs(qd - qd_ref) <= a * h / 4.0)


def _corrupt(text: str, case: str) -> str:
    lines = text.splitlines()
    row = lines[5].split(",")
    if case == "wrong columns":
        lines[0] = "t,mandrel,x,y,z,wrist1,wrist2"
    elif case == "missing column":
        lines[5] = ",".join(row[:-1])
    elif case == "nan":
        row[3] = "nan"
        lines[5] = ",".join(row)
    elif case == "joint out of range":
        row[1 + JOINT_NAMES.index("wrist1")] = repr(math.radians(95.0))
        lines[5] = ",".join(row)
    elif case == "time not increasing":
        lines[6] = lines[5]
    elif case == "not a number":
        row[2] = "abc"
        lines[5] = ",".join(row)
    elif case == "too short":
        lines = lines[:3]
    return "\n".join(lines) + "\n"


BAD_PLAN_FILES = {
    "wrong columns": "header",
    "missing column": "line 6: 7 columns",
    "nan": "line 6: column 'y' = nan",
    "joint out of range": "joint 'wrist1'",
    "time not increasing": "line 7: t after",
    "not a number": "line 6, column 3 (x): 'abc' is not a number",
    "too short": "at least 4",
}


@pytest.mark.parametrize("case", sorted(BAD_PLAN_FILES))
def test_bad_plan_files_are_refused_with_one_line(
    tmp_path: Path, short_plan: Plan, machine: Machine, case: str
) -> None:
    path = _write_plan(tmp_path, short_plan)
    path.write_text(_corrupt(path.read_text(), case))
    with pytest.raises(ConfigError) as info:
        read_plan_file(path, machine)
    message = str(info.value)
    assert "\n" not in message and BAD_PLAN_FILES[case] in message and str(path) in message


def test_missing_plan_file(tmp_path: Path, machine: Machine) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        read_plan_file(tmp_path / "nope.csv", machine)


def test_a_model_that_is_not_an_afpsim_scene_is_refused(short_cfg: Config, machine: Machine, short_plan: Plan) -> None:
    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><joint/><geom size='0.1'/></body></worldbody></mujoco>"
    )
    with pytest.raises(ConfigError, match="afpsim scene"):
        simulate(model, machine, short_plan.trajectory, short_cfg)
