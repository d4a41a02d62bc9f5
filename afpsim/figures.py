"""Static figures (PNG) of afpsim's results.

Figures are drawn on a bare :class:`matplotlib.figure.Figure` with an explicit
Agg canvas: no pyplot state and no global backend switch, so they render on a
headless machine and inside a process pool, and do not disturb a caller's
interactive backend. Every file is saved atomically.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from afpsim.io import atomic_path
from afpsim.mandrel import SDuct

if TYPE_CHECKING:
    from afpsim.paths import Course

_BAND_QUADS = 400
"""Most quads used to fill the tow band in 3-D (more only slows the render)."""


def _save(fig: Figure, path: str | Path, dpi: int = 130) -> None:
    FigureCanvasAgg(fig)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)


def _violation_mask(course: Course) -> np.ndarray:
    mask = np.zeros(course.n_samples, dtype=bool)
    for a, b in course.violations:
        mask |= (course.arc_length >= a) & (course.arc_length <= b)
    return mask


def plot_course(duct: SDuct, course: Course, path: str | Path) -> None:
    """Draw a course on the mandrel and save it as a PNG.

    Three panels: a 3-D view of the mandrel (analytic surface, light and
    semi-transparent) with the tow band (centreline, both edges, filled band),
    the unrolled (s, phi) map, and |kappa_g| against arc length with the
    steering limit. Samples that violate the minimum steering radius are red.

    Args:
        duct: The mandrel surface the course lies on.
        course: The sampled course (positions in frame M [m]).
        path: Target PNG file; written atomically.
    """
    fig = Figure(figsize=(13.0, 6.5), layout="constrained")
    grid = fig.add_gridspec(2, 2, width_ratios=(1.35, 1.0))
    bad = _violation_mask(course)
    title = (
        f"{course.course.kind.replace('_', ' ')} course, alpha0 = {course.course.alpha_deg:g} deg, "
        f"{course.length_m:.3f} m, {course.n_samples} samples, band {course.width_m * 1e3:.1f} mm"
    )
    fig.suptitle(title)

    ax3 = fig.add_subplot(grid[:, 0], projection="3d")
    s_grid = np.linspace(0.0, duct.length_m, 41)
    phi_grid = np.linspace(-np.pi, np.pi, 73)
    surface = duct.point(s_grid[:, None], phi_grid[None, :])
    ax3.plot_surface(
        surface[..., 0], surface[..., 1], surface[..., 2], color="0.75", alpha=0.22, linewidth=0.0, shade=True
    )
    left, right, centre = course.p_mandrel_left, course.p_mandrel_right, course.p_mandrel_tcp
    step = max(1, course.n_samples // _BAND_QUADS)
    idx = np.arange(0, course.n_samples, step)
    if idx[-1] != course.n_samples - 1:
        idx = np.append(idx, course.n_samples - 1)
    quads = np.stack([left[idx[:-1]], left[idx[1:]], right[idx[1:]], right[idx[:-1]]], axis=1)
    ax3.add_collection3d(Poly3DCollection(quads, facecolor="tab:orange", edgecolor="none", alpha=0.55))
    ax3.plot(*left.T, color="tab:brown", linewidth=0.8, label="band edges")
    ax3.plot(*right.T, color="tab:brown", linewidth=0.8)
    ax3.plot(*centre.T, color="tab:blue", linewidth=1.2, label="centreline")
    if bad.any():
        red = np.where(bad, centre[:, 0], np.nan)
        ax3.plot(red, centre[:, 1], centre[:, 2], color="red", linewidth=2.5, label="steering violation")
    ax3.scatter(*centre[0], color="tab:green", s=25, label="start")
    span = np.ptp(surface.reshape(-1, 3), axis=0)
    ax3.set_box_aspect(tuple(span.tolist()))
    ax3.set_xlabel("x_M [m]")
    ax3.set_ylabel("y_M [m]")
    ax3.set_zlabel("z_M [m]")
    ax3.view_init(elev=22.0, azim=-60.0)
    ax3.legend(loc="upper left", fontsize=8)

    ax_map = fig.add_subplot(grid[0, 1])
    band = np.vstack([course.sphi_left, course.sphi_right[::-1]])
    ax_map.fill(band[:, 0], np.degrees(band[:, 1]), color="tab:orange", alpha=0.35, linewidth=0.0, label="band")
    ax_map.plot(course.s, np.degrees(course.phi), color="tab:blue", linewidth=1.2, label="centreline")
    if bad.any():
        ax_map.plot(
            np.where(bad, course.s, np.nan), np.degrees(course.phi), color="red", linewidth=2.5, label="violation"
        )
    for s_trim in (course.course.trim_start_m, duct.length_m - course.course.trim_end_m):
        ax_map.axvline(s_trim, color="0.5", linestyle=":", linewidth=1.0)
    ax_map.set_xlim(0.0, duct.length_m)
    ax_map.set_xlabel("s [m] (axial station)")
    ax_map.set_ylabel("phi [deg] (unwrapped)")
    ax_map.set_title("unrolled surface")
    ax_map.legend(loc="best", fontsize=8)

    ax_k = fig.add_subplot(grid[1, 1])
    limit = 1.0 / course.process.min_steering_radius_m
    kappa = np.abs(course.kappa_g)
    ax_k.plot(course.arc_length, kappa, color="tab:blue", linewidth=1.2, label="|kappa_g|")
    ax_k.axhline(
        limit, color="red", linestyle="--", linewidth=1.0, label=f"1 / {course.process.min_steering_radius_m:g} m"
    )
    if bad.any():
        ax_k.fill_between(course.arc_length, limit, kappa, where=bad, color="red", alpha=0.35, linewidth=0.0)
    ax_k.set_xlim(0.0, course.length_m)
    ax_k.set_ylim(0.0, 1.15 * max(limit, float(kappa.max())))
    ax_k.set_xlabel("arc length l [m]")
    ax_k.set_ylabel("in-plane curvature [1/m]")
    ax_k.set_title(f"steering: smallest radius {course.min_radius_m:.3g} m")
    ax_k.legend(loc="best", fontsize=8)

    _save(fig, path)
