"""``selfmotion.png``: the closed-form self-motion of one pose overlaid with the numerical trace (Fig. 4).

A pure function of a :class:`afpsim.planning.selfmotion.SelfMotionComparison`:
nothing is recomputed here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from afpsim.contracts import JOINT_NAMES
from afpsim.output.figures import _pose_curves, _save
from afpsim.planning.selfmotion import REASONS, SelfMotionComparison

_REASON_MARKERS = dict(zip(REASONS, ("v", "X", "D", "s", "|", "o"), strict=False))


def plot_self_motion(cmp: SelfMotionComparison, path: str | Path, *, title: str = "") -> None:
    """Each joint against psi: closed-form curves (faded outside the limits), numerical points on top.

    The numerical points are drawn hollow, thinned to about 400 per panel, so
    the closed-form line shows through. Bottom: |numerical - closed form| per joint at every numerical point (log
    scale) and where each trace stopped, marked by its reason.

    Args:
        cmp: The comparison of one pose.
        path: Target PNG, written atomically.
        title: First line of the figure title.
    """
    deg = np.degrees(cmp.psi)
    scale = [1.0, 1.0, 1.0, 1.0, 180 / np.pi, 180 / np.pi, 180 / np.pi]
    units = ["rad", "m", "m", "m", "deg", "deg", "deg"]
    fig = Figure(figsize=(13, 9.5))
    gs = fig.add_gridspec(3, 3, height_ratios=[1, 1, 0.9])
    order = np.lexsort((cmp.points_slot, cmp.points_index))  # thin the markers evenly along each curve
    psi_pts = np.degrees(cmp.psi[cmp.points_index])
    every = max(1, len(order) // 400)
    lower, upper = cmp.closed_form.lower, cmp.closed_form.upper
    for i, j in enumerate(range(1, 7)):
        ax = fig.add_subplot(gs[i // 3, i % 3])
        for values, ok, style, label, colour in _pose_curves(j, cmp.closed_form, cmp.feasible):
            y = values * scale[j]
            if j >= 4:  # break the line where an angle wraps round
                y[1:][np.abs(np.diff(y)) > 180] = np.nan
            ax.plot(deg, y, style, color=colour, alpha=0.18, lw=1.0)
            ax.plot(deg, np.where(ok, y, np.nan), style, color=colour, lw=1.6, label=f"closed form {label}")
        ax.plot(
            psi_pts[order][::every],
            cmp.points_q[order][::every, j] * scale[j],
            "o",
            mfc="none",
            mec="k",
            mew=0.6,
            ms=3.0,
            label="numerical (LM, locked mandrel)",
        )
        for v in (lower[j] * scale[j], upper[j] * scale[j]):
            ax.axhline(v, color="k", ls="--", lw=0.8)
        ax.set_title(f"{JOINT_NAMES[j]} [{units[j]}]", fontsize=9)
        ax.set_xlim(-180, 180)
        ax.set_xticks([-180, -90, 0, 90, 180])
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        if j == 6:
            ax.legend(fontsize=5.5, loc="best")
    ax = fig.add_subplot(gs[2, :])
    floor = 1e-17
    for j in range(1, 7):
        ax.semilogy(psi_pts, np.maximum(cmp.deviation[:, j], floor), ".", ms=2, label=JOINT_NAMES[j])
    worst = max(float(cmp.deviation[:, 1:].max()) if len(cmp.deviation) else floor, floor)
    for reason in REASONS:
        at = [f.psi_deg for f in cmp.failures if f.reason == reason and f.direction != 0]
        if at:
            ax.plot(at, [worst * 30] * len(at), _REASON_MARKERS[reason], color="tab:red", ms=6, ls="")
            ax.plot([], [], _REASON_MARKERS[reason], color="tab:red", ls="", label=f"trace stop: {reason}")
    ax.set_xlim(-180, 180)
    ax.set_xticks(np.arange(-180, 181, 30))
    ax.set_xlabel("mandrel angle psi [deg]", fontsize=8)
    ax.set_ylabel("|numerical - closed form| [m or rad]", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=5, loc="lower right")
    dev = cmp.max_deviation()
    found = sum(s.found_samples for s in cmp.slot_share())
    feasible = sum(s.feasible_samples for s in cmp.slot_share())
    fig.suptitle(
        (title + "\n" if title else "")
        + f"max |numerical - closed form|: gantry {max(dev[n] or 0.0 for n in JOINT_NAMES[1:4]):.1e} m, "
        f"wrist {max(dev[n] or 0.0 for n in JOINT_NAMES[4:]):.1e} rad; numerical traces found {found} of "
        f"{feasible} feasible closed-form points; per point {cmp.time.numerical_s * 1e3:.2f} ms numerical vs "
        f"{cmp.time.closed_form_s * 1e6:.2f} us closed form",
        fontsize=9,
    )
    fig.tight_layout()
    _save(fig, path, dpi=100)
