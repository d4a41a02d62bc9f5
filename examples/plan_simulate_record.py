"""Plan a course through the manifold, simulate it in MuJoCo and write a rerun recording.

python examples/plan_simulate_record.py [--config FILE] [--out recording.rrd]
"""

from __future__ import annotations

import argparse

import afpsim


def main(argv: list[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description="Plan, simulate and record one course.")
    parser.add_argument("--config", help="TOML configuration (default: the embedded demo)")
    parser.add_argument("--out", default="recording.rrd", help="rerun recording to write")
    args = parser.parse_args(argv)
    cfg = afpsim.load_config(args.config)
    machine = afpsim.machine_for(cfg)
    plan = afpsim.plan_course(cfg, machine)
    print(f"planned: lay-up {plan.metrics.layup_time_s:.2f} s, pose error {plan.metrics.max_pos_err_mm:.1e} mm")

    model, assets = afpsim.build_model(cfg, machine)
    result = afpsim.simulate(model, machine, plan.trajectory, cfg, duct=assets.duct)
    sim = afpsim.sim_metrics(result)
    print(f"simulated: in-plane error {sim['max_in_plane_err_mm']:.4f} mm, force {sim['force_n']['mean']:.0f} N")

    afpsim.write_recording(args.out, model, assets.mesh_stl, plan.course, result, plan.trajectory.t_waypoints)
    print(f"wrote {args.out}; open it with `rerun {args.out}`")
    return {"layup_time_s": plan.metrics.layup_time_s, "max_in_plane_err_mm": sim["max_in_plane_err_mm"]}


if __name__ == "__main__":
    main()
