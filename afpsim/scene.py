"""The MuJoCo scene of the AFP cell, built with MjSpec from the machine file.

Every body of the arm is placed at its D-H frame at the home configuration and
every joint moves along or about that frame's z axis, so MuJoCo's kinematics is
the D-H chain of :mod:`afpsim.kinematics` (tested to 1e-9). The mandrel body
is the mandrel frame M on a hinge about world x at the machine's axis height.

Bodies: ``mandrel`` (hinge ``mandrel``) in the world; ``gantry_base`` (frame 1,
fixed) > ``carriage`` (slide ``x``) > ``cross_slide`` (slide ``y``) > ``ram``
(slide ``z``) > ``wrist1_link`` > ``wrist2_link`` > ``wrist3_link`` (hinges
``wrist1..3``) > ``head`` (frame T at the nip, site ``tcp``, roller geom
``roller``). Each joint has a position servo named after it.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from afpsim.config import Config
from afpsim.io import OutputDir
from afpsim.kinematics import T_base_frames, T_world_base, link_transforms, matrix_to_quat_wxyz
from afpsim.machine import JOINT_NAMES, Machine, load_machine
from afpsim.mandrel import SDuct, stl_bytes

FloatArray = NDArray[np.float64]

MESH_FILE = "mandrel.stl"
SCENE_FILE = "scene.xml"
BODY_NAMES: tuple[str, ...] = ("carriage", "cross_slide", "ram", "wrist1_link", "wrist2_link", "wrist3_link")
"""Arm bodies moved by joints x, y, z, wrist1, wrist2, wrist3."""

_STEEL = (0.62, 0.64, 0.68, 1.0)
_ORANGE = (0.95, 0.55, 0.10, 1.0)
_DARK = (0.20, 0.22, 0.25, 1.0)
_MANDREL = (0.55, 0.70, 0.85, 1.0)


@dataclass(frozen=True)
class SceneAssets:
    """What a scene needs besides the machine: the mandrel and its mesh file.

    Attributes:
        duct: The analytic mandrel.
        mesh_stl: Binary STL of the mandrel mesh in frame M.
        n_faces: Triangle count of the mesh.
        chordal_error_m: The bound the mesh was built for [m].
    """

    duct: SDuct
    mesh_stl: bytes
    n_faces: int
    chordal_error_m: float


def make_assets(cfg: Config) -> SceneAssets:
    """Build the mandrel and its watertight mesh from the configuration."""
    duct = SDuct.from_config(cfg.mandrel)
    mesh = duct.mesh(cfg.mandrel.chordal_error_m, cfg.mandrel.n_sections, cfg.mandrel.n_around)
    return SceneAssets(duct, stl_bytes(mesh), len(mesh.faces), cfg.mandrel.chordal_error_m)


def _quat(R: FloatArray) -> list[float]:
    return [float(v) for v in matrix_to_quat_wxyz(R)]


def _place(frame: mujoco.MjsBody | mujoco.MjsGeom | mujoco.MjsSite, T: FloatArray) -> None:
    frame.pos = [float(v) for v in T[:3, 3]]
    frame.quat = _quat(T[:3, :3])


def _world_box(
    body: mujoco.MjsBody,
    T_world_body: FloatArray,
    centre_world: tuple[float, float, float],
    half_world: tuple[float, float, float],
    rgba: tuple[float, ...],
    mass: float = 0.0,
    name: str = "",
) -> None:
    """A world-axis-aligned visual box given at the home pose, attached to ``body``."""
    R = T_world_body[:3, :3]
    g = body.add_geom(name=name) if name else body.add_geom()
    g.type = mujoco.mjtGeom.mjGEOM_BOX
    g.size = [float(v) for v in half_world]
    g.pos = [float(v) for v in R.T @ (np.asarray(centre_world) - T_world_body[:3, 3])]
    g.quat = _quat(R.T)
    g.rgba = list(rgba)
    g.contype = 0
    g.conaffinity = 0
    _set_mass(g, mass)


def _set_mass(g: mujoco.MjsGeom, mass: float) -> None:
    if mass > 0.0:
        g.mass = mass
    else:
        g.density = 0.0


def _geom(
    body: mujoco.MjsBody,
    kind: mujoco.mjtGeom,
    size: list[float],
    rgba: tuple[float, ...],
    *,
    pos: list[float] | None = None,
    quat: list[float] | None = None,
    fromto: list[float] | None = None,
    mass: float = 0.0,
    name: str = "",
    collide: bool = False,
) -> mujoco.MjsGeom:
    g = body.add_geom(name=name) if name else body.add_geom()
    g.type = kind
    g.size = size + [0.0] * (3 - len(size))
    if fromto is not None:
        g.fromto = fromto
    if pos is not None:
        g.pos = pos
    if quat is not None:
        g.quat = quat
    g.rgba = list(rgba)
    g.contype = 1 if collide else 0
    g.conaffinity = 1 if collide else 0
    _set_mass(g, mass)
    return g


def build_spec(cfg: Config, machine: Machine, assets: SceneAssets) -> mujoco.MjSpec:
    """The scene as an MjSpec; compile it with :func:`compile_spec`.

    Angles are given in radians (``compiler.degree`` off) throughout.
    """
    duct = assets.duct
    L, h = duct.length_m, machine.axis_height
    spec = mujoco.MjSpec()
    spec.modelname = "afpsim_cell"
    spec.compiler.degree = False
    spec.compiler.autolimits = True
    spec.option.timestep = cfg.scene.timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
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
    spec.add_mesh(name="mandrel", file=MESH_FILE)
    spec.assets = {MESH_FILE: assets.mesh_stl}

    world = spec.worldbody
    light = world.add_light(name="key")
    light.pos = [1.5, -2.0, h + 4.0]
    light.dir = [-0.3, 0.4, -1.0]
    floor = world.add_geom(name="floor")
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [5.0, 4.0, 0.05]
    floor.material = "floor"
    floor.contype = 0
    floor.conaffinity = 0

    T_world = np.eye(4)
    x_stock = 0.5 * L + 0.3
    for sign in (-1.0, 1.0):
        _world_box(world, T_world, (sign * x_stock, 0.0, 0.5 * h), (0.15, 0.3, 0.5 * h), _DARK)
    rail_z, rail_y, rail_x = h + 1.9, 1.5, 2.4
    for sy in (-1.0, 1.0):
        _world_box(world, T_world, (0.0, sy * rail_y, rail_z), (rail_x, 0.08, 0.08), _STEEL)
        for sx in (-1.0, 1.0):
            _world_box(world, T_world, (sx * rail_x, sy * rail_y, 0.5 * rail_z), (0.1, 0.1, 0.5 * rail_z), _STEEL)

    # Mandrel: frame M on the rotation axis at mid-length, hinge about x.
    mandrel = world.add_body(name="mandrel")
    mandrel.pos = [0.0, 0.0, h]
    hinge = mandrel.add_joint(name="mandrel")
    hinge.type = mujoco.mjtJoint.mjJNT_HINGE
    hinge.axis = [1.0, 0.0, 0.0]
    g = mandrel.add_geom(name="mandrel_visual")
    g.type = mujoco.mjtGeom.mjGEOM_MESH
    g.meshname = "mandrel"
    g.rgba = list(_MANDREL)
    g.contype = 0
    g.conaffinity = 0
    g.mass = machine.mandrel_mass
    for sign in (-1.0, 1.0):
        _geom(
            mandrel,
            mujoco.mjtGeom.mjGEOM_CYLINDER,
            [0.06],
            _DARK,
            fromto=[sign * 0.5 * L, 0.0, 0.0, sign * (x_stock - 0.15), 0.0, 0.0],
        )

    # Arm: each body at its D-H frame at home; joints along local z.
    T_world_1 = T_world_base(machine)
    home = np.zeros(len(JOINT_NAMES))
    links = link_transforms(machine, home)
    frames_home = T_world_1 @ T_base_frames(machine, home)
    base = world.add_body(name="gantry_base")
    _place(base, T_world_1)
    parent = base
    bodies: list[mujoco.MjsBody] = []
    for i, body_name in enumerate(BODY_NAMES, start=1):
        body = parent.add_body(name=body_name)
        _place(body, links[i])
        joint = machine.joints[i]
        jnt = body.add_joint(name=joint.name)
        jnt.type = mujoco.mjtJoint.mjJNT_HINGE if joint.revolute else mujoco.mjtJoint.mjJNT_SLIDE
        jnt.axis = [0.0, 0.0, 1.0]
        bodies.append(body)
        parent = body

    carriage, cross, ram, w1, w2, w3 = bodies
    wc = frames_home[5][:3, 3]
    a3 = machine.joints[3].a_prev
    c = machine.joints[4].d
    _world_box(
        carriage,
        frames_home[0],
        (wc[0] + a3 + 0.1, 0.0, rail_z),
        (0.12, rail_y + 0.1, 0.12),
        _STEEL,
        mass=machine.joints[1].link_mass,
    )
    _world_box(
        cross,
        frames_home[1],
        (wc[0] + 0.5 * a3, 0.0, rail_z - 0.05),
        (0.5 * a3 + 0.08, 0.2, 0.2),
        _ORANGE,
        mass=machine.joints[2].link_mass,
    )
    ram_len = 1.7
    _world_box(
        ram,
        frames_home[2],
        (wc[0], wc[1], wc[2] + c + 0.5 * ram_len),
        (0.08, 0.08, 0.5 * ram_len),
        _ORANGE,
        mass=machine.joints[3].link_mass,
    )
    _geom(
        w1,
        mujoco.mjtGeom.mjGEOM_CYLINDER,
        [0.08],
        _STEEL,
        fromto=[0.0, 0.0, -c, 0.0, 0.0, -0.05],
        mass=machine.joints[4].link_mass,
    )
    _geom(w2, mujoco.mjtGeom.mjGEOM_CYLINDER, [0.075, 0.09], _DARK, mass=machine.joints[5].link_mass)
    _geom(
        w3,
        mujoco.mjtGeom.mjGEOM_CYLINDER,
        [0.06],
        _STEEL,
        fromto=[0.0, 0.0, 0.0, 0.0, 0.0, 0.12],
        mass=machine.joints[6].link_mass,
    )

    tool = machine.tool
    head = w3.add_body(name="head")
    _place(head, tool.T_flange_tool)
    _geom(
        head,
        mujoco.mjtGeom.mjGEOM_CYLINDER,
        [0.045],
        _ORANGE,
        fromto=[0.0, 0.0, -tool.length, 0.0, 0.0, -0.16],
        mass=0.5 * tool.mass,
    )
    _geom(
        head,
        mujoco.mjtGeom.mjGEOM_BOX,
        [0.07, 0.5 * tool.roller_width + 0.02, 0.05],
        _DARK,
        pos=[0.0, 0.0, -0.11],
        mass=0.5 * tool.mass,
    )
    r = tool.roller_radius
    _geom(
        head,
        mujoco.mjtGeom.mjGEOM_CYLINDER,
        [r, 0.5 * tool.roller_width],
        (0.15, 0.15, 0.15, 1.0),
        pos=[0.0, 0.0, -r],
        quat=[math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0],
        name="roller",
        collide=True,
    )
    tcp = head.add_site(name="tcp")
    tcp.pos = [0.0, 0.0, 0.0]
    tcp.size = [0.01, 0.0, 0.0]
    tcp.rgba = [1.0, 0.1, 0.1, 1.0]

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

    key = spec.add_key(name="home")
    key.qpos = [0.0] * len(JOINT_NAMES)
    key.ctrl = [0.0] * len(JOINT_NAMES)
    return spec


def _fmt(values: object) -> str:
    return " ".join(repr(float(v)) for v in np.atleast_1d(np.asarray(values, dtype=float)))


def scene_xml(spec: mujoco.MjSpec) -> str:
    """MJCF text of a compiled spec with the kinematic numbers at full precision.

    MjSpec.to_xml writes six significant digits, which would move the tool by
    ~1e-6 m and change the joint ranges; the values that define the chain and
    the limits (body and site poses, joint ranges, control ranges) are written
    again from the spec with round-trip precision.
    """
    root = ET.fromstring(spec.to_xml())
    for elem in root.iter():
        name = elem.get("name")
        if name is None:
            continue
        if elem.tag == "body":
            body = spec.body(name)
            elem.set("pos", _fmt(body.pos))
            elem.set("quat", _fmt(body.quat))
        elif elem.tag == "site":
            site = spec.site(name)
            elem.set("pos", _fmt(site.pos))
            elem.set("quat", _fmt(site.quat))
        elif elem.tag == "joint" and "range" in elem.attrib:
            elem.set("range", _fmt(spec.joint(name).range))
        elif elem.tag == "general" and "ctrlrange" in elem.attrib:
            elem.set("ctrlrange", _fmt(spec.actuator(name).ctrlrange))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def compile_spec(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """Compile a scene spec into a model."""
    return spec.compile()


def build_model(cfg: Config | None = None, machine: Machine | None = None) -> tuple[mujoco.MjModel, SceneAssets]:
    """Compile the scene of a configuration (default: the embedded demo)."""
    cfg = cfg or Config()
    machine = machine or load_machine(cfg.machine.file or None, continuous_mandrel=cfg.machine.continuous_mandrel)
    assets = make_assets(cfg)
    return compile_spec(build_spec(cfg, machine, assets)), assets


def write_scene(cfg: Config, out_dir: str | Path, machine: Machine | None = None) -> dict[str, Any]:
    """Write ``scene.xml`` and its mesh into ``out_dir`` (all or nothing).

    Returns:
        A summary: file names, mesh size and chordal error bound.
    """
    machine = machine or load_machine(cfg.machine.file or None, continuous_mandrel=cfg.machine.continuous_mandrel)
    assets = make_assets(cfg)
    spec = build_spec(cfg, machine, assets)
    model = compile_spec(spec)
    xml = scene_xml(spec)
    with OutputDir(out_dir) as out:
        out.path(MESH_FILE).write_bytes(assets.mesh_stl)
        out.path(SCENE_FILE).write_text(xml, encoding="utf-8")
        mujoco.MjModel.from_xml_path(str(out.path(SCENE_FILE)))
    return {
        "scene": SCENE_FILE,
        "mesh": MESH_FILE,
        "mesh_faces": assets.n_faces,
        "mesh_bytes": len(assets.mesh_stl),
        "chordal_error_m": assets.chordal_error_m,
        "nbody": model.nbody,
        "njnt": model.njnt,
    }
