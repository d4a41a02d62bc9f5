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

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from afpsim.config import Config, SimConfig
from afpsim.contracts import (
    COMPACTION_JOINT,
    JOINT_NAMES,
    MANDREL_BODY,
    MANDREL_MESH,
    MESH_FILE,
    NIP_CONTACT_SENSOR,
    ROLLER_CARRIER_BODY,
    ROLLER_GEOM,
    SCENE_FILE,
    SLAB_PREFIX,
    TCP_POS_SENSOR,
    TCP_QUAT_SENSOR,
    TCP_SITE,
)
from afpsim.errors import ConfigError
from afpsim.files import OutputDir
from afpsim.kinematics import T_base_frames, T_world_base, link_transforms, matrix_to_quat_wxyz
from afpsim.machine import Machine, Tool, machine_for
from afpsim.mandrel import SDuct, stl_bytes

FloatArray = NDArray[np.float64]

BODY_NAMES: tuple[str, ...] = ("carriage", "cross_slide", "ram", "wrist1_link", "wrist2_link", "wrist3_link")
"""Arm bodies moved by joints x, y, z, wrist1, wrist2, wrist3."""
"""Name of the compaction slide joint and of its cylinder actuator."""
PHI_SHARE = 0.25
"""Share of the collision tolerance given to the chords round a section (see :func:`collision_slabs`)."""
_CONTACT_FOUND, _CONTACT_FORCE, _CONTACT_NETFORCE = 1, 2, 3
"""Contact sensor: data bits 'found' and 'force', reduction 'netforce' (MJCF ``data``/``reduce``)."""

_STEEL = (0.62, 0.64, 0.68, 1.0)
_ORANGE = (0.95, 0.55, 0.10, 1.0)
_DARK = (0.20, 0.22, 0.25, 1.0)
_MANDREL = (0.55, 0.70, 0.85, 1.0)


@dataclass(frozen=True)
class CollisionSlabs:
    """The mandrel's collision representation: convex slabs along its length.

    Slab k is the convex hull of the sections at ``stations[k]`` and
    ``stations[k + 1]``, each a regular polygon of ``n_around`` vertices. The
    vertices lie on circles of radius ``R * 2 / (1 + cos(pi / n_around))``,
    a little outside the section, so that the polygon's edges cross it and the
    chord error round the section is split evenly inside and outside. Then
    every vertex moves ``margin_m`` in along the surface normal: MuJoCo
    holds a contact at the distance of the contact margin, so the surface
    the roller rides on is the slab grown by the margin (which also rounds
    the slab's convex edges a little).

    Attributes:
        stations: Section stations [m], ``(n_slabs + 1,)``.
        n_around: Vertices per section.
        centres: Origin of each slab's mesh in M [m], ``(n_slabs, 3)``.
        vertices: Slab vertices relative to their centre, in M axes [m],
            ``(n_slabs, 2 * n_around, 3)``: section k then section k + 1.
        tolerance_m: The deviation bound the slabs were sized for [m].
        margin_m: Contact margin the vertices were moved in by [m].
    """

    stations: FloatArray
    n_around: int
    centres: FloatArray
    vertices: FloatArray
    tolerance_m: float
    margin_m: float

    @property
    def n_slabs(self) -> int:
        return int(self.centres.shape[0])

    def section_angles(self) -> FloatArray:
        """Angles of the section vertices [rad], ``(n_around,)``."""
        return np.linspace(-math.pi, math.pi, self.n_around, endpoint=False)


