"""Parameterized self-motion manifold vs the numerical baselines on the benchmark suite.

Run: ``python benchmarks/ik_compare.py --out DIR [--quick] [--simulate] [--repeats N] [--config FILE]``
(the same as ``afpsim bench --out DIR``). Writes bench.json, bench.md and
bench.png into DIR and prints the table; see :mod:`afpsim.app.bench` for the suite,
the metrics and the targets.
"""

from __future__ import annotations

import argparse
import sys

from afpsim.app.bench import bench_table, method_table, run_bench, summary
from afpsim.config import load_config
from afpsim.errors import ConfigError


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench", metavar="DIR", help="output folder (default: bench)")
    parser.add_argument("--quick", action="store_true", help="the tiny suite the tests run")
    parser.add_argument("--simulate", action="store_true", help="also simulate each plan (needs afpsim.sim.simulate)")
    parser.add_argument("--config", metavar="FILE", help="TOML base configuration")
    parser.add_argument("--repeats", type=int, default=None, help="timed runs per planner and course (default 3)")
    args = parser.parse_args()
    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        print(f"ik_compare: error: {exc}", file=sys.stderr)
        return 2
    records = run_bench(cfg, args.out, quick=args.quick, quiet=False, simulate=args.simulate, repeats=args.repeats)
    print(bench_table(records))
    print()
    print(method_table(records))
    s = summary(records)
    print(
        f"\nsuccess: manifold {s['manifold_success']}/{s['courses']}, mink {s['mink_success']}/{s['courses']}; "
        f"plan time mink/manifold {s['plan_time_ratio_total']:.3f} (total)"
    )
    for name, (met, text) in s["targets"].items():
        print(f"{'met   ' if met else 'MISSED'} {name}: {text}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
