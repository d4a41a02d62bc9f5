"""``afpsim post --out DIR``: the configured course (or a plan file) as ``course.nc`` and ``post.json``.

Plans the course (or reads ``--plan FILE``), places the lay-up blocks
(:mod:`afpsim.output.nc_blocks`), writes the program through the NC profile
(:mod:`afpsim.output.nc`), reads it back with the dialect's reader and checks
the round trip (block points equal the plan's to the written resolution, block
times to the feed resolution) before anything is published. ``post.json``
records the profile, the program's size, the block counts (adaptive and the
fixed-interval post at the same tolerance) and the worst chord deviation.

A part program (``--part DIR``, ``part.nc``) is :mod:`afpsim.app.post_part`:
the same :func:`afpsim.output.nc.format_program` over every approach, settle,
lay-up, retract and transit of ``afpsim part``'s program, tow events at their
own block points.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from afpsim.app.post_part import placement_error
from afpsim.config import Config
from afpsim.contracts import JOINT_NAMES, POST_REPORT_FILE, PROGRAM_FILE
from afpsim.errors import AfpsimError, InfeasiblePathError
from afpsim.files import OutputDir, write_json, write_text
from afpsim.machine import Machine, machine_for
from afpsim.nc_profile import NCProfile, load_nc_profile
from afpsim.output.chord import CourseReference
from afpsim.output.nc import course_sections, feed_resolution, format_program, round_joints
from afpsim.output.nc_blocks import (
    BlockPlacementError,
    Tolerance,
    chord_deviation,
    motion_deviation,
    place_blocks,
    place_fixed,
    written_motion,
)
from afpsim.output.nc_read import parse_program
from afpsim.paths import Course, course_for, course_summary
from afpsim.sim.plan_file import JointTrajectory

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PostResult:
    """A course posted to a program.

    Attributes:
        text: The program.
        T: Lay-up block point times on the plan's clock [s], ``(n,)``.
        Q: The plan's joint vectors there (unrounded), ``(n, 7)``.
        fixed_blocks: Lay-up blocks of the fixed-interval post at the same tolerance.
        report: ``post.json``.
    """

    text: str
    T: FloatArray
    Q: FloatArray
    fixed_blocks: int
    report: dict[str, Any]


def _linear_worst(ref: CourseReference, machine: Machine, Q: FloatArray, spacing: float) -> tuple[float, float]:
    """Worst TCP distance [m] and tool-axis angle [rad] of straight chords (no blending) between block points."""
    worst = [chord_deviation(ref, machine, a, b, spacing) for a, b in zip(Q[:-1], Q[1:], strict=True)]
    return max(w[0] for w in worst), max(w[1] for w in worst)


def post_course(
    cfg: Config, machine: Machine, course: Course, trajectory: JointTrajectory, profile: NCProfile
) -> PostResult:
    """Post one course planned as ``trajectory`` (sampled at the control rate for the chord search)."""
    timings: dict[str, float] = {}
    p = cfg.post
    tol = Tolerance(p.chord_tolerance_m, math.radians(p.angle_tolerance_deg), p.check_spacing_m)
    ref = CourseReference(course, spacing=min(1.0e-4, 0.5 * p.check_spacing_m))
    n = int(np.ceil(trajectory.duration * cfg.plan.control_rate_hz)) + 1
    t = np.linspace(0.0, trajectory.duration, n)
    q = trajectory.sample(t)[0]
    t0 = time.perf_counter()
    try:
        T, linear = place_blocks(ref, machine, profile, trajectory, t, q, tol)
    except BlockPlacementError as exc:
        raise placement_error(exc, "the lay-up", p) from None
    Q = trajectory.sample(T)[0]
    timings["place_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    fixed = place_fixed(ref, machine, q, tol, start=int(np.diff(linear).max()))
    timings["fixed_interval_s"] = time.perf_counter() - t0

    motion = written_motion(profile, machine, T, Q)
    _, dist, angle = motion_deviation(ref, machine, motion, 0.5 * p.check_spacing_m)
    lin_d, lin_a = _linear_worst(ref, machine, round_joints(profile, machine, Q), 0.5 * p.check_spacing_m)
    acc = motion.peak_acceleration() / machine.acceleration_limits
    if dist.max() > tol.distance or angle.max() > tol.angle or acc.max() > 1.0 + 1e-9:
        raise InfeasiblePathError(
            f"afpsim post: no block placement within post.chord_tolerance_m = {p.chord_tolerance_m:g} and the "
            f"acceleration limits (worst {dist.max() * 1e3:.4f} mm, {np.degrees(angle.max()):.4f} deg, "
            f"{acc.max():.3f} x a joint's limit); allowed: a larger post.chord_tolerance_m"
        )
    header = [
        f"COURSE {course.course.kind} ALPHA {course.course.alpha_deg:g} DEG S0 {course.course.s0_m:g} M "
        f"PHI0 {course.course.phi0_deg:g} DEG LENGTH {course.length_m:.4f} M, {cfg.process.tow_count} TOWS",
        f"CHORD TOLERANCE {p.chord_tolerance_m * 1e3:g} MM {p.angle_tolerance_deg:g} DEG; "
        f"WORST {dist.max() * 1e3:.4f} MM {np.degrees(angle.max()):.4f} DEG; {len(T) - 1} LAY-UP BLOCKS",
    ]
    start, sections = course_sections(cfg, machine, T, Q)
    text, motion_blocks = format_program(profile, machine, start, sections, header, "afpsim course")
    check = _round_trip(text, profile, machine, cfg, T, Q)
    report = {
        "profile": {"name": profile.name, "version": profile.version, "source": profile.source},
        "program": {
            "file": PROGRAM_FILE,
            "bytes": len(text.encode()),
            "lines": text.count("\n"),
            "motion_blocks": motion_blocks,
            "layup_blocks": len(T) - 1,
        },
        "tolerance": {
            "chord_mm": p.chord_tolerance_m * 1e3,
            "tool_axis_deg": p.angle_tolerance_deg,
            "check_spacing_mm": p.check_spacing_m * 1e3,
        },
        "adaptive": {
            "blocks_chord_search": len(linear) - 1,
            "blocks": len(T) - 1,
            "worst_chord_mm": float(dist.max() * 1e3),
            "worst_chord_tool_axis_deg": float(np.degrees(angle.max())),
            "worst_linear_chord_mm": lin_d * 1e3,
            "worst_linear_chord_tool_axis_deg": math.degrees(lin_a),
            "peak_acceleration_ratio": dict(zip(JOINT_NAMES, map(float, acc), strict=True)),
            "block_time_s": {"min": float(np.diff(motion.T).min()), "max": float(np.diff(motion.T).max())},
        },
        "fixed_interval": {
            "step_s": float(t[fixed[1]] - t[fixed[0]]) if len(fixed) > 1 else 0.0,
            "blocks": len(fixed) - 1,
            "chord_search_over_fixed": (len(linear) - 1) / max(len(fixed) - 1, 1),
            "adaptive_over_fixed": (len(T) - 1) / max(len(fixed) - 1, 1),
        },
        "round_trip": check,
        "timings": timings,
    }
    return PostResult(text, T, Q, len(fixed) - 1, report)


def _round_trip(
    text: str, profile: NCProfile, machine: Machine, cfg: Config, T_plan: FloatArray, Q_plan: FloatArray
) -> dict[str, float]:
    """Parse the written program and compare its lay-up block points and times with the plan's."""
    program = parse_program(text, profile, machine, PROGRAM_FILE, cfg.process.tow_count)
    idx = program.points("layup")
    first = int(idx[0]) - 1
    Q = program.Q[first : int(idx[-1]) + 1]
    T = program.T[first : int(idx[-1]) + 1] - program.T[first]
    scale = np.abs(profile.scale(machine))
    joint_err = np.abs(Q - Q_plan) * scale
    resolution = 0.5 * 10.0 ** -np.array(profile.decimals(machine), dtype=float)
    time_err = np.abs(T - (T_plan - T_plan[0]))
    time_bound = sum(feed_resolution(float(d), profile) for d in np.diff(T_plan))
    if np.any(joint_err > resolution * (1 + 1e-9) + 1e-9) or time_err.max() > time_bound + 1e-9:
        raise AfpsimError("afpsim post: the written program does not read back as the plan (internal error)")
    return {
        "max_axis_error_program_units": float(joint_err.max()),
        "max_block_time_error_s": float(time_err.max()),
        "block_time_error_bound_s": time_bound,
    }