def collision_slabs(duct: SDuct, tolerance_m: float, margin_m: float = 0.0) -> CollisionSlabs:
    """Convex slabs whose hull surface stays within ``tolerance_m`` of the mandrel.

    A flat face between sections ``ds`` apart and vertices ``dphi`` apart
    leaves the surface by about ``|e| ds^2 / 8`` along the duct (e = X_ss . N,
    which changes sign between the outside and the inside of the bend, where
    the hull bridges the concave surface) and, with the inflated sections, by
    ``R dphi^2 / 16`` either way round it; the two add up. Of 90 % of the
    bound, :data:`PHI_SHARE` goes round the section and the rest along it,
    where the stations are marched with the largest ``|e|`` over each step,
    so the slabs are shorter where the duct bends most. The facets also tilt
    the contact normal (by up to half a facet angle), which pushes the roller
    sideways: the small share round the section keeps that tilt, the larger
    of the two, near the one along the duct.

    Args:
        duct: The mandrel.
        tolerance_m: Largest allowed distance of the slab surface from the
            analytic surface [m].
        margin_m: Contact margin the slabs are shrunk by [m].
    """
    if not (math.isfinite(tolerance_m) and tolerance_m > 0.0):
        raise ConfigError(f"sim.collision_tolerance_m = {tolerance_m!r} must be > 0")
    budget = 0.9 * tolerance_m
    r_max = max(duct.throat_radius_m, duct.face_radius_m)
    n_around = max(16, math.ceil(2.0 * math.pi / math.sqrt(16.0 * PHI_SHARE * budget / r_max)))
    dphi = 2.0 * math.pi / n_around
    s_budget = budget - r_max * (1.0 - math.cos(0.5 * dphi)) / (1.0 + math.cos(0.5 * dphi))

    # |e| peaks on the outside or the inside of the bend (phi = 0, pi), both on the grid
    s_fine = np.linspace(0.0, duct.length_m, 2001)
    d = duct.derivatives(s_fine[:, None], np.linspace(-math.pi, math.pi, 73)[None, :])
    normal = np.cross(d.X_s, d.X_phi)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    e_max = np.max(np.abs(np.einsum("...i,...i", d.X_ss, normal)), axis=1)
    stations = [0.0]
    while stations[-1] < duct.length_m:
        s0 = stations[-1]
        i0 = int(np.searchsorted(s_fine, s0, side="right")) - 1
        step = math.sqrt(8.0 * s_budget / max(float(e_max[i0]), 1e-9))
        while True:
            i1 = int(np.searchsorted(s_fine, s0 + step, side="right")) + 1
            allowed = math.sqrt(8.0 * s_budget / max(float(e_max[i0:i1].max()), 1e-9))
            if allowed >= step:
                break
            step = 0.98 * allowed
        stations.append(min(s0 + step, duct.length_m))
    s_sec = np.array(stations)
    phi = np.linspace(-math.pi, math.pi, n_around, endpoint=False)
    inflate = 2.0 / (1.0 + math.cos(0.5 * dphi))
    centre_line = duct.centreline(s_sec)
    rings = centre_line[:, None, :] + inflate * (duct.point(s_sec[:, None], phi[None, :]) - centre_line[:, None, :])
    rings -= margin_m * duct.normal(s_sec[:, None], phi[None, :])
    pairs = np.concatenate([rings[:-1], rings[1:]], axis=1)
    # rounded centres and float32-exact offsets keep the written MJCF exact
    centres = np.round(pairs.mean(axis=1), 4)
    vertices = (pairs - centres[:, None, :]).astype(np.float32).astype(np.float64)
    return CollisionSlabs(s_sec, n_around, centres, vertices, tolerance_m, margin_m)


_FACE_SAMPLES = (
    np.array(
        [[6, 0, 0], [0, 6, 0], [0, 0, 6], [3, 3, 0], [0, 3, 3], [3, 0, 3], [2, 2, 2], [4, 1, 1], [1, 4, 1], [1, 1, 4]],
        dtype=float,
    )
    / 6.0
)
"""Barycentric samples of a face: vertices, edge midpoints, centroid, and halfway to each vertex."""


