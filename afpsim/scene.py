"""The MuJoCo scene of the AFP cell, built with MjSpec from the machine file.

Every body of the arm is placed at its D-H frame at the home configuration and
every joint moves along or about that frame's z axis, so MuJoCo's kinematics is
the D-H chain of :mod:`afpsim.kinematics` (tested to 1e-9). The mandrel body
is the mandrel frame M on a hinge about world x at the machine's axis height.

Bodies: ``mandrel`` (hinge ``mandrel``) in the world; ``gantry_base`` (frame 1,
fixed) > ``carriage`` (slide ``x``) > ``cross_slide`` (slide ``y``) > ``ram``
(slide ``z``) > ``wrist1_link`` > ``wrist2_link`` > ``wrist3_link`` (hinges
``wrist1..3``) > ``head`` (frame T at the nip with the compaction slide at
mid-stroke) > ``roller_carrier`` (slide ``compaction`` along z_T, site ``tcp``
at the nip, roller geom ``roller``). Each of the seven joints has a position
servo named after it; the passive slide has a force actuator ``compaction``
(the pneumatic cylinder). The seven named joints come first, so ``qpos[:7]``
is the joint vector of :data:`afpsim.machine.JOINT_NAMES` and ``qpos[7]`` the
slide, 0 at mid-stroke, positive towards the part.

MuJoCo collides a mesh as its convex hull, and the S-duct is not convex: the
mandrel collides as :func:`collision_slabs`, short convex slabs of the solid
mandrel (each the hull of two neighbouring sections), while the visual mesh
stays whole and collides with nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from afpsim.config import Config, SimConfig
from afpsim.contracts import (
    COMPACTION_JOINT,
    HOUSING_GEOMS,
    JOINT_NAMES,
    MANDREL_BODY,
    MANDREL_MESH,
    MESH_FILE,
    SCENE_FILE,
    SLAB_PREFIX,
)
from afpsim.files import OutputDir
from afpsim.head import add_head, contact_params
from afpsim.kinematics import T_base_frames, T_world_base, link_transforms
from afpsim.machine import Machine, machine_for
from afpsim.mandrel import SDuct, stl_bytes
from afpsim.mjcf import (
    DARK,
    FRAME_CONAFFINITY,
    MANDREL,
    ORANGE,
    PART_CONAFFINITY,
    ROBOT_CONTYPE,
    STEEL,
    collide,
    geom,
    place,
    scene_xml,
    world_box,
)
from afpsim.slabs import CollisionSlabs, collision_slabs

FloatArray = NDArray[np.float64]

BODY_NAMES: tuple[str, ...] = ("carriage", "cross_slide", "ram", "wrist1_link", "wrist2_link", "wrist3_link")
"""Arm bodies moved by joints x, y, z, wrist1, wrist2, wrist3."""
"""Name of the compaction slide joint and of its cylinder actuator."""


@dataclass(frozen=True)
class SceneAssets:
    """What a scene needs besides the machine: the mandrel, its mesh file and collision slabs.

    Attributes:
        duct: The analytic mandrel.
        mesh_stl: Binary STL of the mandrel mesh in frame M.
        n_faces: Triangle count of the mesh.
        chordal_error_m: The bound the mesh was built for [m].
        slabs: The mandrel's collision slabs.
    """

    duct: SDuct
    mesh_stl: bytes
    n_faces: int
    chordal_error_m: float
    slabs: CollisionSlabs


def make_assets(cfg: Config) -> SceneAssets:
    """Build the mandrel, its watertight mesh and its collision slabs from the configuration."""
    duct = SDuct.from_config(cfg.mandrel)
    mesh = duct.mesh(cfg.mandrel.chordal_error_m, cfg.mandrel.n_sections, cfg.mandrel.n_around)
    slabs = collision_slabs(duct, cfg.sim.collision_tolerance_m, cfg.sim.contact_margin_m)
    return SceneAssets(duct, stl_bytes(mesh), len(mesh.faces), cfg.mandrel.chordal_error_m, slabs)


def build_spec(cfg: Config, machine: Machine, assets: SceneAssets) -> mujoco.MjSpec:
    """The scene as an MjSpec; ``spec.compile()`` gives the model.

    Angles are given in radians (``compiler.degree`` off) throughout. Built in
    four parts: the cell frame (floor, stocks, gantry), the mandrel, the arm
    and its housings, the head; then the drives.
    """
    spec = _new_spec(cfg, machine, assets)
    _add_cell_frame(spec.worldbody, machine, assets.duct.length_m)
    mandrel = _add_mandrel(spec.worldbody, machine, assets.duct.length_m)
    flange = _add_arm(spec.worldbody, machine)
    add_head(spec, flange, machine.tool, machine.head, cfg.sim)
    _add_collision_slabs(spec, mandrel, assets.slabs, cfg.sim)
    _add_actuators(spec, machine, cfg)
    key = spec.add_key(name="home")
    key.qpos = [0.0] * (len(JOINT_NAMES) + 1)
    key.ctrl = [0.0] * (len(JOINT_NAMES) + 1)
    return spec


def _new_spec(cfg: Config, machine: Machine, assets: SceneAssets) -> mujoco.MjSpec:
    """Options, visual settings and the assets (floor texture, mandrel mesh)."""
    h = machine.axis_height
    spec = mujoco.MjSpec()
    spec.modelname = "afpsim_cell"
    spec.compiler.degree = False
    spec.compiler.autolimits = True
    spec.option.timestep = cfg.scene.timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # one contact per slab: several points on one flat facet only add facet-edge normals to the roller
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_MULTICCD)
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    spec.stat.center = [0.0, 0.0, h]
    spec.stat.extent = 3.0

    spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.25, 0.27, 0.30],
        rgb2=[0.32, 0.34, 0.37],
        width=300,
        height=300,
    )
    spec.add_material(name="floor", textures=["", "grid"], texrepeat=[8.0, 8.0], reflectance=0.05)
    spec.add_mesh(name=MANDREL_MESH, file=MESH_FILE)
    spec.assets = {MESH_FILE: assets.mesh_stl}
    return spec


def _add_cell_frame(world: mujoco.MjsBody, machine: Machine, length: float) -> None:
    """Light, floor, head/tailstock and the gantry's rails and columns (``[cell]``)."""
    cell, h = machine.cell, machine.axis_height
    light = world.add_light(name="key")
    light.pos = [1.5, -2.0, h + 4.0]
    light.dir = [-0.3, 0.4, -1.0]
    floor = world.add_geom(name="floor")
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [*cell.floor_half_size, 0.05]
    floor.material = "floor"
    collide(floor, 0, FRAME_CONAFFINITY)

    T_world = np.eye(4)
    x_stock = 0.5 * length + cell.stock_offset
    for sign in (-1.0, 1.0):
        g = world_box(world, T_world, (sign * x_stock, 0.0, 0.5 * h), (*cell.stock_half_size, 0.5 * h), DARK)
        collide(g, 0, FRAME_CONAFFINITY)
    rail_z, rail_y, rail_x = _rail_z(machine), cell.rail_span, cell.rail_half_length
    rail, column = cell.rail_half_section, cell.column_half_section
    for sy in (-1.0, 1.0):
        g = world_box(world, T_world, (0.0, sy * rail_y, rail_z), (rail_x, rail, rail), STEEL)
        collide(g, 0, FRAME_CONAFFINITY)
        for sx in (-1.0, 1.0):
            g = world_box(
                world, T_world, (sx * rail_x, sy * rail_y, 0.5 * rail_z), (column, column, 0.5 * rail_z), STEEL
            )
            collide(g, 0, FRAME_CONAFFINITY)


