"""Static figures (PNG) of afpsim's results.

Figures are drawn on a bare :class:`matplotlib.figure.Figure` with an explicit
Agg canvas: no pyplot state and no global backend switch, so they render on a
headless machine and inside a process pool, and do not disturb a caller's
interactive backend. Every file is saved atomically.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from afpsim.files import atomic_path
from afpsim.intervals import wrap_angle
from afpsim.mandrel import SDuct

if TYPE_CHECKING:
    from afpsim.machine import Machine
    from afpsim.paths import Course
    from afpsim.planning.clearance import BlockedMap
    from afpsim.planning.manifold import IKSolutions
    from afpsim.planning.planner import Plan
    from afpsim.planning.topology import CourseTopology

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


def _course_3d(ax3: Any, duct: SDuct, course: Course, bad: np.ndarray) -> None:
    """3-D view: the mandrel, the tow band, its edges and centreline; violations red."""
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


def _course_map(ax_map: Any, duct: SDuct, course: Course, bad: np.ndarray) -> None:
    """The unrolled (s, phi) map of the band between the trims."""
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


def _course_steering(ax_k: Any, course: Course, bad: np.ndarray) -> None:
    """|kappa_g| against arc length with the steering limit."""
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

    _course_3d(fig.add_subplot(grid[:, 0], projection="3d"), duct, course, bad)
    _course_map(fig.add_subplot(grid[0, 1]), duct, course, bad)
    _course_steering(fig.add_subplot(grid[1, 1]), course, bad)
    _save(fig, path)


_BRANCH_COLOURS = ("tab:blue", "tab:orange")
_WRAP_STYLES = ("--", "-", ":")


def _pose_curves(j: int, sol: IKSolutions, feasible: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, str, str, str]]:
    """``(values, feasible mask, line style, label, colour)`` of joint j's curves for one pose.

    The gantry joints are the same on both wrist branches (one curve, feasible
    where any slot is); wrist1/wrist2 have one curve per branch; wrist3 one per
    branch and 2 pi wrap, each feasible on its own slot.
    """
    from afpsim.planning.manifold import WRAPS

    nw = len(WRAPS)
    if j <= 3:
        union = np.asarray(feasible[:, 0].any(axis=0))
        return [(sol.gantry[j - 1, 0], union, "-", "gantry (both branches)", "tab:green")]
    bw = sol.branch_wrist()[:, :, 0, :]  # (2, 3, M)
    curves = []
    for bi in range(2):
        name, colour = f"b={'+1' if bi == 0 else '-1'}", _BRANCH_COLOURS[bi]
        if j < 6:
            branch_ok = np.asarray(feasible[bi * nw : (bi + 1) * nw, 0].any(axis=0))
            curves.append((bw[bi, j - 4], branch_ok, "-", name, colour))
            continue
        for ki, k in enumerate(WRAPS):
            ok = feasible[bi * nw + ki, 0]
            curves.append((bw[bi, 2] + 2 * np.pi * k, ok, _WRAP_STYLES[ki], f"{name}, k={k:+d}", colour))
    return curves


def _pose_panels(
    axes: list[Any], psi: np.ndarray, sol: IKSolutions, feasible: np.ndarray, machine: Machine, mark: np.ndarray | None
) -> None:
    """Fig. 4 analogue: each joint of one pose against psi, one colour per branch.

    ``sol`` holds one pose (N = 1); ``feasible`` is ``(N_SLOTS, 1, M)``.
    Infeasible stretches are faded, limits dashed, ``mark`` (7,) the chosen joints.
    """
    from afpsim.contracts import JOINT_NAMES

    deg = np.degrees(psi)
    scale = [1.0, 1.0, 1.0, 1.0, 180 / np.pi, 180 / np.pi, 180 / np.pi]
    units = ["rad", "m", "m", "m", "deg", "deg", "deg"]
    for ax, j in zip(axes, range(1, 7), strict=False):
        for values, ok, style, label, colour in _pose_curves(j, sol, feasible):
            y = values * scale[j]
            if j >= 4:  # break the line where an angle wraps round
                y[1:][np.abs(np.diff(y)) > 180] = np.nan
            ax.plot(deg, y, style, color=colour, alpha=0.18, lw=1.0)
            ax.plot(deg, np.where(ok, y, np.nan), style, color=colour, lw=1.6, label=label)
        for v in (machine.lower[j] * scale[j], machine.upper[j] * scale[j]):
            ax.axhline(v, color="k", ls="--", lw=0.8)
        if mark is not None:
            ax.plot(np.degrees(wrap_angle(mark[0])), mark[j] * scale[j], "k*", ms=10, label="chosen")
        ax.set_title(f"{JOINT_NAMES[j]} [{units[j]}]", fontsize=9)
        ax.set_xlim(-180, 180)
        ax.set_xticks([-180, -90, 0, 90, 180])
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    axes[0].set_xlabel("mandrel angle psi [deg]", fontsize=8)
    axes[-1].legend(fontsize=6, loc="best")


def plot_pose_manifold(
    psi: np.ndarray,
    sol: IKSolutions,
    feasible: np.ndarray,
    machine: Machine,
    path: str | Path,
    *,
    title: str = "",
    mark: np.ndarray | None = None,
) -> None:
    """``manifold.png`` of one pose: the paper's Fig. 4, each joint against psi."""
    fig = Figure(figsize=(12, 6.5))
    axes = [fig.add_subplot(2, 3, i + 1) for i in range(6)]
    _pose_panels(axes, psi, sol, feasible, machine, mark)
    fig.suptitle(title or "self-motion manifold of one pose (faded: outside the joint limits)")
    fig.tight_layout()
    _save(fig, path)


