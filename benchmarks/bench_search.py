"""Coarse-to-fine search against the full grid on every course of the bench suite (issue 14).

    python benchmarks/bench_search.py [--quick] [--psi-samples 720]

For every course: the route cost, lay-up time and DP time of ``plan.search =
"coarse_to_fine"`` (the default) and ``"full"`` (every sample of the grid, the
exact optimum on the grid), and the relative loss of the coarse-to-fine route.
Run on one machine in one process, side by side.
"""

from __future__ import annotations

import argparse
import dataclasses
import warnings

from afpsim.app.bench.suite import suite
from afpsim.config import Config
from afpsim.errors import InfeasiblePathError
from afpsim.machine import machine_for
from afpsim.paths import SteeringRadiusWarning, course_for
from afpsim.planning.planner import plan_course


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the quick suite")
    parser.add_argument("--psi-samples", type=int, default=720)
    args = parser.parse_args()
    base = Config()
    base = dataclasses.replace(base, plan=dataclasses.replace(base.plan, psi_samples=args.psi_samples))
    print(f"psi_samples = {args.psi_samples}; cost = route cost, loss = coarse_to_fine / full - 1")
    print("| course | cost c2f | cost full | loss | lay-up c2f [s] | lay-up full [s] | DP c2f [s] | DP full [s] |")
    print("|---|---|---|---|---|---|---|---|")
    losses = []
    warnings.simplefilter("ignore", SteeringRadiusWarning)
    for case in suite(base, args.quick):
        cfg = case.config(base)
        machine, course = machine_for(cfg), course_for(cfg)
        out = {}
        for search in ("coarse_to_fine", "full"):
            c = dataclasses.replace(cfg, plan=dataclasses.replace(cfg.plan, search=search))
            try:
                out[search] = plan_course(c, machine, course)
            except InfeasiblePathError:
                out[search] = None
        a, b = out["coarse_to_fine"], out["full"]
        if a is None or b is None:
            print(f"| {case.name} | {'-' if a is None else 'ok'} | {'-' if b is None else 'ok'} | - | | | | |")
            continue
        loss = a.route.cost / b.route.cost - 1.0
        losses.append((loss, case.name))
        print(
            f"| {case.name} | {a.route.cost:.6f} | {b.route.cost:.6f} | {loss:+.2e} | {a.trajectory.duration:.4f} "
            f"| {b.trajectory.duration:.4f} | {a.report['timings']['dp_s']:.4f} | {b.report['timings']['dp_s']:.4f} |"
        )
    worst = max(losses) if losses else None
    same = sum(1 for loss, _ in losses if abs(loss) <= 1e-9)
    print(f"\nsame optimum (|loss| <= 1e-9) on {same}/{len(losses)} courses; largest loss {worst}")


if __name__ == "__main__":
    main()