def _rail_z(machine: Machine) -> float:
    """Height of the gantry rails above the floor [m]."""
    return machine.axis_height + machine.cell.rail_height


def _add_mandrel(world: mujoco.MjsBody, machine: Machine, length: float) -> mujoco.MjsBody:
    """The mandrel body, visual mesh and axles; the hinge about x on the rotation axis.

    Frame M is at mid-length, a0 below the rotation axis at q1 = 0 (Table 1's a0,
    a part mounted off-axis); the hinge sits on the axis, a0 along z_M.
    """
    cell = machine.cell
    a0 = machine.joints[0].a_prev
    mandrel = world.add_body(name=MANDREL_BODY)
    mandrel.pos = [0.0, 0.0, machine.axis_height - a0]
    hinge = mandrel.add_joint(name=JOINT_NAMES[0])
    hinge.type = mujoco.mjtJoint.mjJNT_HINGE
    hinge.axis = [1.0, 0.0, 0.0]
    hinge.pos = [0.0, 0.0, a0]
    g = mandrel.add_geom(name="mandrel_visual")
    g.type = mujoco.mjtGeom.mjGEOM_MESH
    g.meshname = MANDREL_MESH
    g.rgba = list(MANDREL)
    g.contype = 0
    g.conaffinity = 0
    g.mass = machine.mandrel_mass
    x_stock = 0.5 * length + cell.stock_offset
    for sign in (-1.0, 1.0):
        g = geom(
            mandrel,
            mujoco.mjtGeom.mjGEOM_CYLINDER,
            [cell.axle_radius],
            DARK,
            fromto=[
                sign * (0.5 * length + cell.axle_gap),
                0.0,
                a0,
                sign * (x_stock - cell.stock_half_size[0]),
                0.0,
                a0,
            ],
        )
        collide(g, 0, FRAME_CONAFFINITY)
    return mandrel


