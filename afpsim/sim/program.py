"""The head program: approach, settle, course and retract as one joint reference, and its feedforward.

The reference is sampled every MuJoCo step; the feedforward is MuJoCo's discrete-time
inverse dynamics of that reference plus the compaction cylinder's force.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from afpsim.config import Config
from afpsim.contracts import (
    MANDREL_BODY,
    ROLLER_CARRIER_BODY,
    TCP_SITE,
)
from afpsim.errors import InfeasiblePathError
from afpsim.machine import Machine
from afpsim.planning.transit import reachable_standoff, standoff_direction
from afpsim.sim.plan_file import JointTrajectory

FloatArray = NDArray[np.float64]

PHASES = ("approach", "settle", "course", "retract")
"""Phase names; ``SimResult.phase`` holds their index."""
COURSE = PHASES.index("course")


@dataclass(frozen=True)
class Program:
    """The reference motion at every control step, on the plan's clock.

    Attributes:
        t: Control step times [s], ``(K,)``; 0 where the course starts.
        phase: Index into :data:`PHASES` of every step, ``(K,)``.
        q: Reference joint vectors [rad or m], ``(K, 7)``.
        standoff: Planned distance of the nominal nip from the part along
            -z_T (approach and retract) [m], ``(K,)``.
        timestep: Control step = physics step [s].
        standoffs: Stand-off of the approach and of the retract [m]
            (``sim.approach_m`` unless a joint range shortened it).
    """

    t: FloatArray
    phase: NDArray[np.int8]
    q: FloatArray
    standoff: FloatArray
    timestep: float
    standoffs: tuple[float, float]

    @property
    def n_steps(self) -> int:
        return int(self.t.shape[0])


def _min_jerk(u: FloatArray) -> FloatArray:
    u = np.clip(u, 0.0, 1.0)
    out: FloatArray = u**3 * (10.0 - 15.0 * u + 6.0 * u * u)
    return out


def build_program(trajectory: JointTrajectory, machine: Machine, cfg: Config, timestep: float) -> Program:
    """Approach, settle, course and retract as one reference sampled every ``timestep``.

    A plan that starts or ends with a linear axis near its limit cannot back
    off the full ``sim.approach_m`` there; that move's stand-off is shortened
    to what the range allows (``Program.standoffs``).

    Raises:
        InfeasiblePathError: if the roller cannot even be lifted clear of the
            part (half the compaction stroke and 1 mm) at the start or the end.
    """
    sim = cfg.sim
    q_first = trajectory.sample(np.array([0.0]))[0][0]
    q_last = trajectory.sample(np.array([trajectory.duration]))[0][0]
    n_app = round(sim.approach_time_s / timestep)
    n_set = round(sim.settle_time_s / timestep)
    n_course = int(math.floor(trajectory.duration / timestep + 1e-9)) + 1
    n_ret = n_app
    t_start = -(n_app + n_set) * timestep
    k = np.arange(n_app + n_set + n_course + n_ret)
    t = np.asarray(t_start + k * timestep, dtype=np.float64)
    phase = np.full(k.size, COURSE, dtype=np.int8)
    phase[:n_app] = 0
    phase[n_app : n_app + n_set] = 1
    phase[n_app + n_set + n_course :] = 3
    course = slice(n_app + n_set, n_app + n_set + n_course)

    clear = min(sim.approach_m, 0.5 * sim.compaction_stroke_m + 1e-3)
    standoffs = []
    for name, q_end in (("approach", q_first), ("retract", q_last)):
        d = reachable_standoff(machine, q_end, sim.approach_m)
        if d < clear:
            raise InfeasiblePathError(
                f"the {name} move cannot lift the roller clear of the part ({clear * 1e3:.1f} mm along the tool "
                f"axis): a linear axis is at its limit at the {'first' if name == 'approach' else 'last'} pose"
            )
        standoffs.append(d)
    q = np.empty((k.size, 7))
    q[course] = trajectory.sample(t[course])[0]
    standoff = np.zeros(k.size)
    if n_app:
        standoff[:n_app] = standoffs[0] * (1.0 - _min_jerk(np.arange(n_app) / n_app))
        standoff[course.stop :] = standoffs[1] * _min_jerk(np.arange(1, n_ret + 1) / n_ret)
    before = slice(0, course.start)
    q[before] = q_first + standoff[before, None] * standoff_direction(machine, q_first)[None, :]
    after = slice(course.stop, k.size)
    q[after] = q_last + standoff[after, None] * standoff_direction(machine, q_last)[None, :]
    return Program(t, phase, q, standoff, timestep, (standoffs[0], standoffs[1]))


def feedforward(
    model: mujoco.MjModel, program: Program, force_n: float, stroke_m: float
) -> tuple[FloatArray, FloatArray]:
    """Joint-force feedforward ``(K, nv)`` and cylinder command ``(K,)`` for a program.

    Discrete-time inverse dynamics of the reference: with velocities and
    accelerations taken as the finite differences that the semi-implicit
    integrator reproduces exactly, ``mj_inverse`` (``mjENBL_INVDISCRETE``)
    gives the force that makes one step land on the next reference sample.
    Constraints are off; the planned contact (the set force along the
    surface normal at the nip, where the plan has the roller on the part) is
    added through the roller and mandrel Jacobians. The servos' own force on
    the reference, ``-kv qd``, is given back, so PD acts on errors only.
    """
    flags = (model.opt.disableflags, model.opt.enableflags)
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    model.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_INVDISCRETE)
    try:
        return _feedforward(model, program, force_n, stroke_m)
    finally:
        model.opt.disableflags, model.opt.enableflags = flags


def _differences(x: FloatArray, h: float) -> tuple[FloatArray, FloatArray]:
    """Velocities (backward) and accelerations (forward of those) that semi-implicit Euler reproduces exactly."""
    v = np.zeros_like(x)
    v[1:] = np.diff(x, axis=0) / h
    a = np.zeros_like(x)
    a[:-1] = np.diff(v, axis=0) / h
    return v, a


def _feedforward(m: mujoco.MjModel, program: Program, force_n: float, stroke_m: float) -> tuple[FloatArray, FloatArray]:
    d = mujoco.MjData(m)
    n = program.n_steps
    in_contact = program.standoff < 0.5 * stroke_m
    qpos = np.column_stack([program.q, np.minimum(program.standoff, 0.5 * stroke_m)])
    qvel, qacc = _differences(qpos, program.timestep)
    kv = -m.actuator_biasprm[:7, 2]
    carrier = m.body(ROLLER_CARRIER_BODY).id
    mandrel = m.body(MANDREL_BODY).id
    site = m.site(TCP_SITE).id
    tau = np.zeros((n, m.nv))
    no_torque = np.zeros(3)
    for k in range(n):
        d.qpos[:] = qpos[k]
        d.qvel[:] = qvel[k]
        d.qacc[:] = qacc[k]
        mujoco.mj_inverse(m, d)
        tau[k] = d.qfrc_inverse
        if in_contact[k]:
            # the part pushes the roller out along the normal, -z_T, and the roller pushes the part back
            push = -force_n * d.site_xmat[site][2::3]
            contact = np.zeros(m.nv)
            mujoco.mj_applyFT(m, d, push, no_torque, d.site_xpos[site], carrier, contact)
            mujoco.mj_applyFT(m, d, -push, no_torque, d.site_xpos[site], mandrel, contact)
            tau[k] -= contact
    qfrc = np.zeros_like(tau)
    qfrc[:, :7] = tau[:, :7] + kv * qvel[:, :7]
    cylinder = np.where(in_contact, tau[:, 7], force_n)
    return qfrc, cylinder
