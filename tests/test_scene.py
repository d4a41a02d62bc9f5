"""The MuJoCo scene: compiles, steps cleanly, reloads, matches the machine file."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from afpsim.config import Config, MachineConfig
from afpsim.contracts import COMPACTION_JOINT as COMPACTION
from afpsim.contracts import JOINT_NAMES, SLAB_PREFIX
from afpsim.machine import Machine, models_dir
from afpsim.scene import (
    build_model,
    build_spec,
    make_assets,
    scene_xml,
    write_scene,
)
from afpsim.slabs import slab_deviation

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
    assert model.njnt == 8 and model.nu == 8


def load_default_machine() -> Machine:
    from afpsim.machine import machine_for

    return machine_for(Config())


def test_collision_slabs_follow_the_analytic_surface(cfg: Config) -> None:
    """Issue 5: the mandrel's collision surface stays within sim.collision_tolerance_m (0.02 mm) of the duct."""
    assets = make_assets(cfg)
    dev = slab_deviation(assets.duct, assets.slabs)
    assert dev["max_abs_m"] <= cfg.sim.collision_tolerance_m == 2e-5
    assert dev["faces"] > 10_000


def test_compiled_slabs_by_ray_casting(cfg: Config, machine: Machine) -> None:
    """Independent of qhull here: MuJoCo's own compiled hulls, probed along the analytic normal."""
    model, assets = build_model(cfg, machine)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    duct = assets.duct
    rng = np.random.default_rng(7)
    s = rng.uniform(0.01, duct.length_m - 0.01, 2000)
    phi = rng.uniform(-math.pi, math.pi, 2000)
    stand_off = 0.005
    start = duct.point(s, phi) + stand_off * duct.normal(s, phi) + np.array([0.0, 0.0, machine.axis_height])
    groups = np.zeros(6, dtype=np.uint8)
    groups[3] = 1
    geom = np.zeros(1, dtype=np.int32)
    dev = np.empty(s.size)
    for i in range(s.size):
        hit = mujoco.mj_ray(model, data, start[i], -duct.normal(s[i], phi[i]), groups, 1, -1, geom)
        assert hit > 0.0 and model.geom(int(geom[0])).name.startswith(SLAB_PREFIX)
        # the contact surface is the slab grown by the contact margin
        dev[i] = stand_off - hit + cfg.sim.contact_margin_m
    assert np.abs(dev).max() <= cfg.sim.collision_tolerance_m
    assert model.geom("mandrel_visual").contype == 0 and model.geom("mandrel_visual").conaffinity == 0


def test_compaction_slide_and_cylinder(cfg: Config, machine: Machine) -> None:
    model, _ = build_model(cfg, machine)
    slide = model.joint(COMPACTION)
    assert (
        slide.id == 7 and model.jnt_qposadr[slide.id] == 7 and model.jnt_type[slide.id] == mujoco.mjtJoint.mjJNT_SLIDE
    )
    half = 0.5 * cfg.sim.compaction_stroke_m
    np.testing.assert_array_equal(model.jnt_range[slide.id], [-half, half])
    assert model.body(int(model.jnt_bodyid[slide.id])).name == "roller_carrier"
    assert model.body(int(model.site_bodyid[model.site("tcp").id])).name == "roller_carrier"
    # the slide moves along z_T: the tcp site's frame is the carrier's, and the axis is its z
    np.testing.assert_array_equal(model.jnt_axis[slide.id], [0.0, 0.0, 1.0])
    cylinder = model.actuator(COMPACTION)
    assert cylinder.id == 7 and cylinder.trnid[0] == slide.id
    assert model.actuator_gainprm[7, 0] == 1.0 and model.actuator_biastype[7] == mujoco.mjtBias.mjBIAS_NONE
    np.testing.assert_array_equal(model.actuator_ctrlrange[7], [0.0, 2.0 * cfg.process.compaction_force_n])
    assert model.body_mass[model.body("roller_carrier").id] == pytest.approx(cfg.sim.compaction_mass_kg)
    head = model.body("head").id
    assert model.body_subtreemass[head] == pytest.approx(machine.tool.mass)
    names = [model.sensor(i).name for i in range(model.nsensor)]
    assert names == ["tcp_pos", "tcp_quat", "nip_contact"]
    assert model.sensor_reftype[0] == mujoco.mjtObj.mjOBJ_XBODY and model.sensor_refid[0] == model.body("mandrel").id


