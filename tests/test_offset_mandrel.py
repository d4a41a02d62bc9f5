"""Table 1's a0 != 0 (a part mounted off-axis): closed form, FK, MuJoCo and a planned course."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from test_kinematics import _mujoco_T_mandrel_tcp

from afpsim import kinematics as kin
from afpsim.config import Config, MachineConfig
from afpsim.machine import Machine, default_machine_path, load_machine
from afpsim.planning.manifold import N_SLOTS, ClosedFormIK
from afpsim.planning.planner import course_poses, plan_course
from afpsim.scene import build_model, write_scene

A0 = 0.1


@pytest.fixture(scope="module")
def offset_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The packaged machine file with the mandrel's a_prev_m = 0.1 m (nothing else changed)."""
    text = default_machine_path().read_text(encoding="utf-8")
    head, sep, rest = text.partition('name = "mandrel"')
    assert sep and "a_prev_m = 0.0" in rest.split("[[joint]]")[0]
    path = tmp_path_factory.mktemp("machine") / "machine_a0.toml"
    path.write_text(head + sep + rest.replace("a_prev_m = 0.0", f"a_prev_m = {A0}", 1), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def offset(offset_file: Path) -> Machine:
    machine = load_machine(offset_file)
    assert machine.joints[0].a_prev == A0
    return machine


def _random_q(machine: Machine, n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(machine.lower, machine.upper, (n, 7))


def test_mandrel_origin_circles_the_axis_at_a0(offset: Machine) -> None:
    q1 = np.linspace(-math.pi, math.pi, 13)
    p = kin.T_world_mandrel(offset, q1)[:, :3, 3]
    np.testing.assert_allclose(np.hypot(p[:, 1], p[:, 2] - offset.axis_height), A0, atol=1e-15)
    # relative to the part, the axis passes a0 along z_M from M's origin: a point there does not move
    axis_point = kin.T_world_mandrel(offset, q1) @ np.array([0.3, 0.0, A0, 1.0])
    np.testing.assert_allclose(axis_point[:, :3], [[0.3, 0.0, offset.axis_height]] * len(q1), atol=1e-15)


def test_fk_ik_round_trip_on_10k_q_to_1e12(offset: Machine) -> None:
    q = _random_q(offset, 10_000, seed=21)
    T = kin.T_mandrel_tcp(offset, q)
    slots = ClosedFormIK(offset).solve(T, q[:, :1]).slot_q()[:, 0]  # (N, 6, 7)
    dist = np.abs(slots - q[:, None, :]).max(axis=-1)
    assert dist.min(axis=1).max() <= 1e-12
    dp, da = kin.pose_error(kin.T_mandrel_tcp(offset, slots.reshape(-1, 7)), np.repeat(T, N_SLOTS, axis=0))
    assert dp.max() <= 1e-12 and da.max() <= 1e-12
    # and the offset is really used: the a0 = 0 closed form misses these poses by about a0
    wrong = ClosedFormIK(load_machine()).solve(T, q[:, :1]).slot_q()[:, 0, 0]
    dp_wrong, _ = kin.pose_error(kin.T_mandrel_tcp(offset, wrong), T)
    assert dp_wrong.min() > 0.5 * A0


def test_relative_pose_equals_world_poses(offset: Machine) -> None:
    q = _random_q(offset, 500, seed=22)
    T_rel = kin.invert_transform(kin.T_world_mandrel(offset, q[:, 0])) @ kin.T_world_tcp(offset, q)
    dp, da = kin.pose_error(T_rel, kin.T_mandrel_tcp(offset, q))
    assert dp.max() < 1e-12 and da.max() < 1e-12


def test_mujoco_scene_honours_a0(offset: Machine, tmp_path: Path) -> None:
    model, _ = build_model(Config(), offset)
    q = _random_q(offset, 1000, seed=23)
    T_ref = kin.T_mandrel_tcp(offset, q)
    dp, da = kin.pose_error(_mujoco_T_mandrel_tcp(model, q), T_ref)
    assert dp.max() <= 1e-9 and da.max() <= 1e-9
    # the mandrel body is frame M: its origin circles the world axis at a0
    data = mujoco.MjData(model)
    for q1 in (-2.0, 0.0, 1.0):
        data.qpos[0] = q1
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(
            data.xpos[model.body("mandrel").id], kin.T_world_mandrel(offset, q1)[:3, 3], atol=1e-12
        )
    write_scene(Config(), tmp_path, offset)
    reloaded = mujoco.MjModel.from_xml_path(str(tmp_path / "scene.xml"))
    dp, da = kin.pose_error(_mujoco_T_mandrel_tcp(reloaded, q), T_ref)
    assert dp.max() <= 1e-9 and da.max() <= 1e-9


def test_default_course_plans_with_a0_and_exact_poses(offset_file: Path, offset: Machine) -> None:
    """The default course, the packaged home offsets, a0 = 0.1 m: planned, poses exact, inside the limits."""
    cfg = dataclasses.replace(Config(), machine=MachineConfig(file=str(offset_file)))
    plan = plan_course(cfg)
    assert plan.report["max_pos_err_mm"] <= 1e-6  # 1e-9 m
    assert plan.report["max_ang_err_deg"] <= math.degrees(1e-9)
    dp, da = kin.pose_error(kin.T_mandrel_tcp(offset, plan.q), course_poses(plan.course))
    assert dp.max() <= 1e-9 and da.max() <= 1e-9
    assert np.all((plan.q >= offset.lower) & (plan.q <= offset.upper))
