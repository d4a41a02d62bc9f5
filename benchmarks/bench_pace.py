"""The pace refinement (afpsim.planning.pace) on and off on every course of the bench suite (issue 14 item 6).

    python benchmarks/bench_pace.py [--quick] [--baselines bench.json] [--repeats 3] [--courses "A,B"]

For every course, planned twice in one process side by side (``plan.pace_iterations``
= 0 and the default): the lay-up time of both, the refinement's own time
(``timings.pace_s``, the best of ``--repeats`` plans; and its CPU time, the
steadier measure on a shared machine) and the planner's work
without the shared time parameterization. With ``--baselines`` (a bench.json of
``afpsim bench``) each course's best baseline lay-up is shown with the excess of
both manifold plans over it; the target is an excess <= +0.1 %.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
import time
import warnings
from typing import Any

import afpsim.planning.planner as planner
from afpsim.app.bench.suite import suite
from afpsim.config import Config
from afpsim.machine import machine_for
from afpsim.paths import SteeringRadiusWarning, course_for
from afpsim.planning.planner import Plan, plan_course


def best_baselines(path: str) -> dict[str, tuple[str, float]]:
    """Course -> (method, lay-up [s]) of the shortest successful baseline in a bench.json."""
    out: dict[str, tuple[str, float]] = {}
    for r in json.load(open(path, encoding="utf-8")):
        if r["method"] != "manifold" and r["success"]:
            if r["course"] not in out or r["layup_time_s"] < out[r["course"]][1]:
                out[r["course"]] = (r["method"], float(r["layup_time_s"]))
    return out


def work_s(plan: Plan) -> float:
    t = plan.metrics.timings
    return float(t["total_s"] - t.get("timing_s", 0.0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the quick suite")
    parser.add_argument("--baselines", help="bench.json of afpsim bench (its baselines' lay-up times)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--courses", default="", help="comma-separated bench course names (default: all)")
    args = parser.parse_args()
    only = set(args.courses.split(",")) if args.courses else None
    cpu = [0.0]
    refine = planner.faster_route

    def timed_refine(*a: Any, **k: Any) -> Any:
        c0 = time.process_time()
        out = refine(*a, **k)
        cpu[0] += time.process_time() - c0
        return out

    planner.faster_route = timed_refine
    base = Config()
    ref = best_baselines(args.baselines) if args.baselines else {}
    warnings.simplefilter("ignore", SteeringRadiusWarning)
    print("| course | lay-up off [s] | lay-up on [s] | gain | best baseline [s] | excess off | excess on "
          "| pace_s [ms] | pace CPU [ms] | planner work on [ms] |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    excess, pace_ms, share = [], [], []
    for case in suite(base, args.quick):
        if only is not None and case.name not in only:
            continue
        cfg = case.config(base)
        machine, course = machine_for(cfg), course_for(cfg)
        off_cfg = dataclasses.replace(cfg, plan=dataclasses.replace(cfg.plan, pace_iterations=0))
        off = plan_course(off_cfg, machine, course)
        ons, cpus = [], []
        for _ in range(args.repeats):
            cpu[0] = 0.0
            ons.append(plan_course(cfg, machine, course))
            cpus.append(cpu[0])
        on = min(ons, key=lambda p: p.metrics.timings.get("pace_s", 0.0))
        t_off, t_on = off.trajectory.duration, on.trajectory.duration
        p_ms = 1e3 * on.metrics.timings.get("pace_s", 0.0)
        w_ms = 1e3 * min(work_s(p) for p in ons)
        pace_ms.append(p_ms)
        share.append(p_ms / w_ms)
        method, b = ref.get(case.name, ("-", math.nan))
        ex_off, ex_on = 100 * (t_off / b - 1), 100 * (t_on / b - 1)
        if not math.isnan(b):
            excess.append((ex_on, case.name))
        print(
            f"| {case.name} | {t_off:.4f} | {t_on:.4f} | {100 * (t_on / t_off - 1):+.2f} % | {b:.4f} ({method}) "
            f"| {ex_off:+.2f} % | {ex_on:+.2f} % | {p_ms:.1f} | {1e3 * min(cpus):.1f} | {w_ms:.1f} |"
        )
    print(f"\npace_s: median {statistics.median(pace_ms):.1f} ms, max {max(pace_ms):.1f} ms; "
          f"share of the planner work: median {100 * statistics.median(share):.0f} %")  # fmt: skip
    if excess:
        worst = max(excess)
        met = sum(1 for e, _ in excess if e <= 0.1)
        print(
            f"lay-up <= best baseline + 0.1 %: {met}/{len(excess)} courses; "
            f"largest excess {worst[0]:+.3f} % ({worst[1]})",
            flush=True,
        )


if __name__ == "__main__":
    main()
