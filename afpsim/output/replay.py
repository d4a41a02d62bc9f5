"""``afpsim run --program FILE.nc``: the program as the controller runs it, checked before it is simulated.

The program is parsed in the profile's dialect (:mod:`afpsim.output.nc_read`)
and run through the controller model (:mod:`afpsim.output.controller`). Before
anything is simulated:

- the lay-up must be the configured course's, first: within
  ``post.chord_tolerance_m`` and ``post.angle_tolerance_deg`` of it, from its
  start to its end and never back (else :class:`NCProgramError`, exit 2,
  naming the line): a program of another course, reversed, or laying part of
  it is refused, not simulated;
- the controller's velocities and accelerations over the whole program must
  be inside the machine's limits (else :class:`InfeasiblePathError`, exit 3,
  naming the line).

The simulation gets the lay-up section (rest to rest) as its course phase and
the program's approach stand-off and time and its settle dwell as its
approach and settle; like every run, the simulation is then measured
against the course's desired poses (:mod:`afpsim.sim.course_errors`), never
against the program's forward kinematics.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from afpsim.budgets import check_duration
from afpsim.config import Config, PostConfig
from afpsim.contracts import JOINT_NAMES
from afpsim.errors import InfeasiblePathError
from afpsim.kinematics import T_mandrel_tcp
from afpsim.machine import Machine
from afpsim.nc_profile import NCProfile, load_nc_profile
from afpsim.output.chord import CourseReference
from afpsim.output.controller import BlendedMotion
from afpsim.output.nc_blocks import motion_deviation
from afpsim.output.nc_read import NCProgram, NCProgramError, read_program
from afpsim.paths import Course


@dataclass(frozen=True)
class Replay:
    """A program ready to simulate.

    Attributes:
        program: The program read back.
        motion: The controller's lay-up motion, rest to rest (the simulation's course phase).
        config: The configuration with the program's approach and settle in ``sim``.
        report: Facts for ``report.json`` (``plan`` section).
    """

    program: NCProgram
    motion: BlendedMotion
    config: Config
    report: dict[str, Any]


def controller_limits(program: NCProgram, machine: Machine, profile: NCProfile) -> dict[str, dict[str, float]]:
    whole = program.motion(machine, profile.blend_fraction)
    acc = np.abs(whole.blend_acceleration) / machine.acceleration_limits
    vel = np.abs(np.diff(whole.Q, axis=0) / np.diff(whole.T)[:, None]) / machine.velocity_limits
    for ratio, what, point in ((vel, "moves", 1), (acc, "accelerates", 0)):
        k, j = (int(i) for i in np.unravel_index(int(np.argmax(ratio)), ratio.shape))
        if ratio[k, j] > 1.0 + 1e-9:
            limit = (machine.velocity_limits if what == "moves" else machine.acceleration_limits)[j]
            line = int(program.lines[min(k + point, len(program.lines) - 1)])
            raise InfeasiblePathError(
                f"program {program.source}: line {line}: the controller {what} '{JOINT_NAMES[j]}' at "
                f"{ratio[k, j] * limit:.4g}; allowed: <= {limit:g} (machine limit)"
            )
    return {
        "peak_velocity_ratio": dict(zip(JOINT_NAMES, map(float, vel.max(axis=0)), strict=True)),
        "peak_acceleration_ratio": dict(zip(JOINT_NAMES, map(float, acc.max(axis=0)), strict=True)),
    }


def _layup_span(program: NCProgram) -> tuple[int, int]:
    idx = program.points("layup")
    if idx.size == 0:
        raise NCProgramError(program.source, 1, "no 'SECTION LAYUP' comment; allowed: a program from afpsim post")
    if np.any(np.diff(idx) != 1):
        raise NCProgramError(
            program.source, int(program.lines[idx[0]]), "more than one lay-up section; replay parts with afpsim part"
        )
    return int(idx[0]) - 1, int(idx[-1])


def _approach(program: NCProgram, machine: Machine, first: int) -> tuple[float, float, float]:
    """Stand-off [m], approach time [s] and settle dwell [s] of the program's approach section."""
    approach = [k for k in program.points("approach") if k <= first]
    moves = [k for k in approach if np.any(program.Q[k] != program.Q[k - 1])] if approach else []
    if len(moves) != 1:
        raise NCProgramError(
            program.source, int(program.lines[first]), "the approach must be one G1 block; allowed: afpsim post's"
        )
    k = moves[0]
    p = T_mandrel_tcp(machine, program.Q[[k - 1, k]])[:, :3, 3]
    settle = float(program.T[first] - program.T[k])
    return float(np.linalg.norm(p[1] - p[0])), float(program.T[k] - program.T[k - 1]), settle


