"""The parameterized self-motion manifold against mink differential IK on one course.

    python examples/manifold_vs_mink.py [--config FILE]

Both plans are measured the same way: pose error of afpsim's forward
kinematics against the desired poses, lay-up time and plan time.
"""

from __future__ import annotations

import argparse
import time

import afpsim


def main(argv: list[str] | None = None) -> dict[str, dict[str, float | bool]]:
    parser = argparse.ArgumentParser(description="Manifold planner vs mink on one course.")
    parser.add_argument("--config", help="TOML configuration (default: the embedded demo)")
    args = parser.parse_args(argv)
    cfg = afpsim.load_config(args.config)
    machine = afpsim.machine_for(cfg)
    course = afpsim.course_for(cfg)
    rows: dict[str, dict[str, float | bool]] = {}
    for name, planner in (("manifold", afpsim.plan_course), ("mink", afpsim.plan_course_mink)):
        t0 = time.perf_counter()
        try:
            plan = planner(cfg, machine, course)
        except afpsim.InfeasiblePathError as exc:
            rows[name] = {"ok": False, "plan_time_s": time.perf_counter() - t0}
            print(f"{name:>8}: infeasible at {exc.interval_m} m, blocked by {', '.join(exc.blockers) or '?'}")
            continue
        m = plan.metrics
        rows[name] = {
            "ok": True,
            "plan_time_s": time.perf_counter() - t0,
            "max_pos_err_mm": m.max_pos_err_mm,
            "layup_time_s": m.layup_time_s,
        }
        print(
            f"{name:>8}: plan {rows[name]['plan_time_s']:.3f} s, pose error {m.max_pos_err_mm:.2e} mm, "
            f"lay-up {m.layup_time_s:.3f} s"
        )
    return rows


if __name__ == "__main__":
    main()
