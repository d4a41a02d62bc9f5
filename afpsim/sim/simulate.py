"""The placement simulation: the cell in MuJoCo follows a joint plan and presses the roller on the part.

The motion is one program on the plan's clock (t = 0 where the course starts):

1. approach: from ``sim.approach_m`` back along the first pose's tool axis
   onto the surface (minimum-jerk, ``sim.approach_time_s``), t < 0;
2. settle: hold the first pose in contact for ``sim.settle_time_s``;
3. course: the joint plan, 0 <= t <= duration;
4. retract: back off the last pose along its tool axis.

Servos: each of the seven joints has MuJoCo's position servo of the machine
file (PD, gains kp and kv) tracking the reference, plus a torque feedforward
from discrete-time inverse dynamics (``mj_inverse`` with
``mjENBL_INVDISCRETE``, so the implicit integrator's damping is included) of
the reference motion with the planned compaction force. On the reference the
PD terms cancel, so a perfect model would follow it exactly; the simulation
shows what the contact, the faceted collision surface and the compaction
unit's dynamics leave. The compaction slide is passive: a cylinder pushes it
towards the part with the set force (corrected for the carrier's weight and
inertia from the plan, as a proportional pressure valve would), the slide
takes up what the arm and the part do not match, and the contact force is
measured by MuJoCo.

Everything recorded is read from MuJoCo at every control step (one physics
step): the TCP pose relative to the mandrel body (sensors ``tcp_pos`` and
``tcp_quat``), the roller-mandrel contact force (sensor ``nip_contact``),
joint positions and tracking errors.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from afpsim.config import Config
from afpsim.contracts import (
    COMPACTION_JOINT,
    JOINT_NAMES,
    NIP_CONTACT_SENSOR,
    SIMULATED_PATH_HEADER,
    TCP_POS_SENSOR,
    TCP_QUAT_SENSOR,
)
from afpsim.errors import ConfigError
from afpsim.files import write_csv
from afpsim.intervals import true_runs
from afpsim.kinematics import T_mandrel_tcp, quat_wxyz_to_matrix, rotation_angle
from afpsim.machine import Machine
from afpsim.mandrel import SDuct
from afpsim.sim.contacts import ContactLog
from afpsim.sim.plan_file import JointTrajectory
from afpsim.sim.program import COURSE, Program, build_program, feedforward

FloatArray = NDArray[np.float64]

FORCE_BAND = 0.10
"""Compaction force tolerance, a fraction of the set point (the issue's +-10 %)."""
LIFTOFF_FRACTION = 0.01
"""A contact force below this share of the set point counts as lift-off."""


# ------------------------------------------------------------------ plan files


# --------------------------------------------------------------- the program


# --------------------------------------------------------------- feedforward


# ---------------------------------------------------------------- simulation
@dataclass(frozen=True)
class SimResult:
    """What the simulation measured at every control step, on the plan's clock.

    Attributes:
        t: Step times [s], ``(K,)``.
        phase: Index into :data:`PHASES`, ``(K,)``.
        q_ref: Reference joints, ``(K, 7)``.
        q: Measured joints (MuJoCo qpos[:7]), ``(K, 7)``.
        slide: Compaction slide position, + towards the part [m], ``(K,)``.
        p_mandrel_tcp: Simulated TCP (nip) position in M [m], ``(K, 3)``.
        quat_mandrel_tcp: Simulated tool orientation in M (w, x, y, z), ``(K, 4)``.
        p_desired: Desired TCP position in M (FK of q_ref) [m], ``(K, 3)``.
        R_desired: Desired tool orientation in M, ``(K, 3, 3)``.
        force: Roller-mandrel contact force magnitude [N], ``(K,)``.
        in_contact: MuJoCo found a roller-mandrel contact, ``(K,)``.
        in_plane_error: Tangential distance of the simulated from the desired
            nip, in the plane normal to the desired tool axis [m], ``(K,)``.
        normal_offset: Signed distance of the simulated nip from the analytic
            surface, + outside (gap), - inside (penetration) [m], ``(K,)``.
        tool_axis_error: Angle between simulated and desired z_T [rad], ``(K,)``.
        orientation_error: Angle of the whole relative rotation [rad], ``(K,)``.
        force_set_n: The compaction set point [N].
        standoffs: Stand-off of the approach and the retract [m].
        warnings: MuJoCo warning counts by name (nonzero only).
        wall_time_s: Wall time of feedforward plus stepping [s].
        unplanned_contacts: Every contact other than roller-mandrel, by pair
            ``"body/geom - body/geom"``: ``steps``, ``first_t_s``, ``last_t_s``,
            ``min_dist_mm`` (see :func:`unplanned_contacts`).
    """

    t: FloatArray
    phase: NDArray[np.int8]
    q_ref: FloatArray
    q: FloatArray
    slide: FloatArray
    p_mandrel_tcp: FloatArray
    quat_mandrel_tcp: FloatArray
    p_desired: FloatArray
    R_desired: FloatArray
    force: FloatArray
    in_contact: NDArray[np.bool_]
    in_plane_error: FloatArray
    normal_offset: FloatArray
    tool_axis_error: FloatArray
    orientation_error: FloatArray
    force_set_n: float
    standoffs: tuple[float, float]
    warnings: dict[str, int]
    wall_time_s: float
    unplanned_contacts: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def course(self) -> NDArray[np.bool_]:
        """Mask of the course phase, ``(K,)``."""
        out: NDArray[np.bool_] = self.phase == COURSE
        return out

    @property
    def sim_time_s(self) -> float:
        """Simulated time, steps times the step [s]."""
        return float(self.t.size * (self.t[1] - self.t[0]))


class SurfaceLocator:
    """Signed distance of points from the analytic surface (grid guess, then Newton)."""

    def __init__(self, duct: SDuct, n_s: int = 400, n_phi: int = 720) -> None:
        self.duct = duct
        s = np.linspace(0.0, duct.length_m, n_s)
        phi = np.linspace(-math.pi, math.pi, n_phi, endpoint=False)
        self._s, self._phi = (a.reshape(-1) for a in np.meshgrid(s, phi, indexing="ij"))
        self._tree = cKDTree(duct.point(self._s, self._phi))

    def signed_distance(self, p_mandrel: FloatArray) -> FloatArray:
        """Distance along the outward normal [m], ``(n,)`` for points ``(n, 3)`` in M."""
        _, i = self._tree.query(p_mandrel)
        _, _, dist = self.duct.project(p_mandrel, self._s[i], self._phi[i], iterations=12)
        return dist


def _warning_counts(data: mujoco.MjData) -> dict[str, int]:
    out = {}
    for w in mujoco.mjtWarning.__members__.values():
        if w.value < len(data.warning) and data.warning[w.value].number:
            out[w.name] = int(data.warning[w.value].number)
    return out


def _check_model(model: mujoco.MjModel) -> None:
    expected = (*JOINT_NAMES, COMPACTION_JOINT)
    if tuple(model.joint(i).name for i in range(min(model.njnt, 8))) != expected:
        raise ConfigError(
            f"the model's joints must begin {', '.join(expected)}; allowed: an afpsim scene (afpsim.scene.build_model)"
        )


def simulate(
    model: mujoco.MjModel,
    machine: Machine,
    trajectory: JointTrajectory,
    cfg: Config,
    *,
    duct: SDuct | None = None,
    progress: Callable[[float], None] | None = None,
) -> SimResult:
    """Run the placement of one course in MuJoCo, headless.

    Args:
        model: The compiled scene (:func:`afpsim.scene.build_model`) of ``cfg``.
        machine: The cell the plan was made for.
        trajectory: The joint plan (0 <= t <= duration).
        cfg: Configuration (``sim``, ``process.compaction_force_n``).
        duct: The analytic mandrel for the normal offset (default: from ``cfg``).
        progress: Called with the finished share (0..1) now and then.

    Raises:
        ConfigError: if the model is not an afpsim scene.
        InfeasiblePathError: if the roller cannot be lifted clear of the part
            at the start or the end of the plan (a linear axis at its limit).
    """
    _check_model(model)
    wall0 = time.perf_counter()
    program = build_program(trajectory, machine, cfg, float(model.opt.timestep))
    return simulate_program(model, machine, program, cfg, duct=duct, progress=progress, wall0=wall0)


def simulate_program(
    model: mujoco.MjModel,
    machine: Machine,
    program: Program,
    cfg: Config,
    *,
    duct: SDuct | None = None,
    progress: Callable[[float], None] | None = None,
    wall0: float | None = None,
) -> SimResult:
    """Run a reference :class:`Program` (one course, or a whole part) in MuJoCo, headless.

    The roller is taken to be in contact wherever the program's stand-off is
    under half the compaction stroke. Arguments as :func:`simulate`;
    ``wall0`` is when the wall clock of the real-time factor started.
    """
    _check_model(model)
    duct = duct or SDuct.from_config(cfg.mandrel)
    force_set = cfg.process.compaction_force_n
    stroke = float(model.jnt_range[7, 1] - model.jnt_range[7, 0])
    wall0 = time.perf_counter() if wall0 is None else wall0
    qfrc, cylinder = feedforward(model, program, force_set, stroke)

    data = mujoco.MjData(model)
    data.qpos[:7] = program.q[0]
    data.qpos[7] = min(program.standoff[0], 0.5 * stroke)
    mujoco.mj_forward(model, data)
    n = program.n_steps
    q_meas = np.empty((n, 8))
    sensors = np.empty((n, model.nsensordata))
    ctrl = np.zeros((n, model.nu))
    ctrl[:, :7] = program.q
    ctrl[:, 7] = cylinder
    chunk = max(1, n // 50)
    contacts = ContactLog(model)
    for k in range(n):
        q_meas[k] = data.qpos
        data.ctrl[:] = ctrl[k]
        data.qfrc_applied[:] = qfrc[k]
        mujoco.mj_step(model, data)
        # after mj_step the sensors hold the values at the step's start, t_k
        sensors[k] = data.sensordata
        if data.ncon:
            contacts.record(model, data, float(program.t[k]))
        if progress is not None and k % chunk == 0:
            progress(k / n)
    wall = time.perf_counter() - wall0
    if progress is not None:
        progress(1.0)

    adr = {model.sensor(i).name: int(model.sensor_adr[i]) for i in range(model.nsensor)}
    p_sim = sensors[:, adr[TCP_POS_SENSOR] : adr[TCP_POS_SENSOR] + 3]
    quat_sim = sensors[:, adr[TCP_QUAT_SENSOR] : adr[TCP_QUAT_SENSOR] + 4]
    found = sensors[:, adr[NIP_CONTACT_SENSOR]] > 0.0
    force = np.linalg.norm(sensors[:, adr[NIP_CONTACT_SENSOR] + 1 : adr[NIP_CONTACT_SENSOR] + 4], axis=1)
    T_des = T_mandrel_tcp(machine, program.q)
    p_des, R_des = T_des[:, :3, 3], T_des[:, :3, :3]
    R_sim = quat_wxyz_to_matrix(quat_sim)
    err = p_sim - p_des
    z_des = R_des[:, :, 2]
    err_t = err - np.einsum("ij,ij->i", err, z_des)[:, None] * z_des
    z_sim = R_sim[:, :, 2]
    axis_err = np.arctan2(np.linalg.norm(np.cross(z_sim, z_des), axis=1), np.einsum("ij,ij->i", z_sim, z_des))
    offset = SurfaceLocator(duct).signed_distance(p_sim)
    return SimResult(
        t=program.t,
        phase=program.phase,
        q_ref=program.q,
        q=q_meas[:, :7],
        slide=q_meas[:, 7],
        p_mandrel_tcp=p_sim,
        quat_mandrel_tcp=quat_sim,
        p_desired=p_des,
        R_desired=R_des,
        force=np.where(found, force, 0.0),
        in_contact=found,
        in_plane_error=np.linalg.norm(err_t, axis=1),
        normal_offset=offset,
        tool_axis_error=axis_err,
        orientation_error=rotation_angle(R_sim, R_des),
        force_set_n=force_set,
        standoffs=program.standoffs,
        warnings=_warning_counts(data),
        wall_time_s=wall,
        unplanned_contacts=contacts.pairs,
    )


# ------------------------------------------------------------------- metrics
def _intervals(mask: NDArray[np.bool_], t: FloatArray) -> list[tuple[float, float]]:
    return [(float(t[a]), float(t[b])) for a, b in true_runs(mask)]


def sim_metrics(result: SimResult) -> dict[str, Any]:
    """Headline numbers of a simulation over the course phase, for ``report.json``.

    Errors in mm and deg as the keys say; joint tracking errors in rad or m.
    Force statistics are over the steps in contact; a step whose contact
    force is below :data:`LIFTOFF_FRACTION` of the set point is lifted off.
    The real-time factor is simulated time over the wall time of the
    feedforward and the stepping (the measurement's post-processing is not
    counted).
    """
    c = result.course
    f = result.force[c]
    t = result.t[c]
    contact = result.in_contact[c] & (f >= LIFTOFF_FRACTION * result.force_set_n)
    f_on = f[contact] if contact.any() else np.zeros(1)
    within = np.abs(f - result.force_set_n) <= FORCE_BAND * result.force_set_n
    e_in = result.in_plane_error[c] * 1e3
    off = result.normal_offset[c] * 1e3
    joint_err = np.abs(result.q_ref - result.q)
    return {
        "max_in_plane_err_mm": float(e_in.max()),
        "rms_in_plane_err_mm": float(np.sqrt(np.mean(e_in**2))),
        "max_normal_offset_mm": float(np.abs(off).max()),
        "normal_offset_mm": {"min": float(off.min()), "mean": float(off.mean()), "max": float(off.max())},
        "max_tool_axis_err_deg": float(np.degrees(result.tool_axis_error[c].max())),
        "max_orientation_err_deg": float(np.degrees(result.orientation_error[c].max())),
        "force_set_n": result.force_set_n,
        "force_n": {
            "mean": float(f_on.mean()),
            "min": float(f_on.min()),
            "max": float(f_on.max()),
            "std": float(f_on.std()),
        },
        "force_within_band_share": float(within.mean()),
        "force_band": FORCE_BAND,
        "liftoff_intervals_s": [list(iv) for iv in _intervals(~contact, t)],
        "max_joint_tracking_err": dict(zip(JOINT_NAMES, map(float, joint_err[c].max(axis=0)), strict=True)),
        "max_joint_tracking_err_all_phases": dict(zip(JOINT_NAMES, map(float, joint_err.max(axis=0)), strict=True)),
        "slide_mm": {"min": float(result.slide[c].min() * 1e3), "max": float(result.slide[c].max() * 1e3)},
        "peak_force_all_phases_n": float(result.force.max()),
        "approach_standoff_mm": result.standoffs[0] * 1e3,
        "retract_standoff_mm": result.standoffs[1] * 1e3,
        "mujoco_warnings": result.warnings,
        "control_steps": int(result.t.size),
        "sim_time_s": result.sim_time_s,
        "wall_time_s": result.wall_time_s,
        "real_time_factor": result.sim_time_s / max(result.wall_time_s, 1e-9),
        "course_start_s": float(t[0]),
        "course_end_s": float(t[-1]),
        "unplanned_contacts": {
            "count": int(sum(int(v["steps"]) for v in result.unplanned_contacts.values())),
            "pairs": result.unplanned_contacts,
        },
    }


def write_simulated_path_csv(path: str | Path, result: SimResult) -> None:
    """``simulated_path.csv``: header ``t,x,y,z,qw,qx,qy,qz,force``, every control step, plan clock."""
    q = result.quat_mandrel_tcp * np.where(result.quat_mandrel_tcp[:, :1] < 0.0, -1.0, 1.0)
    write_csv(path, SIMULATED_PATH_HEADER, np.column_stack([result.t, result.p_mandrel_tcp, q, result.force]))