def _add_arm(world: mujoco.MjsBody, machine: Machine) -> mujoco.MjsBody:
    """The arm: each body at its D-H frame at home, joints along local z; returns the flange body."""
    T_world_1 = T_world_base(machine)
    home = np.zeros(len(JOINT_NAMES))
    links = link_transforms(machine, home)
    base = world.add_body(name="gantry_base")
    place(base, T_world_1)
    parent = base
    bodies: list[mujoco.MjsBody] = []
    for i, body_name in enumerate(BODY_NAMES, start=1):
        body = parent.add_body(name=body_name)
        place(body, links[i])
        joint = machine.joints[i]
        jnt = body.add_joint(name=joint.name)
        jnt.type = mujoco.mjtJoint.mjJNT_HINGE if joint.revolute else mujoco.mjtJoint.mjJNT_SLIDE
        jnt.axis = [0.0, 0.0, 1.0]
        bodies.append(body)
        parent = body
    _add_housings(bodies, machine, T_world_1 @ T_base_frames(machine, home))
    return bodies[-1]


def _add_housings(bodies: list[mujoco.MjsBody], machine: Machine, frames_home: FloatArray) -> None:
    """Carriage, cross-slide and ram boxes (world-aligned at home) and the wrist housings."""
    carriage, cross, ram, w1, w2, w3 = bodies
    cell, mass = machine.cell, [j.link_mass for j in machine.joints]
    rail_z = _rail_z(machine)
    wc = frames_home[5][:3, 3]
    a3 = machine.joints[3].a_prev
    c = machine.joints[4].d
    hx, dy, hz = cell.carriage_half_size
    world_box(
        carriage,
        frames_home[0],
        (wc[0] + a3 + cell.carriage_offset, 0.0, rail_z),
        (hx, cell.rail_span + dy, hz),
        STEEL,
        mass=mass[1],
    )
    dx, hy, hz = cell.cross_slide_half_size
    world_box(
        cross,
        frames_home[1],
        (wc[0] + 0.5 * a3, 0.0, rail_z - cell.cross_slide_drop),
        (0.5 * a3 + dx, hy, hz),
        ORANGE,
        mass=mass[2],
    )
    ram_len, r = cell.ram_length, cell.ram_half_section
    housings = [
        world_box(
            ram, frames_home[2], (wc[0], wc[1], wc[2] + c + 0.5 * ram_len), (r, r, 0.5 * ram_len), ORANGE, mass=mass[3]
        ),
        geom(
            w1,
            mujoco.mjtGeom.mjGEOM_CYLINDER,
            [cell.wrist1_radius],
            STEEL,
            fromto=[0.0, 0.0, -c, 0.0, 0.0, -cell.wrist1_gap],
            mass=mass[4],
        ),
        geom(w2, mujoco.mjtGeom.mjGEOM_CYLINDER, [cell.wrist2_radius, cell.wrist2_half_length], DARK, mass=mass[5]),
        geom(
            w3,
            mujoco.mjtGeom.mjGEOM_CYLINDER,
            [cell.wrist3_radius],
            STEEL,
            fromto=[0.0, 0.0, 0.0, 0.0, 0.0, cell.wrist3_length],
            mass=mass[6],
        ),
    ]
    # carriage and cross-slide ride on the rails, >= 1.2 m above the part's swept radius: they collide with nothing
    for g, name in zip(housings, (HOUSING_GEOMS[3], *HOUSING_GEOMS[:3]), strict=True):
        g.name = name
        collide(g, ROBOT_CONTYPE, 0)


