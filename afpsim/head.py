"""The AFP head in the MJCF: its envelope geoms, the compaction unit on its slide, the nip's sensors.

The head body sits at the tool frame T with the compaction slide at
mid-stroke; its geoms are the envelope boxes of the machine file's ``[head]``
section (colliding with the part, the frame and the floor); the roller rides
on the passive slide ``compaction`` along z_T, pushed by the cylinder.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from afpsim.cell import Head, nose_rotation
from afpsim.config import SimConfig
from afpsim.contracts import (
    COMPACTION_JOINT,
    HEAD_BODY_GEOM,
    MANDREL_BODY,
    NIP_CONTACT_SENSOR,
    NOSE_GEOM,
    ROLLER_CARRIER_BODY,
    ROLLER_GEOM,
    ROLLER_VISUAL_GEOM,
    TCP_POS_SENSOR,
    TCP_QUAT_SENSOR,
    TCP_SITE,
)
from afpsim.errors import ConfigError
from afpsim.kinematics import matrix_to_quat_wxyz
from afpsim.machine import Tool
from afpsim.mjcf import DARK, ORANGE, ROBOT_CONTYPE, collide, geom, place

_CONTACT_FOUND, _CONTACT_FORCE, _CONTACT_NETFORCE = 1, 2, 3
"""Contact sensor: data bits 'found' and 'force', reduction 'netforce' (MJCF ``data``/``reduce``)."""


def contact_params(g: mujoco.MjsGeom, sim: SimConfig, margin: float) -> None:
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


def add_head(spec: mujoco.MjSpec, flange: mujoco.MjsBody, tool: Tool, envelope: Head, sim: SimConfig) -> None:
    """The AFP head on the flange and its compaction unit: roller on a passive slide along z_T."""
    m_c = sim.compaction_mass_kg
    if m_c >= tool.mass:
        raise ConfigError(
            f"sim.compaction_mass_kg = {m_c:g} is out of range; "
            f"allowed: less than the head's mass (machine file tool.mass_kg = {tool.mass:g})"
        )
    head = flange.add_body(name="head")
    place(head, tool.T_flange_tool)
    for name, lo, hi, R, share, rgba in (
        (NOSE_GEOM, envelope.nose_lo, envelope.nose_hi, nose_rotation(envelope.nose_pitch), 0.2, DARK),
        (HEAD_BODY_GEOM, envelope.body_lo, envelope.body_hi, np.eye(3), 0.8, ORANGE),
    ):
        lo_a, hi_a = np.asarray(lo), np.asarray(hi)
        g = geom(
            head,
            mujoco.mjtGeom.mjGEOM_BOX,
            [float(v) for v in 0.5 * (hi_a - lo_a)],
            rgba,
            pos=[float(v) for v in R @ (0.5 * (hi_a + lo_a))],
            quat=[float(v) for v in matrix_to_quat_wxyz(R)],
            mass=share * (tool.mass - m_c),
            name=name,
        )
        collide(g, ROBOT_CONTYPE, 0)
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
    r, half_width = tool.roller_radius, 0.5 * tool.roller_width
    axle_y = [math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0]  # geom z along the roller axis y_T
    # What the part feels is a crowned roller: an ellipsoid of the roller's radius and width
    # (hidden, group 3, like the slabs). A real compaction roller is conformable, so its pressure
    # centre stays at the nip across its width; a rigid flat cylinder instead bridges every stretch
    # that is concave along y_T on its two rims (the S-bend, hoops near the engine face: 0.25 mm
    # sag over the 51 mm roller) and its rims catch the slab edges with near-lateral normals, a
    # moment and a side force that no feedforward can plan (0.10-0.13 mm in-plane on those hoops).
    roller = geom(
        carrier,
        mujoco.mjtGeom.mjGEOM_ELLIPSOID,
        [r, r, half_width],
        (0.15, 0.15, 0.15, 1.0),
        pos=[0.0, 0.0, -r],
        quat=axle_y,
        name=ROLLER_GEOM,
        mass=m_c,
    )
    roller.group = 3
    # what is drawn: the flat roller, touching nothing
    geom(carrier, mujoco.mjtGeom.mjGEOM_CYLINDER, [r, half_width], (0.15, 0.15, 0.15, 1.0), pos=[0.0, 0.0, -r],
         quat=axle_y, name=ROLLER_VISUAL_GEOM)  # fmt: skip
    # the roller collides with the slabs (contype 1 meets their conaffinity 1), the slabs not with each other
    roller.contype = 1
    contact_params(roller, sim, 0.0)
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
