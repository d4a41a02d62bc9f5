"""MjSpec helpers for the scene: placing frames, boxes and geoms, and full-precision MJCF text."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
from numpy.typing import NDArray

from afpsim.contracts import SLAB_PREFIX
from afpsim.kinematics import matrix_to_quat_wxyz

FloatArray = NDArray[np.float64]

ROBOT_CONTYPE = 2
"""contype of every robot geom that can meet the part or the frame (the roller has 1)."""
FRAME_CONAFFINITY = 2
"""conaffinity of the floor, the stocks, the gantry frame and the axles: they meet robot geoms."""
PART_CONAFFINITY = 1 | 2
"""conaffinity of the mandrel slabs: the roller (1) and every other robot geom (2). Robot geoms have
conaffinity 0, so they never collide with each other (the housings overlap at the joints by design)."""


def collide(g: mujoco.MjsGeom, contype: int, conaffinity: int) -> None:
    """Set a geom's collision bits (MuJoCo: a pair collides when contype_a & conaffinity_b or the reverse)."""
    g.contype = contype
    g.conaffinity = conaffinity


STEEL = (0.62, 0.64, 0.68, 1.0)
ORANGE = (0.95, 0.55, 0.10, 1.0)
DARK = (0.20, 0.22, 0.25, 1.0)
MANDREL = (0.55, 0.70, 0.85, 1.0)


def quat(R: FloatArray) -> list[float]:
    return [float(v) for v in matrix_to_quat_wxyz(R)]


def place(frame: mujoco.MjsBody | mujoco.MjsGeom | mujoco.MjsSite, T: FloatArray) -> None:
    frame.pos = [float(v) for v in T[:3, 3]]
    frame.quat = quat(T[:3, :3])


def world_box(
    body: mujoco.MjsBody,
    T_world_body: FloatArray,
    centre_world: tuple[float, float, float],
    half_world: tuple[float, float, float],
    rgba: tuple[float, ...],
    mass: float = 0.0,
    name: str = "",
) -> mujoco.MjsGeom:
    """A world-axis-aligned visual box given at the home pose, attached to ``body``."""
    R = T_world_body[:3, :3]
    g = body.add_geom(name=name) if name else body.add_geom()
    g.type = mujoco.mjtGeom.mjGEOM_BOX
    g.size = [float(v) for v in half_world]
    g.pos = [float(v) for v in R.T @ (np.asarray(centre_world) - T_world_body[:3, 3])]
    g.quat = quat(R.T)
    g.rgba = list(rgba)
    g.contype = 0
    g.conaffinity = 0
    set_mass(g, mass)
    return g


def set_mass(g: mujoco.MjsGeom, mass: float) -> None:
    if mass > 0.0:
        g.mass = mass
    else:
        g.density = 0.0


def geom(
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
    set_mass(g, mass)
    return g


def fmt(values: object) -> str:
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
            elem.set("pos", fmt(body.pos))
            elem.set("quat", fmt(body.quat))
        elif elem.tag == "mesh" and name.startswith(SLAB_PREFIX):
            # float32-exact offsets: 9 significant digits read back to the same float
            elem.set("vertex", " ".join(f"{v:.9g}" for v in np.asarray(spec.mesh(name).uservert, dtype=np.float32)))
        elif elem.tag == "site":
            site = spec.site(name)
            elem.set("pos", fmt(site.pos))
            elem.set("quat", fmt(site.quat))
        elif elem.tag == "joint" and "range" in elem.attrib:
            elem.set("range", fmt(spec.joint(name).range))
        elif elem.tag == "general" and "ctrlrange" in elem.attrib:
            elem.set("ctrlrange", fmt(spec.actuator(name).ctrlrange))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"