def _add_actuators(spec: mujoco.MjSpec, machine: Machine, cfg: Config) -> None:
    """Joint armature and range, one position servo per joint, then the compaction cylinder."""
    continuous = cfg.machine.continuous_mandrel
    for joint in machine.joints:
        jnt = spec.joint(joint.name)
        jnt.armature = joint.armature
        if joint.limited and not (joint.name == "mandrel" and continuous):
            jnt.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            jnt.range = [joint.lower, joint.upper]
        else:
            jnt.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        act = spec.add_actuator(name=joint.name, target=joint.name)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=joint.servo_kp, dampratio=joint.servo_dampratio)
        if jnt.limited == mujoco.mjtLimited.mjLIMITED_TRUE:
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.ctrlrange = [joint.lower, joint.upper]
        else:
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE

    # the pneumatic cylinder of the compaction unit; after the servos, so ctrl[:7] are the servo targets
    cylinder = spec.add_actuator(name=COMPACTION_JOINT, target=COMPACTION_JOINT)
    cylinder.trntype = mujoco.mjtTrn.mjTRN_JOINT
    cylinder.set_to_motor()
    cylinder.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    cylinder.ctrlrange = [0.0, 2.0 * cfg.process.compaction_force_n]


def _add_collision_slabs(spec: mujoco.MjSpec, mandrel: mujoco.MjsBody, slabs: CollisionSlabs, sim: SimConfig) -> None:
    """One mesh geom per slab, hidden (group 3), massless, colliding with the roller only."""
    for k in range(slabs.n_slabs):
        name = f"{SLAB_PREFIX}{k:03d}"
        mesh = spec.add_mesh(name=name)
        mesh.uservert = slabs.vertices[k].reshape(-1).tolist()
        g = mandrel.add_geom(name=name)
        g.type = mujoco.mjtGeom.mjGEOM_MESH
        g.meshname = name
        g.pos = [float(v) for v in slabs.centres[k]]
        g.group = 3
        g.rgba = [0.9, 0.3, 0.3, 0.4]
        collide(g, 0, PART_CONAFFINITY)
        g.density = 0.0
        contact_params(g, sim, slabs.margin_m)


def build_model(
    cfg: Config | None = None, machine: Machine | None = None, assets: SceneAssets | None = None
) -> tuple[mujoco.MjModel, SceneAssets]:
    """Compile the scene of a configuration (default: the embedded demo), building the assets unless given."""
    cfg = cfg or Config()
    machine = machine or machine_for(cfg)
    assets = assets or make_assets(cfg)
    return build_spec(cfg, machine, assets).compile(), assets


def stage_scene(cfg: Config, machine: Machine, out: OutputDir) -> tuple[SceneAssets, mujoco.MjSpec, mujoco.MjModel]:
    """Build and compile the scene and stage ``scene.xml`` and its mesh in ``out``."""
    assets = make_assets(cfg)
    spec = build_spec(cfg, machine, assets)
    model = spec.compile()
    out.path(MESH_FILE).write_bytes(assets.mesh_stl)
    out.path(SCENE_FILE).write_text(scene_xml(spec), encoding="utf-8")
    return assets, spec, model


def write_scene(cfg: Config, out_dir: str | Path, machine: Machine | None = None) -> dict[str, Any]:
    """Write ``scene.xml`` and its mesh into ``out_dir`` (all or nothing).

    Returns:
        A summary: file names, mesh size and chordal error bound.
    """
    with OutputDir(out_dir) as out:
        assets, _, model = stage_scene(cfg, machine or machine_for(cfg), out)
        mujoco.MjModel.from_xml_path(str(out.path(SCENE_FILE)))  # it must load on its own
    return {
        "scene": SCENE_FILE,
        "mesh": MESH_FILE,
        "mesh_faces": assets.n_faces,
        "mesh_bytes": len(assets.mesh_stl),
        "chordal_error_m": assets.chordal_error_m,
        "nbody": model.nbody,
        "njnt": model.njnt,
    }