def plot_manifold_map(machine: Machine, plan: Plan, path: str | Path, blocked: BlockedMap | None = None) -> None:
    """``manifold.png`` of a plan: the course's manifold map with the chosen route.

    Top: over (arc length x psi), the cheapest node penalty of any slot
    (grey where no slot is feasible) with the DP route and the smooth psi(s),
    from the map the plan carries (:attr:`Plan.manifold_map`).
    Bottom: the Fig. 4 curves of the tightest pose with the planned joints.
    Collision-blocked nodes (an arm body under its minimum clearance) are red:
    from ``blocked`` when given, else the DP stages the plan evaluated.
    """
    if plan.route is None or plan.psi_grid is None or plan.manifold_map is None or plan.tightest is None:
        raise ValueError("a manifold map needs a manifold plan")
    route, grid, mmap = plan.route, plan.psi_grid, plan.manifold_map
    s = plan.course.arc_length

    fig = Figure(figsize=(13, 11))
    gs = fig.add_gridspec(4, 3, height_ratios=[1.6, 0.45, 1, 1])
    ax = fig.add_subplot(gs[0, :])
    shown = np.ma.masked_invalid(np.where(np.isfinite(mmap.cost), mmap.cost, np.nan)).T
    ax.set_facecolor("0.82")
    im = ax.pcolormesh(
        mmap.s,
        np.degrees(mmap.psi),
        shown,
        shading="auto",
        cmap="viridis",
        vmin=0.0,
        vmax=max(float(np.nanmax(shown)), 1e-9),
    )
    fig.colorbar(im, ax=ax, label="node penalty (margin + singularity)", pad=0.01)
    stages = plan.route_index if plan.route_index is not None else np.arange(len(s))
    blocked_note = _clearance_overlay(ax, plan, s, np.degrees(grid), blocked)
    route_psi = np.degrees(wrap_angle(route.psi(grid)))
    smooth_psi = np.degrees(wrap_angle(plan.q[:, 0]))
    for x, y, style, label in (
        (s[stages], route_psi, "w.", "DP route (grid, stages)"),
        (s, smooth_psi, "r-", "refined psi(s)"),
    ):
        y = y.copy()
        y[1:][np.abs(np.diff(y)) > 180] = np.nan
        ax.plot(x, y, style, ms=1.5, lw=1.4, label=label)
    ax.set_xlabel("course arc length s [m]")
    ax.set_ylabel("mandrel angle psi [deg]")
    ax.set_ylim(-180, 180)
    ax.set_title(
        f"manifold map: {plan.course.n_samples} poses x {grid.size} angles x 6 slots; grey = no feasible joint solution"
        f"{blocked_note}"
    )
    ax.legend(loc="upper left", fontsize=8)
    tight = plan.tightest
    ax.axvline(tight.s_m, color="w", ls=":", lw=1)
    if plan.topology is not None:
        _topology_strip(fig.add_subplot(gs[1, :], sharex=ax), s, plan.topology)
    axes = [fig.add_subplot(gs[2 + i // 3, i % 3]) for i in range(6)]
    _pose_panels(axes, tight.psi, tight.solutions, tight.feasible, machine, plan.q[tight.pose])
    axes[1].set_title(
        f"tightest pose: sample {tight.pose}, s = {tight.s_m:.3f} m (Fig. 4 analogue, star = plan)\n"
        f"{axes[1].get_title()}",
        fontsize=9,
    )
    fig.tight_layout()
    _save(fig, path)


def _clearance_overlay(ax: Any, plan: Plan, s: np.ndarray, deg: np.ndarray, blocked: BlockedMap | None) -> str:
    """Collision-blocked nodes (an arm body under its minimum) in red over the map; the title's note."""
    what = "arm body under its minimum clearance"
    if blocked is not None:
        x, y, mask = blocked.s, np.degrees(blocked.psi), blocked.blocked
        note = f"\nred = collision-blocked ({what}; {mask.shape[0]} x {mask.shape[1]} grid)"
    elif plan.clearance is not None and plan.clearance.stages.size:
        c = plan.clearance
        x, y, mask = s[c.stages], deg, c.blocked
        note = f"\nred = collision-blocked ({what}; {int(c.evaluated.sum())} of {c.stages.size} stages evaluated)"
    else:
        return ""
    from matplotlib.colors import ListedColormap

    x, y, mask = _blocked_cells(x, y, mask)
    shown = np.ma.masked_where(~mask, np.ones(mask.shape)).T
    ax.pcolormesh(x, y, shown, shading="auto", cmap=ListedColormap(["tab:red"]), vmin=0.0, vmax=1.0, alpha=0.6)
    return note + (" - none" if not mask.any() else "")


OVERLAY_CELLS = 720
"""Most cells of the collision overlay along either axis: about the plot's width in pixels."""


def _blocked_cells(x: np.ndarray, y: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A blocked mask ``(len(x), len(y))`` with at most :data:`OVERLAY_CELLS` cells a side: a cell is blocked
    where any node in it is (a 100000-angle grid would otherwise be drawn cell by cell, in minutes and GBs)."""
    for axis in (0, 1):
        n = mask.shape[axis]
        b = -(-n // OVERLAY_CELLS)  # nodes per cell
        if b > 1:
            starts = np.arange(0, n, b)
            mask = np.logical_or.reduceat(mask, starts, axis=axis)
            centre = np.add.reduceat(x if axis == 0 else y, starts) / np.diff(np.append(starts, n))
            x, y = (centre, y) if axis == 0 else (x, centre)
    return x, y, mask


def _topology_strip(ax: Any, s: np.ndarray, topology: CourseTopology) -> None:
    """Disjoint feasible self-motion components per pose (eq. 4) against arc length."""
    ax.step(s, topology.counts, where="mid", color="tab:purple", lw=1.4)
    for a, _ in topology.segments[1:]:
        ax.axvline(s[a], color="tab:purple", ls=":", lw=0.8)
    ax.set_ylim(-0.2, float(topology.counts.max()) + 0.8)
    ax.yaxis.get_major_locator().set_params(integer=True)
    ax.set_ylabel("components", fontsize=8)
    ax.set_xlabel("course arc length s [m]", fontsize=8)
    where = "per 2 pi of q1 (continuous mandrel)" if topology.periodic else "mandrel stops at +-180 deg"
    ax.set_title(
        f"disjoint feasible self-motion components per pose (eq. 4), {where}: "
        f"{int(topology.counts.min())}..{int(topology.counts.max())}",
        fontsize=9,
    )
    ax.grid(alpha=0.3)


if TYPE_CHECKING:
    from afpsim.sim.simulate import SimResult


def _mandrel_wireframe(ax: Any, duct: SDuct) -> None:
    s_grid = np.linspace(0.0, duct.length_m, 41)
    phi_grid = np.linspace(-np.pi, np.pi, 73)
    surface = duct.point(s_grid[:, None], phi_grid[None, :])
    ax.plot_surface(*(surface[..., i] for i in range(3)), color="0.78", alpha=0.2, linewidth=0.0, shade=True)
    ax.set_box_aspect(tuple(np.ptp(surface.reshape(-1, 3), axis=0).tolist()))
    ax.view_init(elev=24.0, azim=-62.0)
    ax.set_xlabel("x_M [m]", fontsize=8)
    ax.set_ylabel("y_M [m]", fontsize=8)
    ax.set_zlabel("z_M [m]", fontsize=8)
    ax.tick_params(labelsize=6)


def _error_traces(ax: Any, arc: np.ndarray, err: np.ndarray, result: SimResult, c: Any) -> None:
    """In-plane error and normal offset [mm] and the tool-axis error [deg] against arc length."""
    ax.plot(arc, err, color="tab:red", linewidth=1.0, label="in-plane error [mm]")
    ax.plot(arc, result.normal_offset[c] * 1e3, color="tab:purple", linewidth=1.0, label="normal offset [mm] (+ gap)")
    ax.axhline(0.0, color="0.5", linewidth=0.6)
    ax.set_xlabel("arc length along the course [m]")
    ax.set_ylabel("[mm]")
    ax.set_xlim(0.0, float(arc[-1]))
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(
        arc, np.degrees(result.tool_axis_error[c]), color="tab:green", linewidth=0.8, label="tool-axis error [deg]"
    )
    ax2.set_ylabel("tool-axis error [deg]")
    handles = ax.get_legend_handles_labels()[0] + ax2.get_legend_handles_labels()[0]
    ax.legend(handles=handles, loc="upper right", fontsize=8)
    ax.set_title("errors against the desired pose at the same instant")


def _force_trace(ax: Any, arc: np.ndarray, result: SimResult, c: Any) -> None:
    """The compaction force against arc length, with the set point's +-10 % band."""
    f_set = result.force_set_n
    ax.axhspan(0.9 * f_set, 1.1 * f_set, color="tab:green", alpha=0.15, label="set point +-10 %")
    ax.axhline(f_set, color="tab:green", linewidth=0.8)
    ax.plot(arc, result.force[c], color="k", linewidth=0.8, label="contact force")
    ax.set_ylim(0.0, 1.5 * f_set)
    ax.set_xlim(0.0, float(arc[-1]))
    ax.set_xlabel("arc length along the course [m]")
    ax.set_ylabel("roller-mandrel force [N]")
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title("compaction force")


def plot_paths(duct: SDuct, result: SimResult, path: str | Path) -> None:
    """``paths.png``: the desired and the simulated tool path on the mandrel (the paper's Fig. 5 / 6).

    Top, on the mandrel in frame M: the desired path; the simulated path
    coloured by its in-plane error; both overlaid with the simulated path's
    deviation from the desired one magnified so it can be seen at the part's
    scale. Bottom, against the course's arc length: in-plane error, normal
    offset and tool-axis error, and the compaction force with its +-10 %
    band. Only the course phase is drawn.
    """
    from matplotlib import colors
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    c = result.course
    p_des, p_sim = result.p_desired[c], result.p_mandrel_tcp[c]
    err = result.in_plane_error[c] * 1e3
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p_des, axis=0), axis=1))])
    worst = float(err.max())
    magnify = 10.0 ** np.floor(np.log10(0.02 / max(worst * 1e-3, 1e-9)))
    norm = colors.Normalize(vmin=0.0, vmax=max(worst, 1e-6))

    fig = Figure(figsize=(16.0, 10.0), layout="constrained")
    grid = fig.add_gridspec(2, 3, height_ratios=(1.35, 1.0))
    fig.suptitle(
        f"desired vs simulated tool path: max in-plane error {worst:.4f} mm, "
        f"RMS {float(np.sqrt(np.mean(err**2))):.4f} mm, max |normal offset| "
        f"{float(np.abs(result.normal_offset[c]).max() * 1e3):.4f} mm, max tool-axis error "
        f"{float(np.degrees(result.tool_axis_error[c].max())):.4f} deg"
    )

    ax = fig.add_subplot(grid[0, 0], projection="3d")
    _mandrel_wireframe(ax, duct)
    ax.plot(*p_des.T, color="tab:blue", linewidth=1.6)
    ax.scatter(*p_des[0], color="tab:green", s=20)
    ax.set_title("desired (planned course)")

    ax = fig.add_subplot(grid[0, 1], projection="3d")
    _mandrel_wireframe(ax, duct)
    segments = np.stack([p_sim[:-1], p_sim[1:]], axis=1)
    lines = Line3DCollection(segments, cmap="viridis", norm=norm, linewidth=2.2)
    lines.set_array(0.5 * (err[:-1] + err[1:]))
    ax.add_collection3d(lines)
    fig.colorbar(lines, ax=ax, shrink=0.6, pad=0.08, label="in-plane error [mm]")
    ax.set_title("simulated (MuJoCo), coloured by in-plane error")

    ax = fig.add_subplot(grid[0, 2], projection="3d")
    _mandrel_wireframe(ax, duct)
    shown = p_des + magnify * (p_sim - p_des)
    ax.plot(*p_des.T, color="tab:blue", linewidth=1.4, label="desired")
    ax.plot(*shown.T, color="tab:red", linewidth=1.0, label=f"simulated, deviation (in-plane and normal) x{magnify:g}")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("overlaid")

    _error_traces(fig.add_subplot(grid[1, 0:2]), arc, err, result, c)
    _force_trace(fig.add_subplot(grid[1, 2]), arc, result, c)
    _save(fig, path)
