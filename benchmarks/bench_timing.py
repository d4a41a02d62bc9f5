"""The time parameterization, toppra against the numpy solver, side by side in one run.

    python benchmarks/bench_timing.py [--repeat 30] [--courses 4]

On the default course's manifold plan and the first ``--courses`` plannable
courses of the bench suite (each planned once), every call of
``time_parameterize`` is timed with both solvers, alternating toppra and numpy
``--repeat`` times: best and median ms per call, the speed-up of the best and
of the median, and the largest differences in the result, max |d sd| [m/s],
max |d sd| / sd over the interior waypoints and |d duration| [s]. Target:
numpy >= 5x faster, same results.

The machine may be shared: the times are indicative, the ratios less so (both
solvers run interleaved under the same load).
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
    times: dict[str, list[float]] = {"toppra": [], "numpy": []}
    for _ in range(repeat):
        for key, fn in (("toppra", toppra), ("numpy", numpy)):
            t0 = time.perf_counter()
            fn()
            times[key].append(time.perf_counter() - t0)
    d_sd = np.abs(new.sd - ref.sd)
    row = {
        "n": n,
        "toppra_ms": 1e3 * min(times["toppra"]),
        "numpy_ms": 1e3 * min(times["numpy"]),
        "toppra_median_ms": 1e3 * statistics.median(times["toppra"]),
        "numpy_median_ms": 1e3 * statistics.median(times["numpy"]),
        "max_d_sd": float(d_sd.max()),
        "max_rel_d_sd": float((d_sd[1:-1] / ref.sd[1:-1]).max()),
        "d_duration": abs(new.duration - ref.duration),
        "duration": ref.duration,
    }
    row["speedup"] = row["toppra_ms"] / row["numpy_ms"]
    row["speedup_median"] = row["toppra_median_ms"] / row["numpy_median_ms"]
    print(
        f"{name:26s} {n:5d} {row['toppra_ms']:7.2f} {row['numpy_ms']:6.2f} {row['speedup']:5.1f}x"
        f" {row['toppra_median_ms']:7.2f} {row['numpy_median_ms']:6.2f} {row['speedup_median']:5.1f}x"
        f" {row['max_d_sd']:9.1e} {row['max_rel_d_sd']:9.1e} {row['d_duration']:9.1e} {row['duration']:7.3f}"
    )
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=30, help="timed calls per solver and course")
    ap.add_argument("--courses", type=int, default=4, help="bench-suite courses after the default course")
    args = ap.parse_args()
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, repeat {args.repeat}")
    print(
        f"{'course':26s} {'N':>5s} {'toppra':>7s} {'numpy':>6s} {'gain':>6s} {'t med':>7s} {'n med':>6s}"
        f" {'gain':>6s} {'max|dsd|':>9s} {'max rel':>9s} {'|d dur|':>9s} {'dur [s]':>7s}"
    )
    print(f"{'':26s} {'':5s} {'best [ms]':>14s} {'':6s} {'median [ms]':>14s}")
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
    gains = [r["speedup"] for r in rows]
    worst = {key: max(r[key] for r in rows) for key in ("max_d_sd", "max_rel_d_sd", "d_duration")}
    print(
        f"speed-up (best) {min(gains):.1f}x .. {max(gains):.1f}x,"
        f" geometric mean {statistics.geometric_mean(gains):.1f}x;"
        f" numpy {min(r['numpy_ms'] for r in rows):.2f} .. {max(r['numpy_ms'] for r in rows):.2f} ms per call;"
        f" max |d sd| {worst['max_d_sd']:.1e} m/s, max rel {worst['max_rel_d_sd']:.1e},"
        f" max |d duration| {worst['d_duration']:.1e} s"
    )


if __name__ == "__main__":
    main()
