"""Analytic D-H kinematics against MuJoCo and against a scalar reference."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from afpsim import kinematics as kin
from afpsim.config import Config
from afpsim.contracts import JOINT_NAMES
from afpsim.machine import Machine
from afpsim.scene import build_model, write_scene


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _trans(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [x, y, z]
    return T


def _scalar_T_mandrel_tcp(machine: Machine, q: np.ndarray) -> np.ndarray:
    """Reference: the D-H product written out joint by joint, one pose at a time."""
    T = np.eye(4)
    T[:3, :3] = kin.R_MANDREL_BASE
    for i, j in enumerate(machine.joints):
        if j.revolute:
            theta, d = j.theta + (-q[i] if i == 0 else q[i]), j.d
        else:
            theta, d = j.theta, j.d + q[i]
        T = T @ _rot_x(j.alpha_prev) @ _trans(j.a_prev, 0, 0) @ _rot_z(theta) @ _trans(0, 0, d)
    return T @ machine.tool.T_flange_tool


def _random_q(machine: Machine, n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(machine.lower, machine.upper, (n, len(JOINT_NAMES)))


def test_vectorised_fk_equals_scalar_reference(machine: Machine) -> None:
    q = _random_q(machine, 200)
    T = kin.T_mandrel_tcp(machine, q)
    for i in range(len(q)):
        np.testing.assert_allclose(T[i], _scalar_T_mandrel_tcp(machine, q[i]), atol=1e-13)


def test_relative_pose_equals_world_poses(machine: Machine) -> None:
    q = _random_q(machine, 500, seed=1)
    T_rel = kin.invert_transform(kin.T_world_mandrel(machine, q[:, 0])) @ kin.T_world_tcp(machine, q)
    dp, da = kin.pose_error(T_rel, kin.T_mandrel_tcp(machine, q))
    assert dp.max() < 1e-12 and da.max() < 1e-12


def _mujoco_T_mandrel_tcp(model: mujoco.MjModel, q: np.ndarray) -> np.ndarray:
    data = mujoco.MjData(model)
    site = model.site("tcp").id
    body = model.body("mandrel").id
    out = np.empty((len(q), 4, 4))
    for i, qi in enumerate(q):
        data.qpos[:7] = qi
        mujoco.mj_kinematics(model, data)
        T_wm = np.eye(4)
        T_wm[:3, :3] = data.xmat[body].reshape(3, 3)
        T_wm[:3, 3] = data.xpos[body]
        T_wt = np.eye(4)
        T_wt[:3, :3] = data.site_xmat[site].reshape(3, 3)
        T_wt[:3, 3] = data.site_xpos[site]
        out[i] = kin.invert_transform(T_wm) @ T_wt
    return out


def test_analytic_fk_equals_mujoco_for_1000_random_q(machine: Machine, tmp_path: Path) -> None:
    model, _ = build_model(Config(), machine)
    # the seven named joints come first; the compaction slide (at 0, mid-stroke) after them
    assert tuple(model.joint(i).name for i in range(model.njnt)) == (*JOINT_NAMES, "compaction")
    q = _random_q(machine, 1000, seed=2)
    T_ref = kin.T_mandrel_tcp(machine, q)
    dp, da = kin.pose_error(_mujoco_T_mandrel_tcp(model, q), T_ref)
    assert dp.max() <= 1e-9
    assert da.max() <= 1e-9
    # the written scene.xml is the same machine, not a 6-digit copy of it
    write_scene(Config(), tmp_path, machine)
    reloaded = mujoco.MjModel.from_xml_path(str(tmp_path / "scene.xml"))
    dp, da = kin.pose_error(_mujoco_T_mandrel_tcp(reloaded, q), T_ref)
    assert dp.max() <= 1e-9
    assert da.max() <= 1e-9


def test_tool_frame_convention(machine: Machine) -> None:
    """z_T of the mounted head makes mount_tilt with z7; the TCP lies length_m along z_T."""
    T = machine.tool.T_flange_tool
    R = T[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0)
    assert math.acos(R[2, 2]) == pytest.approx(machine.tool.mount_tilt)
    np.testing.assert_allclose(T[:3, 3], machine.tool.length * R[:, 2], atol=1e-15)


def test_home_pose_geometry(machine: Machine) -> None:
    frames = kin.T_world_base(machine) @ kin.T_base_frames(machine, np.zeros(7))
    wrist_centre = frames[5][:3, 3]
    np.testing.assert_allclose(wrist_centre, [0.0, 0.0, machine.axis_height + 0.8], atol=1e-12)
    # prismatic axes: x along +x_W, y along +y_W, z (ram) plunging along -z_W
    q = np.zeros((4, 7))
    for k in range(3):
        q[k + 1, k + 1] = 0.1
    wc = (kin.T_world_base(machine) @ kin.T_base_frames(machine, q))[:, 5, :3, 3]
    np.testing.assert_allclose(wc[1:] - wc[0], [[0.1, 0, 0], [0, 0.1, 0], [0, 0, -0.1]], atol=1e-12)


def test_quaternion_round_trip() -> None:
    rng = np.random.default_rng(5)
    quat = rng.normal(size=(1000, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    quat *= np.sign(quat[:, :1])
    R = kin.quat_wxyz_to_matrix(quat)
    np.testing.assert_allclose(kin.matrix_to_quat_wxyz(R), quat, atol=1e-12)
    # agrees with MuJoCo's own conversion
    for qi, Ri in zip(quat[:50], R[:50], strict=True):
        out = np.zeros(9)
        mujoco.mju_quat2Mat(out, qi)
        np.testing.assert_allclose(out.reshape(3, 3), Ri, atol=1e-14)


def test_rotation_angle_is_accurate_near_zero() -> None:
    R = kin.quat_wxyz_to_matrix(np.array([math.cos(0.5e-10), math.sin(0.5e-10), 0, 0]))
    assert kin.rotation_angle(np.eye(3), R) == pytest.approx(1e-10, rel=1e-5)
