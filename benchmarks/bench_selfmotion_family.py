"""The paper's Fig. 3 / Fig. 4 family over r and the check of its printed end-effector form.

    python benchmarks/bench_selfmotion_family.py [--a0 0.1] [--axis-angle 60] [--samples 10000]

Prints each curve's r, elbow angle theta1, circle half-angle alpha and pattern,
the pattern switch by bisection on the FK's elbow circle and in closed form
(and their difference), and the printed form r = r1 + r2 against the FK on
random configurations (docs/selfmotion_family.md).
"""

from __future__ import annotations

import argparse
import dataclasses

from afpsim.machine import load_machine
from afpsim.planning.selfmotion_family import FamilySettings, check_printed_form, selfmotion_family


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--a0", type=float, default=0.1, help="a0 [m] (default 0.1)")
    parser.add_argument("--axis-angle", type=float, default=60.0, help="beta [deg] (default 60)")
    parser.add_argument("--samples", type=int, default=10_000, help="random configurations (default 10000)")
    args = parser.parse_args()
    m = load_machine()
    m = dataclasses.replace(m, joints=(dataclasses.replace(m.joints[0], a_prev=args.a0), *m.joints[1:]))
    fam = selfmotion_family(m, FamilySettings(axis_angle_deg=args.axis_angle))
    print(
        f"a0 = {fam.a0_m:g} m, a3 = {fam.a3_m:g} m, r = {fam.r_min_m:g}..{fam.r_max_m:g} m, "
        f"beta = {args.axis_angle:g} deg"
    )
    print("| r [m] | theta1 [deg] | alpha [deg] | pattern | max |FK - P| [m] |")
    print("|---|---|---|---|---|")
    for c in fam.curves:
        print(f"| {c.r_m:.4f} | {c.theta1_deg:.3f} | {c.alpha_deg:.3f} | {c.pattern} | {c.fk_max_error_m:.1e} |")
    sw = fam.switch
    print(f"switch, bisection:   {[f'{x:.15f}' for x in sw.numerical_m]} (brackets {sw.brackets_m})")
    print(f"switch, closed form: {[f'{x:.15f}' for x in sw.closed_form_m]} {sw.no_closed_form_reason or ''}")
    print(f"largest difference: {sw.max_difference_m}")
    chk = check_printed_form(m, fam.a0_m, samples=args.samples)
    print(
        f"printed form vs FK over {chk.samples} configurations: max {chk.max_printed_minus_fk_m:.4f} m "
        f"(best frame {chk.max_printed_minus_fk_best_frame_m:.4f} m); "
        f"corrected form {chk.max_corrected_minus_fk_m:.1e} m"
    )
    print(f"verdict: {chk.verdict}")


if __name__ == "__main__":
    main()
