"""Time course generation (afpsim.paths.generate_course) on the default mandrel.

Run: ``python benchmarks/bench_paths.py [--repeat N]``. Prints, per course, the
sample count, the length and the best wall time of N runs after one warm-up.
Target: well under 0.1 s for the default course (1-2 thousand samples).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
import warnings

from afpsim.config import Config, CourseConfig
from afpsim.mandrel import SDuct
from afpsim.paths import SteeringRadiusWarning, generate_course

TARGET_S = 0.1


def _cases(base: CourseConfig) -> list[tuple[str, CourseConfig]]:
    return [
        ("default (constant 45 deg)", base),
        ("geodesic 45 deg", dataclasses.replace(base, kind="geodesic")),
        ("constant 75 deg", dataclasses.replace(base, alpha_deg=75.0)),
        ("hoop, 1 turn", dataclasses.replace(base, alpha_deg=90.0, s0_m=0.7, turns=1.0)),
        ("default at 0.5 mm spacing", dataclasses.replace(base, spacing_m=0.0005)),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=20, help="timed runs per course (best is reported)")
    args = parser.parse_args()

    cfg = Config()
    duct = SDuct.from_config(cfg.mandrel)
    print(f"{'course':<28} {'samples':>8} {'length [m]':>11} {'best [ms]':>10} {'per sample [us]':>16}")
    default_best = 0.0
    for name, course in _cases(cfg.course):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SteeringRadiusWarning)
            result = generate_course(duct, course, cfg.process)
            times = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                generate_course(duct, course, cfg.process)
                times.append(time.perf_counter() - t0)
        best = min(times)
        if course == cfg.course:
            default_best = best
        print(
            f"{name:<28} {result.n_samples:>8d} {result.length_m:>11.4f} {best * 1e3:>10.2f} "
            f"{best / result.n_samples * 1e6:>16.2f}"
        )
    verdict = "meets" if default_best < TARGET_S else "MISSES"
    print(f"default course: {default_best * 1e3:.2f} ms, {verdict} the {TARGET_S * 1e3:.0f} ms target")


if __name__ == "__main__":
    main()
