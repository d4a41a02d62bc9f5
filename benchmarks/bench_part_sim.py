"""Time the part simulation with the crowned roller contact and with the flat one, side by side.

(:func:`afpsim.sim.part.simulate_part`).

Run: ``python benchmarks/bench_part_sim.py [--courses N] [--repeat R]``. Plans a
small part (the first N courses of a +45 deg and a 90 deg ply, N = 5 by default)
once, then simulates its program R times with each roller in turn in one process:
the scene's crowned roller (an ellipsoid) and the same scene with the roller as
the flat rigid cylinder it was before. Prints the real-time factor (simulated time
over the wall time of feedforward and stepping) and the worst in-plane and
tool-axis errors of each. The target is 20x real time.
"""

from __future__ import annotations

import argparse
import os
import platform

import mujoco

from afpsim.app.executors import executor
from afpsim.app.part_plan import first_courses, part_machine, plan_part, transit_limits, with_part_machine
from afpsim.config import Config, PartConfig
from afpsim.contracts import ROLLER_GEOM
from afpsim.layup import build_plies
from afpsim.planning.part_program import build_part_program
from afpsim.scene import build_spec, make_assets
from afpsim.sim.part import simulate_part

TARGET_RTF = 20.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--courses", type=int, default=5, help="first courses of each ply")
    parser.add_argument("--repeat", type=int, default=2, help="simulations per roller (alternating)")
    args = parser.parse_args()

    cfg = with_part_machine(Config(part=PartConfig(plies_deg=(45.0, 90.0), executor="serial")))
    plies = tuple(first_courses(p, args.courses) for p in build_plies(cfg))
    with executor("serial") as run:
        plan = plan_part(cfg, plies, run)
    machine = part_machine(cfg)
    assets = make_assets(cfg)
    program = build_part_program(
        machine, assets.duct, plan.sequences, transit_limits(cfg, machine), cfg.scene.timestep_s
    )
    models = {}
    for name in ("crowned", "flat"):
        spec = build_spec(cfg, machine, assets)
        if name == "flat":
            roller = spec.geom(ROLLER_GEOM)
            roller.type = mujoco.mjtGeom.mjGEOM_CYLINDER
            roller.size = [machine.tool.roller_radius, 0.5 * machine.tool.roller_width, 0.0]
        models[name] = spec.compile()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, mujoco {mujoco.__version__}")
    print(f"part: {len(program.layups)} lay-up segments, {program.t[-1] - program.t[0]:.1f} s")
    for _ in range(args.repeat):
        for name, model in models.items():
            r = simulate_part(model, machine, program, plies, cfg, duct=assets.duct).report()
            rtf = r["real_time_factor"]
            print(
                f"{name:8s} real-time factor {rtf:5.1f} x ({'meets' if rtf >= TARGET_RTF else 'MISSES'} "
                f"{TARGET_RTF:g}x; {r['sim_time_s']:.1f} s in {r['wall_time_s']:.2f} s), "
                f"max in-plane {r['max_in_plane_err_mm']:.4f} mm, tool axis {r['max_tool_axis_err_deg']:.4f} deg"
            )


if __name__ == "__main__":
    main()
