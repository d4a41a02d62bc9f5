"""Plan a fan of courses (several start angles) as a batch on a process pool.

    python examples/batch.py [--config FILE] [--workers N]

Planning is a pure function of the configuration, so the batch gives the
same plans serially, on a pool or on any executor's map.
"""

from __future__ import annotations

import argparse
import dataclasses

import afpsim


def main(argv: list[str] | None = None) -> list[afpsim.BatchResult]:
    parser = argparse.ArgumentParser(description="Plan several courses as a batch.")
    parser.add_argument("--config", help="TOML configuration (default: the embedded demo)")
    parser.add_argument("--workers", type=int, default=2, help="process-pool size")
    parser.add_argument("--angles", type=float, nargs="+", default=[-175.0, -90.0, 0.0, 90.0], help="phi0 [deg]")
    args = parser.parse_args(argv)
    base = afpsim.load_config(args.config)
    configs = [dataclasses.replace(base, course=dataclasses.replace(base.course, phi0_deg=a)) for a in args.angles]
    results = afpsim.plan_batch(configs, workers=args.workers)
    for angle, result in zip(args.angles, results, strict=True):
        if result.ok and result.report is not None:
            print(f"phi0 {angle:+7.1f} deg: lay-up {result.report['layup_time_s']:.3f} s")
        else:
            print(f"phi0 {angle:+7.1f} deg: not planned ({', '.join(result.blockers) or result.error})")
    return results


if __name__ == "__main__":
    main()
