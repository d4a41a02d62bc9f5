"""Geodesic geometry on the analytic S-duct that the ply strategies and the coverage share.

Coordinates are the surface parameters ``(s [m], phi [rad])`` of
:class:`afpsim.mandrel.SDuct` (orthogonal, ``E = |X_s|^2``, ``G = |X_phi|^2``);
a direction ``theta`` [rad] is measured from ``e_s`` towards ``e_phi``, as a
course's fiber angle is (DESIGN.md section 4). Geodesics obey, in arc length l,

    ds/dl = cos(theta)/sqrt(E),  dphi/dl = sin(theta)/sqrt(G),
    dtheta/dl = E_phi cos(theta)/(2 E sqrt(G)) - G_s sin(theta)/(2 G sqrt(E)).

Everything here is vectorised over many curves at once (fixed-step RK4).
"""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import NDArray

from afpsim.config import CourseConfig, ProcessConfig
from afpsim.mandrel import SDuct
from afpsim.paths import Course, SteeringRadiusWarning, assemble_course, generate_course
from afpsim.surface_curves import tool_poses

FloatArray = NDArray[np.float64]


def geodesic_rate(duct: SDuct, y: FloatArray) -> FloatArray:
    """Right-hand side of the geodesic ODE for states ``y = (s, phi, theta)``, shape ``(3, ...)``."""
    E, G, E_phi, G_s = duct.metric_arrays(y[0], y[1])
    sqrt_e, sqrt_g = np.sqrt(E), np.sqrt(G)
    c, sn = np.cos(y[2]), np.sin(y[2])
    return np.stack([c / sqrt_e, sn / sqrt_g, E_phi * c / (2.0 * E * sqrt_g) - G_s * sn / (2.0 * G * sqrt_e)])


def rk4_step(duct: SDuct, y: FloatArray, h: float | FloatArray) -> FloatArray:
    """One RK4 step of length ``h`` [m] along the geodesics through ``y`` (shape ``(3, ...)``)."""
    k1 = geodesic_rate(duct, y)
    k2 = geodesic_rate(duct, y + 0.5 * h * k1)
    k3 = geodesic_rate(duct, y + 0.5 * h * k2)
    k4 = geodesic_rate(duct, y + h * k3)
    out: FloatArray = y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return out


def lateral_fan(
    duct: SDuct, s: FloatArray, phi: FloatArray, theta: FloatArray, step_m: float, steps: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Geodesic parallels of a curve at lateral offsets ``m * step_m``, ``m = -steps .. steps``.

    Offsets are positive along ``y_T`` (angle ``theta - pi/2``, the tool frame's
    roller axis, DESIGN.md section 1). By Gauss's lemma a parallel is
    perpendicular to the lateral geodesics, so its fiber direction is the
    geodesic's end direction turned back by a quarter turn.

    Args:
        duct: The surface.
        s, phi, theta: The curve's samples [m, rad, rad], each ``(n,)``.
        step_m: Offset between neighbouring parallels [m] (one RK4 step each).
        steps: Parallels on each side.

    Returns:
        ``(s, phi, theta)`` of the parallels, each ``(2 steps + 1, n)``; row
        ``steps`` is the curve itself.
    """
    n = len(s)
    rows = 2 * steps + 1
    out = np.empty((3, rows, n))
    out[:, steps] = np.stack([s, phi, theta])
    y = np.stack(
        [np.concatenate([s, s]), np.concatenate([phi, phi]), np.concatenate([theta - 0.5 * np.pi, theta + 0.5 * np.pi])]
    )
    for m in range(1, steps + 1):
        y = rk4_step(duct, y, step_m)
        out[:, steps + m] = y[:, :n]
        out[:, steps - m] = y[:, n:]
    out[2, steps + 1 :] += 0.5 * np.pi
    out[2, :steps] -= 0.5 * np.pi
    return out[0], out[1], out[2]


def parallels(
    duct: SDuct, s: FloatArray, phi: FloatArray, theta: FloatArray, offsets: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Geodesic parallels of a curve at the given lateral offsets [m] (positive along ``y_T``).

    Each side is marched outward once, one RK4 step from each offset to the
    next, so the cost is one step per parallel.

    Args:
        duct: The surface.
        s, phi, theta: The curve's samples [m, rad, rad], each ``(n,)``.
        offsets: Ascending offsets [m], ``(k,)``.

    Returns:
        ``(s, phi, theta)`` of the parallels, each ``(k, n)``; theta is the
        parallel's fiber direction.
    """
    offsets = np.asarray(offsets, dtype=float)
    out = np.empty((3, len(offsets), len(s)))
    for side in (1.0, -1.0):
        y = np.stack([s, phi, theta - side * 0.5 * np.pi])
        done = 0.0
        order = np.flatnonzero(side * offsets >= 0.0)
        for i in order[np.argsort(side * offsets[order])]:
            step = abs(float(offsets[i])) - done
            if step > 0.0:
                y = rk4_step(duct, y, step)
                done += step
            out[:, i] = y
            out[2, i] += side * 0.5 * np.pi
    return out[0], out[1], out[2]


def arc_length(duct: SDuct, s: FloatArray, phi: FloatArray) -> FloatArray:
    """Cumulative arc length [m] of a sampled surface curve (chords in M), shape ``(n,)``."""
    p = duct.point(s, phi)
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])


def course_from_curve(
    duct: SDuct, s: FloatArray, phi: FloatArray, theta: FloatArray, course: CourseConfig, process: ProcessConfig
) -> Course:
    """A :class:`Course` from a surface curve already sampled every ``course.spacing_m`` of arc length.

    The counterpart of :func:`afpsim.paths.generate_course` for curves that no
    course ODE describes (geodesic parallels): frames from the exact surface
    derivatives, in-plane curvature by Liouville's formula with ``dtheta/dl``
    by central differences, band edges as geodesic parallels at half the band.

    Args:
        duct: The surface.
        s, phi, theta: Samples [m, rad, rad], each ``(n,)``, spaced by ``course.spacing_m``.
        course: Describes the course (its start and the strategy's angle).
        process: Tow width and count, minimum steering radius.
    """
    spacing = course.spacing_m
    arc = np.arange(len(s), dtype=float) * spacing
    p_mandrel_tcp, R_mandrel_tcp = tool_poses(duct, s, phi, theta)
    free_rate = geodesic_rate(duct, np.stack([s, phi, theta]))[2]
    kappa_g = np.gradient(theta, spacing) - free_rate
    fan_s, fan_phi, _ = lateral_fan(duct, s, phi, theta, 0.5 * process.tow_count * process.tow_width_m, 1)
    edges = (np.stack([fan_s[0], fan_phi[0]], axis=-1), np.stack([fan_s[2], fan_phi[2]], axis=-1))
    return assemble_course(
        duct,
        arc,
        np.stack([s, phi, theta]),
        p_mandrel_tcp,
        R_mandrel_tcp,
        kappa_g,
        edges,
        float(arc[-1]),
        "trim_end",
        course,
        process,
    )


def quiet_course(duct: SDuct, course: CourseConfig, process: ProcessConfig) -> Course:
    """:func:`afpsim.paths.generate_course` without its steering warning: a ply reports violations itself."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SteeringRadiusWarning)
        return generate_course(duct, course, process)


def _frozen(a: FloatArray) -> FloatArray:
    a = np.ascontiguousarray(a, dtype=float)
    a.setflags(write=False)
    return a
