"""Planning the default part: serially, on a 2-worker process pool and on a local Ray, side by side.

    python benchmarks/bench_part.py [--out DIR] [--max-courses N] [--workers 2] [--split-jobs 24]

Every (ply, course, direction) job of ``afpsim part`` (the seam split, the
DP, the self-motion offsets and their re-timing) is run three times in one
process, then the sequencer once (with the naive order beside it). Prints
wall times, the time per job, the speed-ups over serial, and whether the
three give the same plans (1e-12); the split of one job's time (profiled on
the first ``--split-jobs`` jobs: the course DP ``plan_course``, the
self-motion offsets ``shifted``, the branch cover ``branch_runs``, and the
TOPP-RA re-timing inside them); the sequencing time and the sequencer's
transit time against the naive order's. Writes ``bench_part.json`` with the
same figures. The planner's numpy kernels already use both cores of a
2-core machine, so the pool's gain there is bounded; the machine's load at
the time is printed beside the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from afpsim.app.executors import executor
from afpsim.app.part_plan import CourseJob, first_courses, part_machine, plan_jobs, transit_limits
from afpsim.config import Config
from afpsim.layup import build_plies
from afpsim.mandrel import SDuct
from afpsim.planning import planner, segments
from afpsim.planning.sequencing import sequence_ply
from afpsim.planning.transit import PartEnvelope


def _same(a: list, b: list) -> bool:
    for x, y in zip(a, b, strict=True):
        if (x.error, len(x.options)) != (y.error, len(y.options)):
            return False
        for ox, oy in zip(x.options, y.options, strict=True):
            for sx, sy in zip(ox.segments, oy.segments, strict=True):
                if np.max(np.abs(sx.plan.trajectory.q - sy.plan.trajectory.q)) > 1e-12:
                    return False
    return True


SPLIT = {
    "plan_course": (segments, "plan_course"),
    "shifted": (segments, "shifted"),
    "branch_runs": (segments, "branch_runs"),
    "topp": (planner, "time_parameterize"),
}
"""The parts of a job's time reported: (module, function) whose calls are timed."""


def job_split(job: CourseJob, jobs: list) -> dict[str, float]:
    """Seconds per job in each of :data:`SPLIT` (TOPP-RA runs inside plan_course and shifted).

    Each function is wrapped in a wall-clock timer for the run (no profiler:
    its overhead would inflate the Python-heavy TOPP-RA).
    """
    job(jobs[0])  # warm: imports and caches outside the figures
    spent = dict.fromkeys(SPLIT, 0.0)
    saved = {name: getattr(mod, fn) for name, (mod, fn) in SPLIT.items()}

    def timed(name: str, f: Callable[..., Any]) -> Callable[..., Any]:
        def run(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return f(*args, **kwargs)
            finally:
                spent[name] += time.perf_counter() - t0

        return run

    for name, (mod, fn) in SPLIT.items():
        setattr(mod, fn, timed(name, saved[name]))
    try:
        t0 = time.perf_counter()
        for item in jobs:
            job(item)
        total = time.perf_counter() - t0
    finally:
        for name, (mod, fn) in SPLIT.items():
            setattr(mod, fn, saved[name])
    return {"job_s": total / len(jobs), **{f"{k}_s": v / len(jobs) for k, v in spent.items()}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench_part_out")
    ap.add_argument("--max-courses", type=int, default=10_000, help="courses per ply (default: all)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--split-jobs", type=int, default=24, help="jobs profiled for the per-job split (0: none)")
    args = ap.parse_args()
    cfg = Config()
    plies = [first_courses(p, args.max_courses) for p in build_plies(cfg)]
    jobs = plan_jobs(cfg, plies)
    job = CourseJob(cfg)
    runs: dict[str, dict] = {}
    results = {}
    split = job_split(job, jobs[: args.split_jobs]) if args.split_jobs else {}
    if split:
        print(
            f" split: {split['job_s']:.3f} s/job: plan_course {split['plan_course_s']:.3f}, shifted "
            f"{split['shifted_s']:.3f}, branch_runs {split['branch_runs_s']:.3f}; TOPP-RA inside them "
            f"{split['topp_s']:.3f} ({split['topp_s'] / split['job_s']:.0%})"
        )
    for kind in ("serial", "pool", "ray"):
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        with executor(kind, args.workers) as run:
            t_ready = time.perf_counter()
            results[kind] = run(job, jobs, None)
        t1 = time.perf_counter()
        runs[kind] = {"wall_s": t1 - t0, "start_s": t_ready - t0, "per_job_s": (t1 - t0) / len(jobs), "load": load}
        print(
            f"{kind:>6}: {t1 - t0:7.1f} s ({(t1 - t0) / len(jobs):.3f} s/job, "
            f"start {t_ready - t0:.1f} s, load {load:.1f})"
        )
    for kind in ("pool", "ray"):
        runs[kind]["speedup"] = runs["serial"]["wall_s"] / runs[kind]["wall_s"]
        runs[kind]["same_plans_as_serial"] = _same(results["serial"], results[kind])
        print(f"{kind:>6}: speed-up {runs[kind]['speedup']:.2f}x, same plans: {runs[kind]['same_plans_as_serial']}")
    machine = part_machine(cfg)
    env, lim = PartEnvelope.of(SDuct.from_config(cfg.mandrel), machine=machine), transit_limits(cfg, machine)
    by: dict = {}
    for r in results["serial"]:
        by.setdefault((r.ply, r.course), []).extend(r.options)
    seq_s = 0.0
    totals = {"dp": [0.0, 0.0, 0], "naive": [0.0, 0.0, 0]}  # transit time, joint moves, transits
    before: dict = {"dp": None, "naive": None}
    for ply in plies:
        options = [by[(ply.index, i)] for i in range(len(ply.courses))]
        for method in ("dp", "naive"):
            t0 = time.perf_counter()
            seq = sequence_ply(machine, env, lim, ply.index, options, before[method], method=method)
            seq_s += time.perf_counter() - t0 if method == "dp" else 0.0
            before[method] = seq.picks[-1]
            totals[method][0] += seq.transit_time_s
            totals[method][1] += seq.move_time_s
            totals[method][2] += len(seq.transits_all)
    ratio = totals["dp"][0] / totals["naive"][0]
    moves = totals["dp"][1] / totals["naive"][1]
    print(
        f"sequencing: {seq_s:.1f} s; transits {totals['dp'][0]:.1f} s ({totals['dp'][2]}) vs naive "
        f"{totals['naive'][0]:.1f} s ({totals['naive'][2]}): {ratio:.3f}x, joint moves alone {moves:.3f}x; "
        f"courses {sum(len(p.courses) for p in plies)}, jobs {len(jobs)}, cpus {os.cpu_count()}"
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary = {
        "jobs": len(jobs),
        "courses": sum(len(p.courses) for p in plies),
        "runs": runs,
        "job_split_s": split,
        "sequence_s": seq_s,
        "transit_s": {"dp": totals["dp"][0], "naive": totals["naive"][0], "ratio": ratio},
        "transit_move_s": {"dp": totals["dp"][1], "naive": totals["naive"][1], "ratio": moves},
        "cpus": os.cpu_count(),
        "workers": args.workers,
    }
    (out / "bench_part.json").write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
