"""Planning the default part: serially, on a 2-worker process pool and on a local Ray, side by side.

    python benchmarks/bench_part.py [--out DIR] [--max-courses N] [--workers 2]

Every (ply, course, direction) job of ``afpsim part`` (the seam split, the
DP, the self-motion offsets and their re-timing) is run three times in one
process, then the sequencer once. Prints wall times, the time per job, the
speed-ups over serial, and whether the three give the same plans (1e-12);
writes ``bench_part.json`` with the same figures. The planner's numpy
kernels already use both cores of a 2-core machine, so the pool's gain there
is bounded; the machine's load at the time is printed beside the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from afpsim.app.executors import executor
from afpsim.app.part_plan import CourseJob, first_courses, part_machine, plan_jobs, transit_limits
from afpsim.config import Config
from afpsim.layup import build_plies
from afpsim.mandrel import SDuct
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench_part_out")
    ap.add_argument("--max-courses", type=int, default=10_000, help="courses per ply (default: all)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    cfg = Config()
    plies = [first_courses(p, args.max_courses) for p in build_plies(cfg)]
    jobs = plan_jobs(cfg, plies)
    job = CourseJob(cfg)
    runs: dict[str, dict] = {}
    results = {}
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
    t0 = time.perf_counter()
    by = {}
    for r in results["serial"]:
        by.setdefault((r.ply, r.course), []).extend(r.options)
    before = None
    for ply in plies:
        seq = sequence_ply(machine, env, lim, ply.index, [by[(ply.index, i)] for i in range(len(ply.courses))], before)
        before = seq.picks[-1]
    t_seq = time.perf_counter() - t0
    print(
        f"sequencing: {t_seq:.1f} s; courses {sum(len(p.courses) for p in plies)}, jobs {len(jobs)}, "
        f"cpus {os.cpu_count()}"
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary = {
        "jobs": len(jobs),
        "courses": sum(len(p.courses) for p in plies),
        "runs": runs,
        "sequence_s": t_seq,
        "cpus": os.cpu_count(),
        "workers": args.workers,
    }
    (out / "bench_part.json").write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