def write_post_outputs(cfg: Config, out_dir: str | Path, plan_file: str | None = None) -> dict[str, Any]:
    """``afpsim post``: plan (or read ``plan_file``) and write ``course.nc`` and ``post.json``."""
    from afpsim.budgets import check_duration
    from afpsim.planning.planner import plan_course
    from afpsim.sim.plan_file import read_plan_file
    from afpsim.sim.verify import plan_tolerance, verify_trajectory

    machine = machine_for(cfg)
    profile = load_nc_profile(cfg.post.profile or None)
    course = course_for(cfg)
    t0 = time.perf_counter()
    trajectory: JointTrajectory
    if plan_file:
        plan = read_plan_file(plan_file, machine)
        check_duration(cfg, f"plan file {plan.source}: duration [s]", plan.duration)
        verify_trajectory(plan.t, plan.q, course, machine, plan_tolerance(cfg), source=plan.source)
        trajectory, source = plan, str(plan_file)
    else:
        trajectory = plan_course(cfg, machine, course).trajectory
        source = "manifold planner"
    plan_s = time.perf_counter() - t0
    result = post_course(cfg, machine, course, trajectory, profile)
    report = {
        **result.report,
        "plan": {"source": source, "layup_time_s": trajectory.duration, "plan_s": plan_s},
        "course": course_summary(course),
        "config": dataclasses.asdict(cfg),
    }
    with OutputDir(out_dir) as out:
        write_text(out.path(PROGRAM_FILE), result.text)
        write_json(out.path(POST_REPORT_FILE), report)
    return report
