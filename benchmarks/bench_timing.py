"""The time parameterization, toppra against the numpy solver, side by side in one run.

    python benchmarks/bench_timing.py [--repeat 30] [--courses 4]

On the default course's manifold plan and the first ``--courses`` plannable
courses of the bench suite (each planned once), every call of
``time_parameterize`` is timed with both solvers, alternating toppra and numpy
``--repeat`` times: best and median wall time and best CPU time (this
process's) per call, the speed-ups, and the largest differences in the result,
max |d sd| [m/s], max |d sd| / sd over the interior waypoints and
|d duration| [s]. Target: numpy >= 5x faster, same results.

The machine may be shared: wall times are indicative, and a long call is
preempted more often than a short one, which flatters the wall-time ratio; the
CPU-time ratio is the fairer one (both solvers run interleaved under the same
load, which is printed).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from collections.abc import Callable

import numpy as np

from afpsim.app.bench import suite
from afpsim.config import Config, load_config
from afpsim.errors import InfeasiblePathError
from afpsim.machine import machine_for
from afpsim.planning.planner import plan_course
from afpsim.planning.timing import Trajectory, time_parameterize

Call = Callable[[], Trajectory]


def calls(cfg: Config) -> tuple[Call, Call, int]:
    """toppra's and numpy's call on the course of ``cfg`` (planned once), and its waypoint count."""
    machine = machine_for(cfg)
    plan = plan_course(cfg, machine)
    args = (plan.course.arc_length, plan.q, machine.velocity_limits, machine.acceleration_limits)
    kw = {"path_speed": cfg.process.layup_speed_m_s, "limit_fraction": cfg.plan.limit_fraction}
    return (
        lambda: time_parameterize(*args, **kw, solver="toppra"),
        lambda: time_parameterize(*args, **kw, solver="numpy"),
        plan.q.shape[0],
    )


def compare(name: str, toppra: Call, numpy: Call, n: int, repeat: int) -> dict[str, float]:
    """Interleaved timings and the differences of one course; prints its row."""
    ref, new = toppra(), numpy()  # warm-up, and the results compared
    wall: dict[str, list[float]] = {"toppra": [], "numpy": []}
    cpu: dict[str, list[float]] = {"toppra": [], "numpy": []}
    for _ in range(repeat):
        for key, fn in (("toppra", toppra), ("numpy", numpy)):
            w0, c0 = time.perf_counter(), time.process_time()
            fn()
            cpu[key].append(time.process_time() - c0)
            wall[key].append(time.perf_counter() - w0)
    d_sd = np.abs(new.sd - ref.sd)
    row: dict[str, float] = {"n": n, "duration": ref.duration}
    for key in ("toppra", "numpy"):
        row[f"{key}_ms"] = 1e3 * min(wall[key])
        row[f"{key}_median_ms"] = 1e3 * statistics.median(wall[key])
        row[f"{key}_cpu_ms"] = 1e3 * min(cpu[key])
    for kind in ("", "_median", "_cpu"):
        row[f"speedup{kind}"] = row[f"toppra{kind}_ms"] / row[f"numpy{kind}_ms"]
    row |= {
        "max_d_sd": float(d_sd.max()),
        "max_rel_d_sd": float((d_sd[1:-1] / ref.sd[1:-1]).max()),
        "d_duration": abs(new.duration - ref.duration),
    }
    timings = " ".join(
        f"{row[f'toppra{kind}_ms']:6.2f} {row[f'numpy{kind}_ms']:5.2f} {row[f'speedup{kind}']:5.1f}x"
        for kind in ("", "_median", "_cpu")
    )
    print(
        f"{name:18s} {n:4d} {timings} {row['max_d_sd']:8.1e} {row['max_rel_d_sd']:8.1e}"
        f" {row['d_duration']:8.1e} {row['duration']:6.3f}"
    )
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=30, help="timed calls per solver and course")
    ap.add_argument("--courses", type=int, default=4, help="bench-suite courses after the default course")
    args = ap.parse_args()
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, repeat {args.repeat}")
    print(
        f"{'':23s} {'wall best [ms]':^19s} {'wall median [ms]':^19s} {'CPU best [ms]':^19s}"
        f" {'max':>8s} {'max':>8s} {'':8s} {'':6s}"
    )
    print(
        f"{'course':18s} {'N':>4s}"
        + " toppra numpy  gain" * 3
        + f" {'|d sd|':>8s} {'rel':>8s} {'|d dur|':>8s} {'dur':>6s}"
    )
    base = load_config(None)
    rows = [compare("default course", *calls(base), args.repeat)]
    for case in suite(base):
        if len(rows) > args.courses:
            break
        try:
            toppra, numpy, n = calls(case.config(base))
        except InfeasiblePathError:
            continue
        rows.append(compare(case.name, toppra, numpy, n, args.repeat))
    worst = {key: max(r[key] for r in rows) for key in ("max_d_sd", "max_rel_d_sd", "d_duration")}
    for kind, what in (("_cpu", "CPU best"), ("", "wall best"), ("_median", "wall median")):
        gains = [r[f"speedup{kind}"] for r in rows]
        numpy_ms = [r[f"numpy{kind}_ms"] for r in rows]
        print(
            f"{what}: numpy {min(numpy_ms):.2f} .. {max(numpy_ms):.2f} ms per call, speed-up {min(gains):.1f}x .."
            f" {max(gains):.1f}x, geometric mean {statistics.geometric_mean(gains):.1f}x"
        )
    print(
        f"max |d sd| {worst['max_d_sd']:.1e} m/s, max |d sd| / sd {worst['max_rel_d_sd']:.1e},"
        f" max |d duration| {worst['d_duration']:.1e} s; load average {os.getloadavg()[0]:.1f}"
    )


if __name__ == "__main__":
    main()