def slab_deviation(duct: SDuct, slabs: CollisionSlabs) -> dict[str, float]:
    """Distance of the slab hulls' wall faces from the analytic surface, measured.

    Every hull face (qhull, as MuJoCo builds it) that joins the two sections
    of a slab is sampled at :data:`_FACE_SAMPLES` and each sample projected
    onto the analytic surface (Newton from the interpolated section
    coordinates, which are within microns of the foot point). The cap faces
    lie inside the solid, between slabs, and are not part of the surface.
    Distances are those of the contact surface, the faces moved out by the
    contact margin.

    Returns:
        ``max_outside_m`` (largest distance outside the surface), ``max_inside_m``
        (largest distance inside, >= 0), ``max_abs_m``, and ``faces``, the
        number of wall faces measured.
    """
    from scipy.spatial import ConvexHull

    n = slabs.n_around
    phi = slabs.section_angles()
    bary = _FACE_SAMPLES
    pts_all, s_all, phi_all = [], [], []
    for k in range(slabs.n_slabs):
        hull = ConvexHull(slabs.vertices[k])
        tri = hull.simplices
        ring = tri // n
        wall = ring.min(axis=1) != ring.max(axis=1)
        tri = tri[wall]
        s_v = slabs.stations[k + (tri // n)]
        phi_v = np.unwrap(phi[tri % n], axis=1)
        pts_all.append(np.einsum("bj,fjk->fbk", bary, slabs.vertices[k][tri] + slabs.centres[k]).reshape(-1, 3))
        s_all.append((s_v @ bary.T).reshape(-1))
        phi_all.append((phi_v @ bary.T).reshape(-1))
    points = np.concatenate(pts_all)
    _, _, dist = duct.project(points, np.concatenate(s_all), np.concatenate(phi_all), iterations=2)
    dist += slabs.margin_m
    return {
        "max_outside_m": float(max(dist.max(), 0.0)),
        "max_inside_m": float(max(-dist.min(), 0.0)),
        "max_abs_m": float(np.abs(dist).max()),
        "faces": int(sum(len(p) for p in pts_all) // len(bary)),
    }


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
    g.contype = 0
    g.conaffinity = 0
    _set_mass(g, mass)
    return g


def build_spec(cfg: Config, machine: Machine, assets: SceneAssets) -> mujoco.MjSpec:
    """The scene as an MjSpec; ``spec.compile()`` gives the model.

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

    # Mandrel: frame M at mid-length, a0 below the rotation axis at q1 = 0 (Table 1's
    # a0, a part mounted off-axis); the hinge about x sits on the axis, a0 along z_M.
    a0 = machine.joints[0].a_prev
    mandrel = world.add_body(name=MANDREL_BODY)
    mandrel.pos = [0.0, 0.0, h - a0]
    hinge = mandrel.add_joint(name=JOINT_NAMES[0])
    hinge.type = mujoco.mjtJoint.mjJNT_HINGE
    hinge.axis = [1.0, 0.0, 0.0]
    hinge.pos = [0.0, 0.0, a0]
    g = mandrel.add_geom(name="mandrel_visual")
    g.type = mujoco.mjtGeom.mjGEOM_MESH
    g.meshname = MANDREL_MESH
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
            fromto=[sign * 0.5 * L, 0.0, a0, sign * (x_stock - 0.15), 0.0, a0],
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

    _add_head(spec, w3, machine.tool, cfg.sim)
    _add_collision_slabs(spec, mandrel, assets.slabs, cfg.sim)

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

    key = spec.add_key(name="home")
    key.qpos = [0.0] * (len(JOINT_NAMES) + 1)
    key.ctrl = [0.0] * (len(JOINT_NAMES) + 1)
    return spec


def _contact_params(g: mujoco.MjsGeom, sim: SimConfig, margin: float) -> None:
    """Frictionless, stiff contact of the roller and the mandrel slabs.

    The roller turns freely on its axle, so the only force it takes from the
    part is the normal one (condim 1). solref's time constant and solimp's
    impedance set how far the roller sinks in at the set force. MuJoCo adds
    the two geoms' margins; the slabs carry all of it.
    """
    g.condim = 1
    g.solref = [sim.contact_timeconst_s, 1.0]
    g.solimp = [sim.contact_dmax, sim.contact_dmax, 0.001, 0.5, 2.0]
    g.margin = margin
    g.gap = 0.0


def _add_head(spec: mujoco.MjSpec, flange: mujoco.MjsBody, tool: Tool, sim: SimConfig) -> None:
    """The AFP head on the flange and its compaction unit: roller on a passive slide along z_T."""
    m_c = sim.compaction_mass_kg
    if m_c >= tool.mass:
        raise ConfigError(
            f"sim.compaction_mass_kg = {m_c:g} is out of range; "
            f"allowed: less than the head's mass (machine file tool.mass_kg = {tool.mass:g})"
        )
    head = flange.add_body(name="head")
    _place(head, tool.T_flange_tool)
    _geom(
        head,
        mujoco.mjtGeom.mjGEOM_CYLINDER,
        [0.045],
        _ORANGE,
        fromto=[0.0, 0.0, -tool.length, 0.0, 0.0, -0.16],
        mass=0.5 * (tool.mass - m_c),
    )
    _geom(
        head,
        mujoco.mjtGeom.mjGEOM_BOX,
        [0.07, 0.5 * tool.roller_width + 0.02, 0.05],
        _DARK,
        pos=[0.0, 0.0, -0.11],
        mass=0.5 * (tool.mass - m_c),
    )
    carrier = head.add_body(name=ROLLER_CARRIER_BODY)
    slide = carrier.add_joint(name=COMPACTION_JOINT)
    slide.type = mujoco.mjtJoint.mjJNT_SLIDE
    slide.axis = [0.0, 0.0, 1.0]
    slide.limited = mujoco.mjtLimited.mjLIMITED_TRUE
    slide.range = [-0.5 * sim.compaction_stroke_m, 0.5 * sim.compaction_stroke_m]
    slide.damping = [sim.compaction_damping_n_s_m, 0.0, 0.0]
    # the end stops are as stiff as the contact, so the extended slide holds the cylinder force
    slide.solref_limit = [sim.contact_timeconst_s, 1.0]
    slide.solimp_limit = [sim.contact_dmax, sim.contact_dmax, 0.001, 0.5, 2.0]
    r = tool.roller_radius
    roller = _geom(
        carrier,
        mujoco.mjtGeom.mjGEOM_CYLINDER,
        [r, 0.5 * tool.roller_width],
        (0.15, 0.15, 0.15, 1.0),
        pos=[0.0, 0.0, -r],
        quat=[math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0],
        name=ROLLER_GEOM,
        mass=m_c,
    )
    # the roller collides with the slabs (contype 1 meets their conaffinity 1), the slabs not with each other
    roller.contype = 1
    _contact_params(roller, sim, 0.0)
    tcp = carrier.add_site(name=TCP_SITE)
    tcp.pos = [0.0, 0.0, 0.0]
    tcp.size = [0.01, 0.0, 0.0]
    tcp.rgba = [1.0, 0.1, 0.1, 1.0]
    # what the simulation records: the nip in the mandrel frame and the nip's contact force
    for name, kind in (
        (TCP_POS_SENSOR, mujoco.mjtSensor.mjSENS_FRAMEPOS),
        (TCP_QUAT_SENSOR, mujoco.mjtSensor.mjSENS_FRAMEQUAT),
    ):
        sensor = spec.add_sensor(name=name, type=kind, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=TCP_SITE)
        sensor.reftype = mujoco.mjtObj.mjOBJ_XBODY
        sensor.refname = MANDREL_BODY
    contact = spec.add_sensor(
        name=NIP_CONTACT_SENSOR,
        type=mujoco.mjtSensor.mjSENS_CONTACT,
        objtype=mujoco.mjtObj.mjOBJ_GEOM,
        objname=ROLLER_GEOM,
    )
    contact.reftype = mujoco.mjtObj.mjOBJ_BODY
    contact.refname = MANDREL_BODY
    contact.intprm = [_CONTACT_FOUND | _CONTACT_FORCE, _CONTACT_NETFORCE, 1] + [0] * (len(contact.intprm) - 3)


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
        g.contype = 0
        g.conaffinity = 1
        g.density = 0.0
        _contact_params(g, sim, slabs.margin_m)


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
        elif elem.tag == "mesh" and name.startswith(SLAB_PREFIX):
            # float32-exact offsets: 9 significant digits read back to the same float
            elem.set("vertex", " ".join(f"{v:.9g}" for v in np.asarray(spec.mesh(name).uservert, dtype=np.float32)))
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
