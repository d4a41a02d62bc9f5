"""The manifold plans of the bench suite, written and compared across checkouts (same route after a speed-up).

    python benchmarks/bench_routes.py --out routes.json [--against other.json]

Plans every course of the bench suite with the default configuration and
writes, per course, the route (grid sample, slot and turns per stage), its
cost, the lay-up time, the clearance minimum and its body, the topology's
largest component count and the tightest pose. ``--against`` compares with a
file written by another checkout (``/path/to/checkout/.venv/bin/python
benchmarks/bench_routes.py --out other.json``) and lists every course whose
route, lay-up (1e-9 s), clearance (1e-6 mm) or report differs; exit 1 if any.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from typing import Any

from afpsim.app.bench.suite import suite
from afpsim.config import Config
from afpsim.errors import InfeasiblePathError
from afpsim.machine import machine_for
from afpsim.paths import course_for
from afpsim.planning.planner import plan_course


def plans() -> dict[str, dict[str, Any]]:
    """Per course of the suite: its route and what the report says of it."""
    base = Config()
    out: dict[str, dict[str, Any]] = {}
    for case in suite(base):
        cfg = case.config(base)
        machine, course = machine_for(cfg), course_for(cfg)
        try:
            plan = plan_course(cfg, machine, course)
        except InfeasiblePathError as exc:
            out[case.name] = {"error": exc.summary}
            continue
        route, report = plan.route, plan.report
        assert route is not None
        out[case.name] = {
            "j": route.j.tolist(),
            "slot": route.slot.tolist(),
            "turns": route.turns.tolist(),
            "cost": route.cost,
            "layup_s": float(plan.trajectory.duration),
            "clearance_mm": report["clearance"]["min_clearance_mm"],
            "clearance_body": report["clearance"]["body"],
            "components_max": report["topology"]["components_max"],
            "tightest_pose": report["tightest_pose"]["index"],
        }
    return out


def differences(a: dict[str, dict[str, Any]], b: dict[str, dict[str, Any]]) -> list[str]:
    """One line per course whose plan differs between ``a`` and ``b``."""
    lines = []
    for name in sorted(set(a) | set(b)):
        x, y = a.get(name, {}), b.get(name, {})
        if "error" in x or "error" in y or not x or not y:
            if x.get("error") != y.get("error") or not x or not y:
                lines.append(f"{name}: {x.get('error', 'planned')} vs {y.get('error', 'planned')}")
            continue
        why = [k for k in ("j", "slot", "turns", "clearance_body", "components_max", "tightest_pose") if x[k] != y[k]]
        if abs(x["layup_s"] - y["layup_s"]) > 1e-9:
            why.append(f"layup {x['layup_s']:.9f} vs {y['layup_s']:.9f} s")
        if abs(x["clearance_mm"] - y["clearance_mm"]) > 1e-6:
            why.append(f"clearance {x['clearance_mm']:.6f} vs {y['clearance_mm']:.6f} mm")
        if why:
            lines.append(f"{name}: " + ", ".join(why) + f" (cost {x['cost']!r} vs {y['cost']!r})")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="JSON file to write")
    parser.add_argument("--against", help="JSON file of another checkout to compare with")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    mine = plans()
    with open(args.out, "w", encoding="utf-8") as f:
        json.dump(mine, f)
    print(f"{len(mine)} courses written to {args.out}")
    if args.against:
        with open(args.against, encoding="utf-8") as f:
            other = json.load(f)
        lines = differences(other, mine)
        worst = max(
            (abs(other[k]["cost"] - mine[k]["cost"]) for k in mine if "cost" in mine[k] and "cost" in other.get(k, {})),
            default=0.0,
        )
        print("\n".join(lines) or f"same plans on all {len(mine)} courses (largest route cost difference {worst:.3g})")
        sys.exit(1 if lines else 0)


if __name__ == "__main__":
    main()
