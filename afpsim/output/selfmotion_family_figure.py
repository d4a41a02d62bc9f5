"""``selfmotion_family.png``: the paper's Fig. 3 (the two patterns) and Fig. 4 (the family over r).

A pure function of a :class:`afpsim.planning.selfmotion_family.SelfMotionFamily`
and the machine that made it: the schematic's circles are rebuilt from the
family's own curves through :func:`afpsim.planning.selfmotion_family.wrist_rotation`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure

from afpsim.machine import Machine
from afpsim.output.figures import _save
from afpsim.planning.selfmotion_family import FamilyCurve, SelfMotionFamily, wrist_rotation


def _schematic(ax: Any, machine: Machine, fam: SelfMotionFamily, curve: FamilyCurve, title: str) -> None:
    """Fig. 3: shoulder, first joint axis, SP, the elbow circle and one arm pose, in frame 4 [m]."""
    th = np.radians(np.column_stack([curve.theta5_deg, curve.theta6_deg, curve.theta7_deg]))
    R = wrist_rotation(machine, th)
    elbow = fam.a0_m * R[:, :, 0]
    u = np.array(fam.sp_direction_frame4)
    axis = np.array(fam.axis_frame4)
    P = curve.r_m * u
    L = fam.r_max_m
    ax.plot(*np.stack([-L * axis, L * axis], 1), "k-.", lw=1.0, label="first joint axis (x_W)")
    ax.plot(*np.stack([np.zeros(3), P], 1), "k:", lw=1.0, label="SP (axis r)")
    loop = np.vstack([elbow, elbow[:1]])
    ax.plot(loop[:, 0], loop[:, 1], loop[:, 2], "-", color="tab:blue", lw=1.6, label="elbow circle")
    k = len(elbow) // 3
    arm = np.vstack([np.zeros(3), elbow[k], P])
    ax.plot(arm[:, 0], arm[:, 1], arm[:, 2], "o-", color="tab:orange", lw=2.0, ms=3, label="arm a0, a3")
    X = fam.a0_m * axis
    ax.scatter(*X, color="tab:red", s=25, label="axis point X")
    ax.scatter(0, 0, 0, color="k", s=20)
    for setter in ("set_xlim", "set_ylim", "set_zlim"):
        getattr(ax, setter)(-0.6 * L, 0.6 * L)
    ax.set_box_aspect((1, 1, 1))
    ax.set_title(title, fontsize=8)
    ax.tick_params(labelsize=6)
    ax.legend(fontsize=5.5, loc="upper left")


def plot_selfmotion_family(fam: SelfMotionFamily, machine: Machine, path: str | Path) -> None:
    """Top: one curve of each pattern drawn as Fig. 3; middle: theta5..7 against psi for every r (Fig. 4);
    bottom: theta1 and the switch function against r with the switch of both methods.

    Args:
        fam: The family.
        machine: The machine of the family (its wrist gives the elbow positions).
        path: Target PNG, written atomically.
    """
    fig = Figure(figsize=(13, 11))
    gs = fig.add_gridspec(3, 3, height_ratios=[1.1, 1, 0.8])
    by_pattern = {p: [c for c in fam.curves if c.pattern == p] for p in ("a", "b")}
    picks = [
        ("a", "(a) no intersection: X outside the circle's cap"),
        ("b", "(b) the circle has swept past X"),
    ]
    for col, (p, text) in enumerate(picks):
        ax3 = fig.add_subplot(gs[0, col], projection="3d")
        cands = [c for c in by_pattern[p] if 0.0 < c.alpha_deg < 180.0] or by_pattern[p]
        if cands:
            c = cands[len(cands) // 2]
            _schematic(
                ax3, machine, fam, c, f"Fig. 3{text[1]}: r = {c.r_m:.4f} m, alpha = {c.alpha_deg:.1f} deg\n{text}"
            )
    ax = fig.add_subplot(gs[0, 2])
    r = np.array([c.r_m for c in fam.curves])
    ax.plot(r, [c.theta1_deg for c in fam.curves], "o-", color="tab:green", label="theta1 (elbow) [deg]")
    ax.plot(r, [c.alpha_deg for c in fam.curves], "s-", color="tab:blue", label="alpha (circle half-angle) [deg]")
    ax.axhline(fam.axis_angle_deg, color="tab:red", ls="--", lw=1.0, label=f"beta = {fam.axis_angle_deg:g} deg")
    for x in fam.switch.numerical_m:
        ax.axvline(x, color="k", lw=0.8)
    ax.set_xlabel("effective distance r [m]", fontsize=8)
    ax.legend(fontsize=6)
    ax.grid(alpha=0.3)
    ax.tick_params(labelsize=7)
    cmap = colormaps["viridis"]
    for col, name in enumerate(("theta5_deg", "theta6_deg", "theta7_deg")):
        ax = fig.add_subplot(gs[1, col])
        for k, c in enumerate(fam.curves):
            y = np.array(getattr(c, name), dtype=float)
            y[1:][np.abs(np.diff(y)) > 180] = np.nan
            ax.plot(
                c.psi_deg,
                y,
                "-" if c.pattern == "a" else "--",
                color=cmap(k / max(1, len(fam.curves) - 1)),
                lw=1.3,
                label=f"r = {c.r_m:.3f} ({c.pattern})",
            )
        ax.set_title(f"{name[:-4]} [deg] against the arm angle psi (Fig. 4)", fontsize=8)
        ax.set_xlim(-180, 180)
        ax.set_xticks([-180, -90, 0, 90, 180])
        ax.set_xlabel("psi [deg]", fontsize=8)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
        if col == 2:
            ax.legend(fontsize=5.5, loc="best", title="solid a, dashed b", title_fontsize=6)
    ax = fig.add_subplot(gs[2, :])
    rr = np.linspace(fam.r_min_m, fam.r_max_m, 400)
    beta = math.radians(fam.axis_angle_deg)
    alpha = np.arccos(np.clip((fam.a0_m**2 + rr**2 - fam.a3_m**2) / (2 * fam.a0_m * rr), -1.0, 1.0))
    ax.plot(
        rr, fam.a0_m * (np.cos(beta) - np.cos(alpha)), "-", color="tab:blue", label="g(r) = a0 (cos beta - cos alpha)"
    )
    ax.axhline(0.0, color="k", lw=0.6)
    for x in fam.switch.numerical_m:
        ax.axvline(x, color="tab:red", lw=1.0, label=f"numerical switch r = {x:.9f} m")
    for x in fam.switch.closed_form_m:
        ax.axvline(x, color="k", ls=":", lw=1.4, label=f"closed form r = {x:.9f} m")
    ax.set_xlabel("effective distance r [m]  (pattern b where g > 0)", fontsize=8)
    ax.set_ylabel("g [m]", fontsize=8)
    ax.grid(alpha=0.3)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=6.5)
    diff = fam.switch.max_difference_m
    fig.suptitle(
        f"self-motion family of theta1, theta5, theta6, theta7: a0 = {fam.a0_m:g} m, a3 = {fam.a3_m:g} m, "
        f"r = {fam.r_min_m:g}..{fam.r_max_m:g} m, beta = {fam.axis_angle_deg:g} deg; switch "
        + (", ".join(f"{x:.6f}" for x in fam.switch.numerical_m) or "none")
        + (f" m (both methods within {diff:.1e} m)" if diff is not None else "")
        + f"\nprinted end-effector form vs FK over {fam.printed_form.samples} configurations: "
        f"max {fam.printed_form.max_printed_minus_fk_m:.3f} m "
        f"(corrected form {fam.printed_form.max_corrected_minus_fk_m:.1e} m)",
        fontsize=9,
    )
    fig.tight_layout()
    _save(fig, path, dpi=100)
