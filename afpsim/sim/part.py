"""MuJoCo simulation of a whole part program, measured course by course.

The part program drives the same servos, feedforward and compaction unit as
one course (:func:`afpsim.sim.simulate.simulate_program`): the roller is pressed
on the part during lay-up and settle, and is off it in every retract, transit
and approach. Errors are measured on the lay-up rows against the desired
poses of the course being laid, at the program's arc length ``s`` on the
analytic course (never against the program's own forward kinematics).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from afpsim.config import Config
from afpsim.kinematics import quat_wxyz_to_matrix
from afpsim.layup import PlyLayout
from afpsim.machine import Machine
from afpsim.mandrel import SDuct
from afpsim.planning.part_program import APPROACH, LAYUP, RETRACT, SETTLE, TRANSIT, PartProgram, desired_poses
from afpsim.sim.program import PHASES, Program
from afpsim.sim.simulate import FORCE_BAND, LIFTOFF_FRACTION, SimResult, simulate_program

FloatArray = NDArray[np.float64]

_SIM_PHASE = {
    LAYUP: PHASES.index("course"),
    SETTLE: PHASES.index("settle"),
    APPROACH: PHASES.index("approach"),
    RETRACT: PHASES.index("retract"),
    TRANSIT: PHASES.index("retract"),
}


@dataclass(frozen=True)
class PartSimResult:
    """A simulated part.

    Attributes:
        result: The MuJoCo run over the whole program (its errors are against the program).
        in_plane_error: Distance of the simulated nip from the desired course point, in the plane
            normal to the desired tool axis, on lay-up rows [m] (NaN elsewhere), ``(K,)``.
        tool_axis_error: Angle between simulated and desired z_T on lay-up rows [rad], ``(K,)``.
        courses: Per lay-up span's course, the headline figures (see :func:`course_metrics`).
        transit_contact_steps: Steps with roller-part contact outside lay-up, settle and the last
            approach millimetres (should be 0).
    """

    result: SimResult
    in_plane_error: FloatArray
    tool_axis_error: FloatArray
    courses: tuple[dict[str, Any], ...]
    transit_contact_steps: int

    def report(self) -> dict[str, Any]:
        """``report.json`` ``simulation`` of a part: per course, and the worst over the part."""
        c, r = self.courses, self.result
        return {
            "courses": list(c),
            "max_in_plane_err_mm": max(x["max_in_plane_err_mm"] for x in c),
            "max_tool_axis_err_deg": max(x["max_tool_axis_err_deg"] for x in c),
            "min_force_within_band_share": min(x["force_within_band_share"] for x in c),
            "liftoffs": sum(x["liftoffs"] for x in c),
            "contact_steps_off_part": self.transit_contact_steps,
            "mujoco_warnings": r.warnings,
            "sim_time_s": r.sim_time_s,
            "wall_time_s": r.wall_time_s,
            "real_time_factor": r.sim_time_s / max(r.wall_time_s, 1e-9),
        }


def to_sim_program(program: PartProgram) -> Program:
    """The part program as the simulator's reference (phases mapped; stand-off kept)."""
    phase = np.vectorize(_SIM_PHASE.get, otypes=[np.int8])(program.phase)
    return Program(program.t, phase, program.q, program.standoff, program.timestep, (0.0, 0.0))


def simulate_part(
    model: mujoco.MjModel,
    machine: Machine,
    program: PartProgram,
    plies: tuple[PlyLayout, ...],
    cfg: Config,
    *,
    duct: SDuct | None = None,
    progress: Any = None,
) -> PartSimResult:
    """Simulate the part program and measure every course against its desired poses."""
    duct = duct or SDuct.from_config(cfg.mandrel)
    result = simulate_program(model, machine, to_sim_program(program), cfg, duct=duct, progress=progress)
    K = program.t.size
    e_in = np.full(K, np.nan)
    e_axis = np.full(K, np.nan)
    for span in program.layups:
        rows = slice(span.row0, span.row1)
        course = plies[span.ply].courses[span.course]
        T = desired_poses(duct, course, program.s[rows])
        err = result.p_mandrel_tcp[rows] - T[:, :3, 3]
        z_des = T[:, :3, 2]
        e_in[rows] = np.linalg.norm(err - np.einsum("ij,ij->i", err, z_des)[:, None] * z_des, axis=1)
        z_sim = quat_wxyz_to_matrix(result.quat_mandrel_tcp[rows])[:, :, 2]
        e_axis[rows] = np.arctan2(np.linalg.norm(np.cross(z_sim, z_des), axis=1), np.einsum("ij,ij->i", z_sim, z_des))
    courses = tuple(course_metrics(program, result, e_in, e_axis, span) for span in program.layups)
    # retract and approach rows within the compaction stroke of the part may touch by design
    away = np.isin(program.phase, (RETRACT, TRANSIT, APPROACH))
    off_part = away & (program.standoff > 0.5 * cfg.sim.compaction_stroke_m + 1e-3)
    return PartSimResult(result, e_in, e_axis, courses, int(np.count_nonzero(result.in_contact & off_part)))


def course_metrics(
    program: PartProgram, result: SimResult, e_in: FloatArray, e_axis: FloatArray, span: Any
) -> dict[str, Any]:
    """Errors, force and lift-offs of one lay-up span."""
    rows = slice(span.row0, span.row1)
    f = result.force[rows]
    set_n = result.force_set_n
    contact = result.in_contact[rows] & (f >= LIFTOFF_FRACTION * set_n)
    lifts = int(np.count_nonzero(np.diff(np.concatenate([[1], contact.astype(np.int8), [1]])) == -1))
    return {
        "ply": span.ply,
        "course": span.course,
        "reverse": span.reverse,
        "t_start_s": float(program.t[span.row0]),
        "t_end_s": float(program.t[span.row1 - 1]),
        "max_in_plane_err_mm": float(np.nanmax(e_in[rows]) * 1e3),
        "max_tool_axis_err_deg": float(np.degrees(np.nanmax(e_axis[rows]))),
        "force_within_band_share": float(np.mean(np.abs(f - set_n) <= FORCE_BAND * set_n)),
        "force_mean_n": float(f[contact].mean()) if contact.any() else 0.0,
        "liftoffs": lifts,
    }