def test_roller_contact_holds_the_set_force_without_warnings(cfg: Config, machine: Machine) -> None:
    """The roller pressed straight down on the top of the mandrel by the cylinder alone settles at the set force."""
    from afpsim.planning.planner import plan_course

    plan = plan_course(cfg, machine)
    model, _ = build_model(cfg, machine)
    data = mujoco.MjData(model)
    q = plan.q[0]
    data.qpos[:7] = q
    model.opt.gravity[:] = 0.0  # the joints hold without feedforward; the contact alone balances the cylinder
    try:
        for _ in range(500):
            data.ctrl[:7] = q
            data.ctrl[7] = cfg.process.compaction_force_n
            mujoco.mj_step(model, data)
    finally:
        model.opt.gravity[:] = [0.0, 0.0, -9.81]
    force = np.linalg.norm(data.sensordata[8:11])
    assert data.sensordata[7] >= 1  # contacts found (one per slab touched); the force is their net
    assert force == pytest.approx(cfg.process.compaction_force_n, rel=0.01)
    assert _warnings(data) == [0] * len(data.warning)
    # the part holds the roller, not the slide's end stop
    assert abs(data.qpos[7]) < 0.5 * cfg.sim.compaction_stroke_m - 1e-3


def test_cell_geometry_comes_from_the_machine_file(tmp_path: Path) -> None:
    from afpsim.machine import default_machine_path, load_machine

    text = default_machine_path().read_text()
    assert "rail_height_m = 1.9" in text and "ram_length_m = 1.7" in text
    path = tmp_path / "machine.toml"
    path.write_text(
        text.replace("rail_height_m = 1.9", "rail_height_m = 2.1").replace("ram_length_m = 1.7", "ram_length_m = 1.9")
    )
    cfg = Config(machine=MachineConfig(file=str(path)))
    base, _ = build_model(Config())
    moved, _ = build_model(cfg, load_machine(path))
    # the rails (world geoms 3 and 6: floor, two stocks, then rail and two columns per side) rise by 0.2 m;
    # the ram grows by 0.2 m
    np.testing.assert_allclose(moved.geom_pos[[3, 6], 2] - base.geom_pos[[3, 6], 2], 0.2, atol=1e-12)
    ram = [g for g in range(base.ngeom) if base.geom_bodyid[g] == base.body("ram").id]
    assert moved.geom_size[ram[0]][2] - base.geom_size[ram[0]][2] == pytest.approx(0.1)


@pytest.mark.parametrize(
    ("old", "new", "needle"),
    [
        ("ram_length_m = 1.7", "ram_length_m = -1.7", "cell.ram_length_m"),
        ("ram_length_m = 1.7", "ram_lenght_m = 1.7", "cell.ram_lenght_m"),
        ("stock_half_size_m = [0.15, 0.3]", "stock_half_size_m = [0.15]", "cell.stock_half_size_m"),
    ],
)
def test_bad_cell_section_is_refused_naming_the_key(tmp_path: Path, old: str, new: str, needle: str) -> None:
    from afpsim.errors import MachineFileError
    from afpsim.machine import default_machine_path, load_machine

    path = tmp_path / "machine.toml"
    text = default_machine_path().read_text()
    assert old in text
    path.write_text(text.replace(old, new))
    with pytest.raises(MachineFileError, match=needle.replace(".", r"\.")):
        load_machine(path)


