"""CPU time of the planner's clearance on bench courses: the head check, the column along a path, the plan's share.

    python benchmarks/bench_headcheck.py [--courses "k3 +0 phi+0,k3 +30 phi-175"] [--repeat 15] [--out a.json]
        [--against b.json]

Per course of the bench suite (default: six of them): the CPU time (best of
``--repeat``) of :func:`afpsim.planning.clearance.check_head` (the head check
up front), of ``ClearancePlan.column_along`` on the plan's own path (what the
pace refinement's check and the report each measure once), and of whole plans
without the analysis (best of 5): their ``clearance_s`` (the head check and
the report's column), ``dp_s``, ``pace_s`` and the planner work (the plan less
its time parameterization), all in CPU time (``time.perf_counter`` is
``time.process_time`` in this process, so the plan's own timings are CPU
time). ``--out`` writes the figures; ``--against`` prints another run's
(another checkout's: ``/path/to/checkout/.venv/bin/python
benchmarks/bench_headcheck.py --out other.json``) side by side with the ratio.
CPU time is the steadier measure on a shared machine.
"""

from __future__ import annotations

import argparse
import gc
import json
import time
import warnings

import numpy as np

time.perf_counter = time.process_time  # every stage timing of the plan in CPU time

from afpsim.app.bench.runner import _warm_up  # noqa: E402
from afpsim.app.bench.suite import suite  # noqa: E402
from afpsim.config import Config  # noqa: E402
from afpsim.machine import machine_for  # noqa: E402
from afpsim.mandrel import SDuct  # noqa: E402
from afpsim.paths import course_for  # noqa: E402
from afpsim.planning.clearance import ClearancePlan, check_head  # noqa: E402
from afpsim.planning.planner import course_poses, plan_course, psi_grid  # noqa: E402
from afpsim.proxies import clearance_model  # noqa: E402

COURSES = (
    "k3 +0 phi+0",
    "k2.5 hoop s0=0.20 phi-175 cont",
    "k3 +30 phi-175",
    "k2.5 +60 phi-90 cont",
    "k2.5 +30 phi-90",
    "k3 hoop s0=1.17 phi+0 cont",
)
KEYS = ("check_head_ms", "column_along_ms", "clearance_ms", "dp_ms", "pace_ms", "work_ms")


def _best(fn, repeat: int) -> float:  # type: ignore[no-untyped-def]
    out = []
    for _ in range(repeat):
        gc.collect()
        t0 = time.process_time()
        fn()
        out.append(time.process_time() - t0)
    return min(out) * 1e3


def measure(names: list[str], repeat: int) -> dict[str, dict[str, float]]:
    base = Config()
    _warm_up(base)
    cases = {c.name: c for c in suite(base)}
    out: dict[str, dict[str, float]] = {}
    for name in names:
        cfg = cases[name].config(base)
        machine, course = machine_for(cfg), course_for(cfg)
        T = course_poses(course)
        model = clearance_model(machine, SDuct.from_config(cfg.mandrel))
        plans = []
        for _ in range(5):
            gc.collect()
            t0 = time.process_time()
            plan = plan_course(cfg, machine, course, analysis=False)
            plans.append((time.process_time() - t0 - plan.metrics.timings["timing_s"], plan.metrics.timings))
        work, timings = min(plans, key=lambda x: x[0])
        guard = ClearancePlan(cfg, machine, course, T, psi_grid(cfg.plan.psi_samples))
        psi = np.array(plan.q[:, 0])

        def column(guard: ClearancePlan = guard, psi: np.ndarray = psi) -> None:
            guard._last = None  # measure, not the kept answer
            guard.column_along(psi)

        out[name] = {
            "check_head_ms": _best(lambda m=model, c=course, t=T: check_head(m, c, t), repeat),
            "column_along_ms": _best(column, repeat),
            "clearance_ms": 1e3 * timings["clearance_s"],
            "dp_ms": 1e3 * timings.get("dp_s", 0.0),
            "pace_ms": 1e3 * timings.get("pace_s", 0.0),
            "work_ms": 1e3 * work,
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--courses", default=",".join(COURSES), help="comma-separated bench course names")
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--out", help="JSON file to write the figures to")
    parser.add_argument("--against", help="JSON file of another run to print side by side")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    mine = measure(args.courses.split(","), args.repeat)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            json.dump(mine, f, indent=1)
    other = json.load(open(args.against, encoding="utf-8")) if args.against else {}
    print("CPU ms (best of runs); with --against: other -> this (ratio this / other)")
    print(f"{'course':32s} " + " ".join(f"{k[:-3]:>22s}" for k in KEYS))
    totals = {k: [0.0, 0.0] for k in KEYS}
    for name, row in mine.items():
        cells = []
        for k in KEYS:
            if name in other:
                a, b = other[name][k], row[k]
                totals[k][0] += a
                totals[k][1] += b
                cells.append(f"{a:7.2f} -> {b:6.2f} ({b / a:4.2f})")
            else:
                cells.append(f"{row[k]:22.2f}")
        print(f"{name:32s} " + " ".join(f"{c:>22s}" for c in cells))
    if other:
        cells = [f"{a:7.1f} -> {b:6.1f} ({b / a:4.2f})" for a, b in totals.values()]
        print(f"{'all':32s} " + " ".join(f"{c:>22s}" for c in cells))


if __name__ == "__main__":
    main()
