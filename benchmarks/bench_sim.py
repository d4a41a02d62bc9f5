"""Time the MuJoCo placement simulation (afpsim.sim.simulate.simulate) on the default course.

Run: ``python benchmarks/bench_sim.py [--repeat N]``. Plans the default course
once, then simulates it N times (after one warm-up) and prints the best
real-time factor (simulated time / wall time of feedforward plus stepping),
the split between the inverse-dynamics feedforward and the stepping, and the
cost of one control step. The simulation is
single-threaded; the target is 20x real time on a 2-core machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import mujoco
import numpy as np

from afpsim.config import Config
from afpsim.machine import machine_for
from afpsim.planning.planner import plan_course
from afpsim.scene import build_model, make_assets
from afpsim.sim.program import build_program, feedforward
from afpsim.sim.simulate import sim_metrics, simulate

TARGET_RTF = 20.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="timed simulations (best is reported)")
    args = parser.parse_args()

    cfg = Config()
    machine = machine_for(cfg)
    plan = plan_course(cfg, machine)
    assets = make_assets(cfg)
    model, _ = build_model(cfg, machine, assets)
    simulate(model, machine, plan.trajectory, cfg, duct=assets.duct)

    best = None
    for _ in range(args.repeat):
        result = simulate(model, machine, plan.trajectory, cfg, duct=assets.duct)
        if best is None or result.wall_time_s < best.wall_time_s:
            best = result
    assert best is not None
    program = build_program(plan.trajectory, machine, cfg, model.opt.timestep)
    t0 = time.perf_counter()
    feedforward(model, program, cfg.process.compaction_force_n, cfg.sim.compaction_stroke_m)
    ff_s = time.perf_counter() - t0

    m = sim_metrics(best)
    steps = best.t.size
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, mujoco {mujoco.__version__}")
    print(f"default course: {plan.course.length_m:.3f} m, lay-up {plan.trajectory.duration:.2f} s")
    print(f"simulated {best.sim_time_s:.3f} s in {steps} steps of {model.opt.timestep * 1e3:g} ms")
    print(f"best wall time      {best.wall_time_s:8.3f} s  ({best.wall_time_s / steps * 1e6:6.1f} us per step)")
    print(f"  feedforward       {ff_s:8.3f} s  ({ff_s / steps * 1e6:6.1f} us per step)")
    step_s = best.wall_time_s - ff_s
    print(f"  stepping          {step_s:8.3f} s  ({step_s / steps * 1e6:6.1f} us per step)")
    print(f"roller in contact   {100 * np.mean(best.in_contact):.0f} % of the steps")
    rtf = best.sim_time_s / best.wall_time_s
    verdict = "meets" if rtf >= TARGET_RTF else "MISSES"
    print(
        f"real-time factor    {rtf:8.1f} x, {verdict} the {TARGET_RTF:g}x target "
        f"(max in-plane error {m['max_in_plane_err_mm']:.4f} mm)"
    )


if __name__ == "__main__":
    main()
