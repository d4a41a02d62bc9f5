"""Speed of the manifold planner (issue 4's targets), measured in one run.

    python benchmarks/bench_plan.py [--repeat 7]

1. The whole-course manifold (default course, M = 720, all six slots) against
   the time numpy takes to write an array of the same size (fresh allocation
   and fill, as the manifold's own outputs are); target: within 3x.
2. The banded DP against the dense ladder-graph DP (every sample to every
   sample, every slot to every slot) on the same instance; target: >= 20x
   faster with the same optimum. Both banded kernels: ``banded_dp`` (the whole
   manifold in memory) and the planner's own ``search.full_search`` (streamed
   by blocks, its node costs inside the timed call; a wrist branch with no
   feasible node gets no edges).
3. The whole plan (course + manifold + DP + refinement + time
   parameterization) of the default course; target: under 1 s on 2 cores.
4. Scaling with the grid (issue 14): DP time, peak traced memory, route cost
   and lay-up time for psi_samples 360 .. 2880, coarse-to-fine search and
   (up to --full-max) the full grid; target: DP time <= 2.2x per doubling
   from 720 to 2880.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import statistics
import time
import tracemalloc
from collections.abc import Callable
from typing import Any

import numpy as np

from afpsim.config import Config
from afpsim.machine import machine_for
from afpsim.paths import course_for
from afpsim.planning.dense import dense_ladder_dp
from afpsim.planning.diagnose import feasible_nodes
from afpsim.planning.manifold import N_SLOTS, ClosedFormIK
from afpsim.planning.planner import (
    cost_weights,
    course_poses,
    dp_stages,
    plan_course,
    psi_grid,
    search_problem,
)
from afpsim.planning.search import Grid, full_search
from afpsim.planning.selection import banded_dp, node_costs


def best_of(fn: Callable[[], Any], repeat: int) -> tuple[float, float, Any]:
    """(best, median) wall time [s] of ``repeat`` calls after one warm-up, and the last result."""
    result = fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times), result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--full-max", type=int, default=1440, help="largest grid the full search is timed on")
    parser.add_argument("--only-scaling", action="store_true", help="section 4 only")
    args = parser.parse_args()
    if args.only_scaling:
        scaling(args.repeat, args.full_max)
        return
    cfg = Config()
    machine = machine_for(cfg)
    course = course_for(cfg)
    T = course_poses(course)
    grid = psi_grid(cfg.plan.psi_samples)
    ik = ClosedFormIK(machine)
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"python {platform.python_version()}, numpy {np.__version__}"
    )

    # 1. manifold vs writing an array of the same size
    t_man, t_man_med, (sol, feasible) = best_of(lambda: ik.manifold(T, grid), args.repeat)
    nbytes = sol.gantry.nbytes + sol.wrist.nbytes + sol.sin_theta6.nbytes + feasible.nbytes
    t_write, t_write_med, _ = best_of(lambda: np.full(nbytes // 8, 1.0), args.repeat)
    print(
        f"\n1. whole-course manifold: {course.n_samples} poses x {grid.size} angles x 6 slots "
        f"({nbytes / 1e6:.1f} MB out)"
    )
    print(f"   manifold      best {t_man * 1e3:7.1f} ms   median {t_man_med * 1e3:7.1f} ms")
    print(f"   numpy write   best {t_write * 1e3:7.1f} ms   median {t_write_med * 1e3:7.1f} ms")
    print(f"   ratio (best)  {t_man / t_write:.2f}x   (median {t_man_med / t_write_med:.2f}x)   target <= 3x")
    # the manifold it encodes: every joint of every slot at every (pose, psi), as a plain float64 array
    full = course.n_samples * grid.size * N_SLOTS * 7
    t_full, t_full_med, _ = best_of(lambda: np.full(full, 1.0), args.repeat)
    print(
        f"   numpy write of the expanded manifold (N x M x 6 slots x 7 joints, {full * 8 / 1e6:.0f} MB): "
        f"best {t_full * 1e3:.1f} ms, median {t_full_med * 1e3:.1f} ms -> ratio {t_man / t_full:.2f}x"
    )

    # 2. banded vs dense DP on one instance
    small_grid = psi_grid(180)
    stages = dp_stages(course, small_grid, machine.velocity_limits[0], cfg.process.layup_speed_m_s, 1)[:100]
    s_sol, s_feas = ik.manifold(T[stages], small_grid)
    s_feas = feasible_nodes(s_sol, s_feas, cfg.plan.min_sin_theta6)
    s_node = node_costs(s_sol, s_feas, cost_weights(cfg, machine))
    dt = np.diff(course.arc_length[stages]) / cfg.process.layup_speed_m_s
    v, w = machine.velocity_limits, machine.cost_weights
    t_band, _, banded = best_of(lambda: banded_dp(s_sol, s_node, dt, v, w), args.repeat)
    t_dense, _, dense = best_of(lambda: dense_ladder_dp(s_sol, s_node, dt, v, w), 1)
    print(
        f"\n2. DP on {len(stages)} stages x {small_grid.size} angles x 6 slots (default course, every "
        f"{int(stages[1] - stages[0])}th sample)"
    )
    print(f"   banded DP     {t_band * 1e3:9.1f} ms   cost {banded.cost:.12g}")
    print(f"   dense ladder  {t_dense * 1e3:9.1f} ms   cost {dense.cost:.12g}")
    same = abs(banded.cost - dense.cost) <= 1e-9 * abs(dense.cost)
    print(f"   speed-up {t_dense / t_band:.0f}x   same optimum: {same}   target >= 20x")
    # the planner's own banded kernel (streamed by blocks, its node costs computed inside the timed call)
    problem = search_problem(dataclasses.replace(cfg, plan=dataclasses.replace(cfg.plan, time_weight=0.0)), machine)
    t_stream, _, streamed = best_of(lambda: full_search(problem, T[stages], Grid(small_grid.size), dt), args.repeat)
    assert streamed is not None
    same_route = bool(np.array_equal(streamed.j, banded.j) and np.array_equal(streamed.slot, banded.slot))
    print(
        f"   streamed DP   {t_stream * 1e3:9.1f} ms   cost {streamed.cost:.12g}   (the planner's kernel, "
        f"search.full_search, node costs included; same route as banded: {same_route})"
    )
    print(f"   speed-up {t_dense / t_stream:.0f}x   target >= 20x")

    # 3. whole plan
    t0 = time.perf_counter()
    first = plan_course(cfg, machine)
    t_first = time.perf_counter() - t0
    t_plan, t_plan_med, plan = best_of(lambda: plan_course(cfg, machine), args.repeat)
    print(f"\n3. whole plan of the default course ({course.n_samples} samples, M = {grid.size})")
    print(f"   first call {t_first:.3f} s, then best {t_plan:.3f} s, median {t_plan_med:.3f} s   target < 1 s")
    stages_t = {k: round(v * 1e3, 1) for k, v in plan.report["timings"].items()}
    print(f"   stages [ms]: {stages_t}")
    del first
    scaling(args.repeat, args.full_max)


def scaling(repeat: int, full_max: int) -> None:
    """Section 4: the search on grids of 360 .. 2880 samples, side by side in one run."""
    cfg = Config()
    machine = machine_for(cfg)
    course = course_for(cfg)
    print(f"\n4. scaling on the default course ({course.n_samples} samples); DP = search incl. its closed forms")
    print("   search          M     stages  DP best [s]  DP ratio  peak [MB]  route cost    lay-up [s]")
    for search in ("coarse_to_fine", "full"):
        prev = None
        for M in (360, 720, 1440, 2880):
            if search == "full" and M > full_max:
                continue
            c = dataclasses.replace(cfg, plan=dataclasses.replace(cfg.plan, psi_samples=M, search=search))
            plan = plan_course(c, machine, course)
            dp = min(plan_course(c, machine, course).report["timings"]["dp_s"] for _ in range(max(1, repeat // 2)))
            tracemalloc.start()
            plan_course(c, machine, course)
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
            r = plan.report
            ratio = f"{dp / prev:8.2f}x" if prev else "        -"
            print(
                f"   {search:14s} {M:5d}  {r['dp_stages']:6d}  {dp:11.4f}  {ratio}  {peak / 1e6:9.1f}  "
                f"{r['route_cost']:10.6f}  {r['layup_time_s']:10.4f}"
            )
            prev = dp
    print("   target: coarse_to_fine DP ratio <= 2.2x per doubling from 720 to 2880")


if __name__ == "__main__":
    main()