def test_roller_width_follows_the_course_up_to_the_heads_widest(tmp_path: Path) -> None:
    """Issue 10 (7): roller width = tow_count x tow_width; a wider band exits 2 naming both."""
    import subprocess
    import sys

    from afpsim.config import ProcessConfig
    from afpsim.contracts import ROLLER_GEOM, ROLLER_VISUAL_GEOM
    from afpsim.errors import ConfigError
    from afpsim.machine import machine_for

    for tows in (8, 12, 16):
        cfg = Config(process=ProcessConfig(tow_count=tows))
        model, _ = build_model(cfg, machine_for(cfg))
        # the colliding roller is crowned (an ellipsoid, half-width along its axis, geom z); the drawn one is flat
        assert model.geom_size[model.geom(ROLLER_GEOM).id][2] == pytest.approx(0.5 * tows * 0.00635, abs=1e-15)
        assert model.geom_size[model.geom(ROLLER_VISUAL_GEOM).id][1] == pytest.approx(0.5 * tows * 0.00635, abs=1e-15)
    with pytest.raises(ConfigError, match=r"tow_count x process.tow_width_m .*tool\.max_roller_width_m = 0\.1016"):
        machine_for(Config(process=ProcessConfig(tow_count=17)))
    conf = tmp_path / "c.toml"
    conf.write_text("[process]\ntow_count = 17\n")
    res = subprocess.run(
        [sys.executable, "-m", "afpsim", "scene", "--config", str(conf), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2
    line = res.stderr.strip()
    assert "\n" not in line and "process.tow_count" in line and "tool.max_roller_width_m" in line
    assert not (tmp_path / "o" / "scene.xml").exists()


def test_every_robot_geom_collides_with_the_part_and_frame_but_not_with_the_robot(
    cfg: Config, machine: Machine
) -> None:
    """MuJoCo pairs: robot geoms meet the slabs, axles, stocks, rails and floor; never each other."""
    from afpsim.contracts import HEAD_BODY_GEOM, HOUSING_GEOMS, MANDREL_BODY, NOSE_GEOM, ROLLER_GEOM

    model, _ = build_model(cfg, machine)

    def meets(a: int, b: int) -> bool:
        return bool(
            model.geom_contype[a] & model.geom_conaffinity[b] or model.geom_contype[b] & model.geom_conaffinity[a]
        )

    robot = [model.geom(n).id for n in (NOSE_GEOM, HEAD_BODY_GEOM, *HOUSING_GEOMS)]
    slabs = [g for g in range(model.ngeom) if model.geom(g).name.startswith(SLAB_PREFIX)]
    mandrel = model.body(MANDREL_BODY).id
    axles = [
        g
        for g in range(model.ngeom)
        if model.geom_bodyid[g] == mandrel and g not in slabs and model.geom_conaffinity[g]
    ]
    frame = [g for g in range(model.ngeom) if model.geom_bodyid[g] == 0 and model.geom_conaffinity[g]]
    assert len(slabs) > 10 and len(axles) == 2 and len(frame) >= 9  # floor, 2 stocks, 2 rails, 4 columns
    for r in robot:
        assert all(meets(r, g) for g in slabs + axles + frame)
        assert not any(meets(r, o) for o in robot + [model.geom(ROLLER_GEOM).id])
    roller = model.geom(ROLLER_GEOM).id
    assert all(meets(roller, g) for g in slabs)
    assert not any(meets(a, b) for a in slabs for b in slabs[:3])


def test_head_envelope_geoms_follow_the_machine_file(cfg: Config, machine: Machine) -> None:
    from afpsim.cell import nose_rotation
    from afpsim.contracts import HEAD_BODY_GEOM, NOSE_GEOM

    model, _ = build_model(cfg, machine)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    head = model.body("head").id
    R_head, p_head = data.xmat[head].reshape(3, 3), data.xpos[head]
    env = machine.head
    for name, lo, hi, R in (
        (NOSE_GEOM, env.nose_lo, env.nose_hi, nose_rotation(env.nose_pitch)),
        (HEAD_BODY_GEOM, env.body_lo, env.body_hi, np.eye(3)),
    ):
        g = model.geom(name).id
        np.testing.assert_allclose(model.geom_size[g], 0.5 * (np.array(hi) - np.array(lo)), atol=1e-12)
        centre = p_head + R_head @ (R @ (0.5 * (np.array(hi) + np.array(lo))))
        np.testing.assert_allclose(data.geom_xpos[g], centre, atol=1e-9)
        np.testing.assert_allclose(data.geom_xmat[g].reshape(3, 3), R_head @ R, atol=1e-9)


@pytest.mark.parametrize(
    ("old", "new", "needle"),
    [
        ("nose_pitch_deg = 20.0", "nose_pitch_deg = 95.0", "head.nose_pitch_deg"),
        ("body_hi_m = [0.150, 0.150, -0.120]", "body_hi_m = [0.150, 0.150, 0.120]", "head.body_lo_m"),
        ("ram_soft_clearance_m = 0.100", "ram_soft_clearance_m = 0.010", "head.ram_soft_clearance_m"),
        ("sample_spacing_m = 0.02", "sample_spacing_m = 0.0", "head.sample_spacing_m"),
        ("nose_min_clearance_m = 0.002", "nose_min_clerance_m = 0.002", "head.nose_min_clerance_m"),
    ],
)
def test_bad_head_section_is_refused_naming_the_key(tmp_path: Path, old: str, new: str, needle: str) -> None:
    from afpsim.errors import MachineFileError
    from afpsim.machine import default_machine_path, load_machine

    text = default_machine_path().read_text()
    assert old in text
    path = tmp_path / "machine.toml"
    path.write_text(text.replace(old, new))
    with pytest.raises(MachineFileError, match=needle.replace(".", r"\.")):
        load_machine(path)
