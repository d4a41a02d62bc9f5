"""``coverage.png``: per ply, the unrolled (phi, s) layer-count map and the fiber-angle deviation map.

Drawn from :class:`afpsim.layup.PlyCoverage` objects only (no geometry is
recomputed), on a bare Agg figure, saved atomically.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib import colors
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from afpsim.files import atomic_path
from afpsim.layup import PlyCoverage

_LAYER_COLOURS = ("#d62728", "#e8e8e8", "#1f77b4", "#08306b")
"""Gap, one layer, two layers, three or more."""


def plot_coverage(plies: Sequence[PlyCoverage], path: str | Path, dpi: int = 110) -> None:
    """Draw the layer-count and angle-deviation maps of every ply into one PNG.

    Args:
        plies: The analysed plies, one row of two maps each.
        path: Target file.
        dpi: Resolution.
    """
    fig = Figure(figsize=(13.0, 3.4 * len(plies)), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(plies), 2, squeeze=False)
    layer_map = colors.ListedColormap(_LAYER_COLOURS)
    layer_norm = colors.BoundaryNorm([-0.5, 0.5, 1.5, 2.5, 3.5], layer_map.N)
    for row, cov in zip(axes, plies, strict=True):
        p = cov.summary
        extent = (0.0, 360.0, float(cov.s_m[0]), float(cov.s_m[-1]))
        ax = row[0]
        im = ax.imshow(
            np.minimum(cov.layers, 3),
            origin="lower",
            aspect="auto",
            extent=extent,
            cmap=layer_map,
            norm=layer_norm,
            interpolation="nearest",
        )
        for sphi, marker, colour, label in (
            (cov.cut_sphi, "x", "k", "tow cut"),
            (cov.add_sphi, "+", "#2ca02c", "tow add"),
            (cov.violation_sphi, ".", "#ff7f0e", "steering < min"),
        ):
            if len(sphi):
                ax.scatter(np.degrees(sphi[:, 1]), sphi[:, 0], s=9, marker=marker, c=colour, lw=0.8, label=label)
        ax.set_title(
            f"ply {p.index}: {p.angle_deg:+g} deg {p.strategy}, {p.courses} courses; "
            f"gap {100 * p.gap_area_share:.2f} %, overlap {100 * p.overlap_area_share:.2f} %",
            fontsize=9,
        )
        ax.set_xlabel("phi [deg]")
        ax.set_ylabel("s [m]")
        if len(cov.cut_sphi) or len(cov.add_sphi) or len(cov.violation_sphi):
            ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
        bar = fig.colorbar(im, ax=ax, ticks=[0, 1, 2, 3])
        bar.ax.set_yticklabels(["gap", "1", "2", "3+"])
        ax = row[1]
        limit = max(0.5, math.ceil(p.max_angle_deviation_deg))
        im = ax.imshow(
            cov.deviation_deg,
            origin="lower",
            aspect="auto",
            extent=extent,
            cmap="coolwarm",
            vmin=-limit,
            vmax=limit,
            interpolation="nearest",
        )
        ax.set_title(
            f"fiber angle - ply angle (top tow): max {p.max_angle_deviation_deg:.2f} deg, "
            f"RMS {p.rms_angle_deviation_deg:.2f} deg",
            fontsize=9,
        )
        ax.set_xlabel("phi [deg]")
        fig.colorbar(im, ax=ax, label="deg")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
