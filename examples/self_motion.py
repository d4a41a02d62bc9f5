"""The self-motion of one course pose: every joint as a closed-form function of the mandrel angle.

    python examples/self_motion.py [--config FILE] [--pose K]

Prints, per solution slot (wrist branch x wrist3 wrap), the mandrel-angle
intervals where every joint is inside its limits: the paper's Fig. 4 as text.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

import afpsim


def main(argv: list[str] | None = None) -> dict[int, list[tuple[float, float]]]:
    parser = argparse.ArgumentParser(description="The self-motion manifold of one course pose.")
    parser.add_argument("--config", help="TOML configuration (default: the embedded demo)")
    parser.add_argument("--pose", type=int, default=0, help="course sample index")
    args = parser.parse_args(argv)
    cfg = afpsim.load_config(args.config)
    machine = afpsim.machine_for(cfg)
    course = afpsim.course_for(cfg)
    T = afpsim.course_poses(course)[args.pose : args.pose + 1]
    psi = afpsim.psi_grid(cfg.plan.psi_samples)
    solutions, feasible = afpsim.ClosedFormIK(machine).manifold(T, psi)
    intervals: dict[int, list[tuple[float, float]]] = {}
    for slot in range(feasible.shape[0]):
        ok = feasible[slot, 0]
        edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(int), [0]])))
        runs = [(math.degrees(psi[a]), math.degrees(psi[b - 1])) for a, b in zip(edges[::2], edges[1::2], strict=True)]
        intervals[slot] = runs
        text = ", ".join(f"{a:.1f}..{b:.1f}" for a, b in runs) or "none"
        print(f"slot {slot} (branch {'+-'[slot // 3]}): feasible psi [deg] {text}")
    print(f"|sin theta6| along the self-motion: {solutions.sin_theta6.min():.3f}..{solutions.sin_theta6.max():.3f}")
    return intervals


if __name__ == "__main__":
    main()
