"""A desired course on the S-inlet: length, fiber angle and steering radius.

python examples/course.py [--config FILE]
"""

from __future__ import annotations

import argparse
import math

import afpsim


def main(argv: list[str] | None = None) -> dict[str, float]:
    args = _args(argv)
    cfg = afpsim.load_config(args.config)
    course = afpsim.course_for(cfg)
    alpha = [math.degrees(a) for a in (course.alpha.min(), course.alpha.max())]
    facts = {
        "length_m": course.length_m,
        "samples": course.n_samples,
        "alpha_min_deg": alpha[0],
        "alpha_max_deg": alpha[1],
        "min_steering_radius_m": course.min_radius_m,
        "band_width_mm": course.width_m * 1e3,
    }
    for key, value in facts.items():
        print(f"{key:>22}: {value:.4g}")
    if course.violations:
        print(f"steering radius below the minimum on {len(course.violations)} interval(s)")
    return facts


def _args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description="A desired course on the S-inlet mandrel.")
    parser.add_argument("--config", help="TOML configuration (default: the embedded demo)")
    return parser.parse_args(argv)


if __name__ == "__main__":
    main()
