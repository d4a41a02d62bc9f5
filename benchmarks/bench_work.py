"""Planner work of the manifold planner against mink's, course by course, side by side (issue 14 item 7).

    python benchmarks/bench_work.py [--courses "k2.5 +30 phi-175,k3 +30 phi-175"] [--repeat 7]

For each course of the bench suite (default: the six slowest against mink
before the speed-up): the manifold planner's and mink's planner work, best of
``--repeat`` calls in one process, as wall time and as CPU time of the process,
each less the time parameterization both share (its own CPU time, measured
round ``afpsim.planning.planner.time_parameterize``: the call that made the
plan's trajectory; the manifold's pace check parameterizes a second path, which
is its work), and their ratio. The
manifold planner runs without the report's analysis (``analysis=False``, as
``afpsim bench`` times it). Run with another checkout's interpreter
(``/path/to/checkout/.venv/bin/python benchmarks/bench_work.py``) to measure
that code on the same courses: a checkout whose ``plan_course`` has no
``analysis`` keyword is timed as its own bench did (less ``timings.topology_s``).

CPU time is the steadier measure on a shared machine: the wall time of a call
also counts the time other jobs held the cores.
"""

from __future__ import annotations

import argparse
import gc
import inspect
import time
import warnings
from typing import Any

import afpsim.planning.planner as planner
from afpsim.app.bench.runner import _warm_up
from afpsim.app.bench.suite import suite
from afpsim.config import Config
from afpsim.machine import machine_for
from afpsim.paths import course_for
from afpsim.planning.registry import plan_with

SLOWEST = "k2.5 +30 phi-175,k3 +30 phi-175,k2.5 +30 phi-90,k2.5 +0 phi+0,k2.5 hoop s0=0.94 phi+0 cont,k3 +0 phi+0"
"""The six courses with the smallest work ratios in the bench run before the speed-up."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--courses", default=SLOWEST, help="comma-separated bench course names")
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    base = Config()
    _warm_up(base)
    analysis = "analysis" in inspect.signature(planner.plan_course).parameters
    calls: list[tuple[Any, float]] = []  # (trajectory, CPU time) of every time parameterization of a plan
    parameterize = planner.time_parameterize

    def timed_parameterize(*a: Any, **k: Any) -> Any:
        c0 = time.process_time()
        out = parameterize(*a, **k)
        calls.append((out, time.process_time() - c0))
        return out

    planner.time_parameterize = timed_parameterize  # mink's plan calls it through planner.parameterize too
    from afpsim.scene import build_model

    names = args.courses.split(",")
    print(f"planner work, best of {args.repeat}; CPU = process time less the time parameterization's")
    print(
        "| course | manifold wall [ms] | manifold CPU [ms] | mink wall [ms] | mink CPU [ms] | ratio wall | ratio CPU |"
    )
    print("|---|---|---|---|---|---|---|")
    for case in suite(base):
        if case.name not in names:
            continue
        cfg = case.config(base)
        machine, course = machine_for(cfg), course_for(cfg)
        model = build_model(cfg, machine)[0]
        row: dict[str, tuple[float, float]] = {}
        for method in ("manifold", "mink"):
            walls, cpus = [], []
            for _ in range(args.repeat):
                gc.collect()
                calls.clear()
                t0, c0 = time.perf_counter(), time.process_time()
                if method == "mink":
                    plan = plan_with("mink", cfg, machine, course, model=model, strict=False)
                elif analysis:
                    plan = planner.plan_course(cfg, machine, course, analysis=False)
                else:
                    plan = planner.plan_course(cfg, machine, course)
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                t = dict(getattr(plan.metrics, "timings", {}))
                extra = t.get("topology_s", 0.0) if method == "manifold" and not analysis else 0.0
                walls.append(wall - t.get("timing_s", 0.0) - extra)
                # shared: the plan's own trajectory's parameterization (the manifold's pace check makes another)
                shared = sum(c for traj, c in calls if traj is plan.trajectory)
                cpus.append(cpu - shared - extra)
            row[method] = (min(walls), min(cpus))
        (mw, mc), (kw, kc) = row["manifold"], row["mink"]
        print(
            f"| {case.name} | {mw * 1e3:.1f} | {mc * 1e3:.1f} | {kw * 1e3:.1f} | {kc * 1e3:.1f} "
            f"| {kw / mw:.2f} | {kc / mc:.2f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
