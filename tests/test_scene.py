"""The MuJoCo scene: compiles, steps cleanly, reloads, matches the machine file."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from afpsim.config import Config, MachineConfig
from afpsim.machine import JOINT_NAMES, Machine, models_dir
from afpsim.scene import build_model, build_spec, make_assets, scene_xml, write_scene

# DESIGN.md section 2: Table 1's ranges, prismatic ones read as centimetres.
TABLE1_RANGES = {
    "mandrel": (-math.pi, math.pi),
    "x": (-1.5, 1.5),
    "y": (-1.1, 1.1),
    "z": (-1.0, 1.0),
    "wrist1": (math.radians(-90), math.radians(90)),
    "wrist2": (math.radians(-110), math.radians(110)),
    "wrist3": (math.radians(-260), math.radians(260)),
}


def _warnings(data: mujoco.MjData) -> list[int]:
    return [int(data.warning[i].number) for i in range(len(data.warning))]


def test_scene_steps_one_second_without_warnings(machine: Machine) -> None:
    model, _ = build_model(Config(), machine)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    for _ in range(round(1.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
    assert data.time == pytest.approx(1.0)
    assert _warnings(data) == [0] * len(data.warning)
    assert np.all(np.isfinite(data.qpos))
    # the servos hold home against gravity to within a centimetre / a few mrad
    assert np.max(np.abs(data.qpos[1:4])) < 0.01
    assert np.max(np.abs(data.qpos[[0, 4, 5, 6]])) < 0.005


def test_joint_ranges_match_machine_file_and_table1(machine: Machine, tmp_path: Path) -> None:
    write_scene(Config(), tmp_path, machine)
    model, _ = build_model(Config(), machine)
    reloaded = mujoco.MjModel.from_xml_path(str(tmp_path / "scene.xml"))
    for m in (model, reloaded):
        for i, name in enumerate(JOINT_NAMES):
            j = m.joint(name)
            assert bool(m.jnt_limited[j.id])
            assert tuple(m.jnt_range[j.id]) == (machine.joints[i].lower, machine.joints[i].upper)
            assert m.jnt_range[j.id] == pytest.approx(TABLE1_RANGES[name], abs=1e-15)
            assert m.actuator(name).trnid[0] == j.id
            np.testing.assert_array_equal(m.actuator_ctrlrange[m.actuator(name).id], m.jnt_range[j.id])
    np.testing.assert_array_equal(model.jnt_range, reloaded.jnt_range)
    assert [reloaded.jnt_type[i] for i in range(7)] == [mujoco.mjtJoint.mjJNT_HINGE] + [
        mujoco.mjtJoint.mjJNT_SLIDE
    ] * 3 + [mujoco.mjtJoint.mjJNT_HINGE] * 3


def test_continuous_mandrel_option_lifts_only_the_mandrel_limit(machine: Machine) -> None:
    cfg = Config(machine=MachineConfig(continuous_mandrel=True))
    model, _ = build_model(cfg)
    assert not model.jnt_limited[model.joint("mandrel").id]
    assert not model.actuator_ctrllimited[model.actuator("mandrel").id]
    assert all(model.jnt_limited[model.joint(n).id] for n in JOINT_NAMES[1:])


def test_tcp_is_the_nip_of_the_roller(machine: Machine) -> None:
    model, _ = build_model(Config(), machine)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    R = data.site_xmat[model.site("tcp").id].reshape(3, 3)
    roller = model.geom("roller")
    centre = data.geom_xpos[roller.id]
    z_axis = data.geom_xmat[roller.id].reshape(3, 3)[:, 2]
    # roller axis is y_T; its centre lies one radius behind the nip along -z_T
    assert abs(abs(float(z_axis @ R[:, 1])) - 1.0) < 1e-12
    np.testing.assert_allclose(
        centre, data.site_xpos[model.site("tcp").id] - machine.tool.roller_radius * R[:, 2], atol=1e-12
    )
    assert model.geom_size[roller.id][0] == machine.tool.roller_radius
    assert model.geom_contype[roller.id] == 1


def test_packaged_default_scene_is_current_and_loads() -> None:
    cfg = Config()
    xml = (models_dir() / "scene.xml").read_text(encoding="utf-8")
    assets = make_assets(cfg)
    assert xml == scene_xml(build_spec(cfg, load_default_machine(), assets)), "run `afpsim scene --out models`"
    assert (models_dir() / "mandrel.stl").read_bytes() == assets.mesh_stl
    model = mujoco.MjModel.from_xml_path(str(models_dir() / "scene.xml"))
    assert model.njnt == 7 and model.nu == 7


def load_default_machine() -> Machine:
    from afpsim.machine import load_machine

    return load_machine()
