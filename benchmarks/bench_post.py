"""Block count of the adaptive post against fixed-interval posts at the same chord tolerance.

Run: ``python benchmarks/bench_post.py [--tolerance-mm 0.05 0.02 0.1]``. Plans
the default course once and, per chord tolerance, posts it the afpsim way
(:func:`afpsim.app.post.post_course`) and counts the lay-up blocks of three
posts, side by side in one run:

- ``adaptive``: what ``afpsim post`` writes (chord search, smooth durations,
  checked through the controller model with its blends and the machine's
  acceleration limits);
- ``chord search``: the adaptive placement before smoothing (straight chords
  only; the controller's blends would exceed the acceleration limits);
- ``fixed time``: every n-th control-rate sample (1 ms), the largest n whose
  straight chords all meet the tolerance (decimating joint_trajectory.csv);
- ``fixed arc``: every n-th course sample (2 mm of arc), likewise.

Each fixed post is judged on straight chords only, which favours it: its
blends are not checked. Also prints the program size, the worst chord
deviation of the adaptive program (controller model, dense) and the post time.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import platform
import time

from afpsim.app.post import post_course
from afpsim.config import Config
from afpsim.machine import machine_for
from afpsim.nc_profile import load_nc_profile
from afpsim.output.chord import CourseReference
from afpsim.output.nc_blocks import Tolerance, place_fixed
from afpsim.paths import course_for
from afpsim.planning.planner import plan_course


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tolerance-mm", type=float, nargs="+", default=[0.05, 0.02, 0.1])
    args = parser.parse_args()
    base = Config()
    machine = machine_for(base)
    course = course_for(base)
    plan = plan_course(base, machine, course)
    profile = load_nc_profile()
    ref = CourseReference(course)
    traj = plan.trajectory
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs (shared: timings under contention)")
    print(f"# default course: {course.length_m:.3f} m, lay-up {traj.duration:.2f} s")
    print(
        "| chord tol [mm] | adaptive | chord search | fixed time (step) | fixed arc (step) | reduction vs best fixed "
        "| bytes | worst chord [mm] / [deg] | post [s] |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for tol_mm in args.tolerance_mm:
        cfg = dataclasses.replace(base, post=dataclasses.replace(base.post, chord_tolerance_m=tol_mm * 1e-3))
        t0 = time.perf_counter()
        result = post_course(cfg, machine, course, traj, profile)
        elapsed = time.perf_counter() - t0
        tol = Tolerance(
            cfg.post.chord_tolerance_m, math.radians(cfg.post.angle_tolerance_deg), cfg.post.check_spacing_m
        )
        arc = place_fixed(ref, machine, traj.q, tol, start=60)
        fixed_time = result.fixed_blocks
        step_ms = result.report["fixed_interval"]["step_s"] * 1e3
        ad = result.report["adaptive"]
        best = min(fixed_time, len(arc) - 1)
        print(
            f"| {tol_mm:g} | {ad['blocks']} | {ad['blocks_chord_search']} | {fixed_time} ({step_ms:.0f} ms) "
            f"| {len(arc) - 1} ({(arc[1] - arc[0]) * course.spacing_m * 1e3:.0f} mm) "
            f"| {100 * (1 - ad['blocks'] / best):.0f} % | {result.report['program']['bytes']} "
            f"| {ad['worst_chord_mm']:.4f} / {ad['worst_chord_tool_axis_deg']:.4f} | {elapsed:.1f} |"
        )


if __name__ == "__main__":
    main()