def replay_program(path: str | Path, cfg: Config, machine: Machine, course: Course) -> Replay:
    """Read, run and check a program (see the module docstring).

    Raises:
        NCProgramError: a program the dialect does not allow, or one that leaves the course.
        InfeasiblePathError: the controller would exceed a machine limit.
    """
    profile = load_nc_profile(cfg.post.profile or None)
    program = read_program(path, profile, machine, max_tows=cfg.process.tow_count, expect="course")
    check_duration(cfg, f"program {program.source}: duration [s]", float(program.T[-1]))
    first, last = _layup_span(program)
    ref = CourseReference(course)
    motion, d_max, a_max = check_layup(program, machine, profile, cfg.post, ref, first, last, "the course")
    check_course_order(program, machine, ref, first, last, cfg.post.chord_tolerance_m)
    limits = controller_limits(program, machine, profile)
    standoff, approach_time, settle = _approach(program, machine, first)
    sim = dataclasses.replace(cfg.sim, approach_m=standoff, approach_time_s=approach_time, settle_time_s=settle)
    tows = {e.tow for e in program.events if e.kind == "tow_add" and e.t <= program.T[first]}
    report = {
        "method": "NC program",
        "source": program.source,
        "profile": program.profile,
        "motion_blocks": program.motion_blocks,
        "layup_blocks": last - first,
        "layup_time_s": motion.duration,
        "programmed_layup_time_s": float(program.T[last] - program.T[first]),
        "controller": f"linear joint interpolation, {profile.blending} blends at the acceleration limits, at most "
        f"{profile.blend_fraction:g} x the shorter block",
        "max_chord_deviation_mm": d_max * 1e3,
        "max_chord_tool_axis_deg": float(np.degrees(a_max)),
        "tows_added": sorted(tows),
        **limits,
    }
    return Replay(program, motion, dataclasses.replace(cfg, sim=sim), report)


def check_course_order(
    program: NCProgram, machine: Machine, ref: CourseReference, first: int, last: int, tolerance_m: float
) -> None:
    """The lay-up's block points ``first..last`` start at the course's start, end at its end and never run back.

    Distance from the course alone (:func:`check_layup`) passes a program
    that lays the course backwards or only part of it; this names its first
    offending line. The points are followed along the course: each must lie
    within ``tolerance_m`` (plus the reference's spacing) of the course
    between the point before it, less that margin, and twice the chord
    between them ahead, so a course that returns to its start (a hoop) or
    winds over itself is followed, not matched to its nearest turn.

    Raises:
        NCProgramError: the first block point out of order, or the lay-up's first or last one off the course's ends.
    """
    p = T_mandrel_tcp(machine, program.Q[first : last + 1])[:, :3, 3]
    tol = tolerance_m + float(ref.arc[1] - ref.arc[0])
    s0, s1 = float(ref.arc[0]), float(ref.arc[-1])

    def refuse(k: int, problem: str) -> NCProgramError:
        return NCProgramError(program.source, int(program.lines[first + k]), problem)

    if np.linalg.norm(p[0] - ref.p[0]) > tol:
        s_first = float(ref.arc_at(p[:1])[0])
        backwards = np.linalg.norm(p[0] - ref.p[-1]) <= tol
        why = "the program lays the course backwards" if backwards else "the program lays another course, or part of it"
        raise refuse(
            0, f"the lay-up starts at s = {s_first:.4f} m of the course; allowed: its start s = {s0:.4f} m ({why})"
        )
    i = 0
    for k in range(1, len(p)):
        ahead = ref.arc[i] + 2.0 * float(np.linalg.norm(p[k] - p[k - 1])) + tol
        lo, hi = np.searchsorted(ref.arc, ref.arc[i] - tol), np.searchsorted(ref.arc, ahead, side="right")
        d = np.linalg.norm(ref.p[lo:hi] - p[k], axis=1)
        j = int(np.argmin(d))
        if d[j] > tol:
            s_k = float(ref.arc_at(p[k : k + 1])[0])
            raise refuse(
                k,
                f"the lay-up runs back or jumps along the course (s = {ref.arc[i]:.4f} -> {s_k:.4f} m); "
                "allowed: from start to end",
            )
        i = max(i, lo + j)
    if s1 - ref.arc[i] > tol:
        raise refuse(
            len(p) - 1,
            f"the lay-up ends at s = {ref.arc[i]:.4f} m of the course; allowed: its end s = {s1:.4f} m "
            "(the program lays part of it)",
        )


def check_layup(
    program: NCProgram,
    machine: Machine,
    profile: NCProfile,
    post: PostConfig,
    ref: CourseReference,
    first: int,
    last: int,
    what: str,
) -> tuple[BlendedMotion, float, float]:
    """The controller's motion over blocks ``first..last``, checked against the course ``ref`` (``what``).

    Returns:
        The motion, its largest distance [m] and tool-axis angle [rad] from the course.

    Raises:
        NCProgramError: the motion leaves the chord or angle tolerance; names the block's line.
    """
    motion = program.motion(machine, profile.blend_fraction, first, last)
    t, dist, angle = motion_deviation(ref, machine, motion, post.check_spacing_m)
    angle_tol = math.radians(post.angle_tolerance_deg)
    worst = int(np.argmax(np.maximum(dist / post.chord_tolerance_m, angle / angle_tol)))
    if dist[worst] > post.chord_tolerance_m or angle[worst] > angle_tol:
        k = first + int(np.clip(np.searchsorted(motion.t_waypoints, t[worst]), 1, last - first))
        raise NCProgramError(
            program.source,
            int(program.lines[k]),
            f"the programmed motion leaves {what} by {dist[worst] * 1e3:.4f} mm / "
            f"{math.degrees(angle[worst]):.4f} deg; allowed: <= {post.chord_tolerance_m * 1e3:g} mm / "
            f"{post.angle_tolerance_deg:g} deg (post.chord_tolerance_m, post.angle_tolerance_deg)",
        )
    return motion, float(dist.max()), float(angle.max())
