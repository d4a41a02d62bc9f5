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
from typing import Any, Protocol

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

from afpsim.config import Config
from afpsim.contracts import (
    COMPACTION_JOINT,
    JOINT_NAMES,
    MANDREL_BODY,
    NIP_CONTACT_SENSOR,
    ROLLER_CARRIER_BODY,
    SIMULATED_PATH_HEADER,
    TCP_POS_SENSOR,
    TCP_QUAT_SENSOR,
    TCP_SITE,
    TRAJECTORY_HEADER,
)
from afpsim.errors import ConfigError, InfeasiblePathError
from afpsim.files import read_text_file, write_csv
from afpsim.intervals import true_runs
from afpsim.kinematics import T_mandrel_tcp, quat_wxyz_to_matrix, rotation_angle
from afpsim.machine import Machine
from afpsim.mandrel import SDuct
from afpsim.sim.contacts import ContactLog

FloatArray = NDArray[np.float64]

PHASES = ("approach", "settle", "course", "retract")
"""Phase names; ``SimResult.phase`` holds their index."""
COURSE = PHASES.index("course")
FORCE_BAND = 0.10
"""Compaction force tolerance, a fraction of the set point (the issue's +-10 %)."""
LIFTOFF_FRACTION = 0.01
"""A contact force below this share of the set point counts as lift-off."""
MAX_PLAN_FILE_BYTES = 256_000_000
"""Largest plan file read [bytes]: about 2 million rows, over half an hour of lay-up at 1 kHz."""


class JointTrajectory(Protocol):
    """A time-parameterised joint plan (:class:`afpsim.planning.timing.Trajectory` or :class:`PlanFile`)."""

    @property
    def duration(self) -> float: ...

    @property
    def t_waypoints(self) -> FloatArray: ...

    def sample(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]: ...


# ------------------------------------------------------------------ plan files
@dataclass(frozen=True)
class PlanFile:
    """A ``joint_trajectory.csv`` read back: joint samples interpolated by a cubic spline in time.

    Attributes:
        t: Sample times, from 0 [s], ``(n,)``; they are also the waypoints
            (the recording's ``waypoint`` timeline counts rows).
        q: Joint vectors at the samples [rad or m], ``(n, 7)``.
        source: The file it was read from.
    """

    t: FloatArray
    q: FloatArray
    source: str = ""
    _spline: CubicSpline = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_spline", CubicSpline(self.t, self.q, axis=0, bc_type="not-a-knot"))

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    @property
    def t_waypoints(self) -> FloatArray:
        return self.t

    def sample(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Joint positions, velocities and accelerations at times t, each ``(K, 7)``."""
        tt = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        return self._spline(tt), self._spline(tt, 1), self._spline(tt, 2)


def read_plan_file(path: str | Path, machine: Machine) -> PlanFile:
    """Read a ``joint_trajectory.csv`` (header ``t,mandrel,x,...,wrist3``) and check it against the machine.

    The course is checked separately (:func:`afpsim.sim.verify.verify_trajectory`).

    Raises:
        ConfigError: one line naming the file and what is wrong with it (header,
            row, column, value and the allowed range): unreadable or not UTF-8,
            larger than :data:`MAX_PLAN_FILE_BYTES`, wrong columns, a
            non-number (:class:`afpsim.errors.PlanFileError` for the rest:
            a non-finite value, fewer than 4 rows, time not strictly
            increasing, a joint outside its range, a velocity or acceleration
            over the machine's limits).
    """
    from afpsim.sim.verify import check_trajectory_values

    p = Path(path)
    where = f"plan file {p}"
    lines = read_text_file(p, "plan file", MAX_PLAN_FILE_BYTES).splitlines()
    expected = ",".join(TRAJECTORY_HEADER)
    header = lines[0].strip() if lines else ""
    if header != expected:
        raise ConfigError(f"{where}: header {header[:80]!r} is not allowed; allowed: {expected!r}")
    body = lines[1:]
    while body and not body[-1].strip():
        body.pop()
    rows: list[list[float]] = []
    for i, line in enumerate(body, start=2):
        cells = line.split(",")
        if not line.strip():
            raise ConfigError(f"{where}: line {i} is empty; allowed: one row per line")
        if len(cells) != len(TRAJECTORY_HEADER):
            raise ConfigError(f"{where}: line {i} has {len(cells)} columns; allowed: {len(TRAJECTORY_HEADER)}")
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            raise ConfigError(f"{where}: line {i} is not all numbers ({line[:80]!r})") from None
    data = np.array(rows).reshape(-1, len(TRAJECTORY_HEADER))
    check_trajectory_values(data[:, 0], data[:, 1:], machine, source=str(p))
    return PlanFile(data[:, 0] - data[0, 0], data[:, 1:], str(p))


# --------------------------------------------------------------- the program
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


def standoff_direction(machine: Machine, q: FloatArray) -> FloatArray:
    """Change of the linear axes (x, y, z) per metre of stand-off along -z_T at joint vector q, ``(7,)``.

    The three linear axes translate the wrist without turning it, so backing
    the head off along its tool axis is a fixed linear map of x, y, z.
    """
    T = T_mandrel_tcp(machine, np.vstack([q, q + np.eye(7)[1:4]]))
    A = (T[1:, :3, 3] - T[0, :3, 3]).T  # columns: TCP motion per unit of x, y, z (exact: prismatic)
    out = np.zeros(7)
    out[1:4] = np.linalg.solve(A, -T[0, :3, 2])
    return out


def reachable_standoff(machine: Machine, q: FloatArray, wanted: float) -> float:
    """The largest stand-off up to ``wanted`` [m] that backs off from joint vector q inside every range."""
    u = standoff_direction(machine, q)
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(u > 0.0, (machine.upper - q) / u, np.where(u < 0.0, (machine.lower - q) / u, np.inf))
    return float(min(wanted, np.min(room)))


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


# --------------------------------------------------------------- feedforward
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
    expected = (*JOINT_NAMES, COMPACTION_JOINT)
    if tuple(model.joint(i).name for i in range(min(model.njnt, 8))) != expected:
        raise ConfigError(
            f"the model's joints must begin {', '.join(expected)}; allowed: an afpsim scene (afpsim.scene.build_model)"
        )
    duct = duct or SDuct.from_config(cfg.mandrel)
    h = float(model.opt.timestep)
    force_set = cfg.process.compaction_force_n
    stroke = float(model.jnt_range[7, 1] - model.jnt_range[7, 0])
    wall0 = time.perf_counter()
    program = build_program(trajectory, machine, cfg, h)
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
