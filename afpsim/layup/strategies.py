"""Course strategies: the courses of one ply at angle alpha, before any tow is cut.

- ``rotational``: constant-angle courses started at ``phi0 + k 2 pi / n`` on the
  entry side; n is the smallest count for which neighbouring centrelines are
  nowhere farther apart across the fiber than one course width (found on a
  fast vectorised integration of the course ODE, then generated exactly).
- ``steered``: the rotational courses with the angle held only as far as the
  steering limit allows (98 % of ``1 / process.min_steering_radius_m``): where
  the constant-angle course would bend tighter it drifts, and returns after.
- ``geodesic``: geodesic courses started at the same angles with the ply angle
  at the entry side: no in-plane curvature (always steerable), the angle drifts.
- ``offset``: course 0 is the rotational course at ``phi0``; each next course is
  the geodesic parallel of its neighbour at one course width (on its ``y_T``
  side for alpha >= 0, on the other for alpha < 0, so +-alpha plies mirror;
  no course-to-course gap), until one closes the circumference.
- hoops (``|alpha| = 90``): one turn plus a lap of one course width, stepped
  along the part so that neighbouring bands meet on the outer side of the bends
  (where the surface is stretched most); the seams are staggered by the golden angle.

Courses run past the trims by ``trim_margin`` so that every tow can be cut on
the ply boundary (the coverage rule decides where). Courses are in generation
order; the tow cut rule (:mod:`afpsim.layup.tows`) depends on it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from afpsim.config import Config, CourseConfig
from afpsim.errors import InfeasiblePathError
from afpsim.layup.surface import arc_length, course_from_curve, geodesic_rate, quiet_course, rk4_step
from afpsim.mandrel import SDuct
from afpsim.paths import Course, trim_limits

FloatArray = NDArray[np.float64]

STRATEGIES = ("auto", "rotational", "steered", "offset", "geodesic")
_GOLDEN_TURN = 0.5 * (3.0 - math.sqrt(5.0))
_ROWS = 400
"""Stations at which course spacings are compared when a course count is chosen."""
_MAX_COURSES = 400
_FAN = 360
"""Courses in the fan from which course counts are chosen (every degree round the entry)."""
_COARSE_STEP_M = 0.005
_SUBSTEPS = 4
"""Samples per RK4 step of the course integration."""
_HOLD_GAIN = 20.0
"""How fast a steered course returns to the ply angle [1/m]: within ~5 cm."""
_KAPPA_SHARE = 0.98
"""Share of the steering limit a steered course may use (the rest absorbs sampling)."""


def band_width(cfg: Config) -> float:
    """Course (band) width ``tow_count * tow_width_m`` [m]."""
    return cfg.process.tow_count * cfg.process.tow_width_m


def trim_margin(cfg: Config, alpha_deg: float) -> float:
    """How far [m] in s a course runs past each trim so that its whole band clears it."""
    a = math.radians(alpha_deg)
    return 0.65 * band_width(cfg) * abs(math.sin(a)) + 2.0 * cfg.course.spacing_m


def ply_limits(duct: SDuct, cfg: Config) -> tuple[float, float]:
    """The ply's stations ``(s_lo, s_hi)`` [m]: between the trims (:func:`afpsim.paths.trim_limits`)."""
    return trim_limits(duct, cfg.course)


def course_span(duct: SDuct, cfg: Config, alpha_deg: float) -> tuple[float, float]:
    """Stations [m] where a course of the ply starts and ends: the trims widened by :func:`trim_margin`."""
    margin = trim_margin(cfg, alpha_deg)
    s_lo, s_hi = ply_limits(duct, cfg)
    return max(0.0, s_lo - margin), min(duct.length_m, s_hi + margin)


def _course_cfg(duct: SDuct, cfg: Config, alpha_deg: float, phi0_rad: float, kind: str) -> CourseConfig:
    margin = trim_margin(cfg, alpha_deg)
    trim_start = max(0.0, cfg.course.trim_start_m - margin)
    return dataclasses.replace(
        cfg.course,
        kind=kind,
        alpha_deg=alpha_deg,
        s0_m=trim_start,
        phi0_deg=math.degrees(math.remainder(phi0_rad, 2.0 * math.pi)),
        trim_start_m=trim_start,
        trim_end_m=max(0.0, cfg.course.trim_end_m - margin),
        turns=0.0,
    )


def _starts(cfg: Config, n: int) -> FloatArray:
    return math.radians(cfg.course.phi0_deg) + 2.0 * math.pi * np.arange(n) / n


# ------------------------------------------------------- course integration
def _course_rate(duct: SDuct, y: FloatArray, kind: str, alpha: float, kappa_max: float) -> FloatArray:
    """``d(s, phi, theta)/dl`` of the strategy's course ODE, vectorised over curves (``y``: ``(3, k)``)."""
    rate = geodesic_rate(duct, y)
    if kind == "constant_angle":
        rate[2] = 0.0
    elif kind == "steered":
        # hold the ply angle where the tows can be steered that tightly; drift and recover where not
        kappa = np.clip(_HOLD_GAIN * (alpha - y[2]) - rate[2], -kappa_max, kappa_max)
        rate[2] = rate[2] + kappa
    return rate


def integrate_courses(
    duct: SDuct, kind: str, alpha: float, phi0: FloatArray, s_start: float, s_end: float, step: float, kappa_max: float
) -> list[FloatArray]:
    """Course centrelines from ``(s_start, phi0[k])`` at angle alpha to ``s >= s_end`` (RK4 in arc length).

    RK4 runs on ``_SUBSTEPS`` samples per step; the samples between are cubic
    Hermite interpolants (error ~1e-9 m on the default duct).

    Args:
        kind: ``'constant_angle'`` (theta = alpha), ``'geodesic'`` (no in-plane
            curvature) or ``'steered'`` (theta held at alpha within ``kappa_max``).
        alpha: Start (and target) angle [rad], ``|alpha| < pi/2``.
        phi0: Start angles [rad], ``(k,)``.
        step: Sample spacing in arc length [m].
        kappa_max: Largest in-plane curvature of a steered course [1/m].

    Returns:
        Per curve ``(3, n_j)`` samples of ``(s, phi, theta)`` every ``step`` of
        arc length, the last one at or before ``s_end``.
    """
    k = len(phi0)
    h = step * _SUBSTEPS
    y = np.stack([np.full(k, s_start), np.asarray(phi0, dtype=float), np.full(k, alpha)])
    rate = _course_rate(duct, y, kind, alpha, kappa_max)
    track = [y]
    limit = 50.0 * (s_end - s_start) / (step * max(math.cos(alpha), 0.02))
    frac = (np.arange(1, _SUBSTEPS) / _SUBSTEPS)[:, None, None]
    while np.min(y[0]) < s_end:
        k1 = rate
        k2 = _course_rate(duct, y + 0.5 * h * k1, kind, alpha, kappa_max)
        k3 = _course_rate(duct, y + 0.5 * h * k2, kind, alpha, kappa_max)
        k4 = _course_rate(duct, y + h * k3, kind, alpha, kappa_max)
        y_next = y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        rate_next = _course_rate(duct, y_next, kind, alpha, kappa_max)
        # cubic Hermite between the step ends
        t2, t3 = frac**2, frac**3
        mid = (
            (2 * t3 - 3 * t2 + 1) * y
            + (t3 - 2 * t2 + frac) * h * rate
            + (-2 * t3 + 3 * t2) * y_next
            + (t3 - t2) * h * rate_next
        )
        track.extend(mid)
        track.append(y_next)
        y, rate = y_next, rate_next
        if len(track) > limit:
            raise InfeasiblePathError(
                f"{kind} courses at alpha = {math.degrees(alpha):g} deg do not reach s = {s_end:.3f} m"
            )
    t = np.stack(track, axis=-1)
    out = []
    for j in range(k):
        n = int(np.searchsorted(t[0, j], s_end, side="right"))
        out.append(t[:, j, :n])
    return out


# ------------------------------------------------------------ course counts
def _widest_spacing(duct: SDuct, rows: FloatArray, phi: FloatArray, theta: FloatArray) -> float:
    """Largest across-fiber distance [m] between neighbouring centrelines, ``phi``/``theta``: ``(rows, n)``."""
    nxt = np.concatenate([phi[:, 1:], phi[:, :1] + 2.0 * math.pi], axis=1)
    mean_theta = 0.5 * (theta + np.concatenate([theta[:, 1:], theta[:, :1]], axis=1))
    across = duct.radius(rows)[:, None] * np.abs(nxt - phi) * np.abs(np.cos(mean_theta))
    return float(np.max(across))


def course_count(duct: SDuct, cfg: Config, alpha_deg: float, kind: str) -> int:
    """Smallest n whose neighbouring centrelines are nowhere farther apart across the fiber than a course width.

    One fan of ``_FAN`` courses started round the entry is integrated on a
    coarse step; the courses of any count n are interpolated from it along
    the start angle (the map phi0 -> phi(s) is smooth and periodic).
    """
    alpha = math.radians(alpha_deg)
    s_lo, s_hi = ply_limits(duct, cfg)
    rows = np.linspace(s_lo, s_hi, _ROWS)
    lo, hi = course_span(duct, cfg, alpha_deg)
    kappa_max = _KAPPA_SHARE / cfg.process.min_steering_radius_m
    fan0 = _starts(cfg, _FAN)
    curves = integrate_courses(duct, kind, alpha, fan0, lo, hi, _COARSE_STEP_M, kappa_max)
    fan_phi = np.stack([np.interp(rows, c[0], c[1]) for c in curves], axis=-1)
    fan_theta = np.stack([np.interp(rows, c[0], c[2]) for c in curves], axis=-1)
    # one more column closes the period: phi(phi0 + 2 pi) = phi(phi0) + 2 pi
    fan_phi = np.concatenate([fan_phi, fan_phi[:, :1] + 2.0 * math.pi], axis=1)
    fan_theta = np.concatenate([fan_theta, fan_theta[:, :1]], axis=1)
    width = band_width(cfg)
    r_min = float(np.min(duct.radius(rows)))
    for n in range(max(2, math.floor(2.0 * math.pi * r_min * math.cos(alpha) / width)), _MAX_COURSES + 1):
        x = np.arange(n) * (_FAN / n)
        i = np.minimum(np.floor(x).astype(int), _FAN - 1)
        f = x - i
        phi = (1.0 - f) * fan_phi[:, i] + f * fan_phi[:, i + 1]
        theta = (1.0 - f) * fan_theta[:, i] + f * fan_theta[:, i + 1]
        if _widest_spacing(duct, rows, phi, theta) <= width:
            return n
    raise InfeasiblePathError(
        f"{kind} courses at {alpha_deg:g} deg do not close the circumference",
        cause=f"more than {_MAX_COURSES} courses would be needed",
        hint="allowed: part.strategy = 'rotational' or 'steered'",
    )


# -------------------------------------------------------------- strategies
def rotational_courses(
    duct: SDuct, cfg: Config, alpha_deg: float, kind: str = "constant_angle", count: int | None = None
) -> tuple[Course, ...]:
    """Courses of one kind from ``phi0 + k 2 pi / n`` at the entry side, n from :func:`course_count` unless given."""
    n = course_count(duct, cfg, alpha_deg, kind) if count is None else count
    alpha = math.radians(alpha_deg)
    lo, hi = course_span(duct, cfg, alpha_deg)
    kappa_max = _KAPPA_SHARE / cfg.process.min_steering_radius_m
    phi0 = _starts(cfg, n)
    curves = integrate_courses(duct, kind, alpha, phi0, lo, hi, cfg.course.spacing_m, kappa_max)
    courses = []
    for p, (s, phi, theta) in zip(phi0, curves, strict=True):
        course = _course_cfg(duct, cfg, alpha_deg, float(p), "geodesic" if kind == "geodesic" else "constant_angle")
        courses.append(course_from_curve(duct, s, phi, theta, course, cfg.process))
    return tuple(courses)


def hoop_courses(duct: SDuct, cfg: Config, alpha_deg: float) -> tuple[Course, ...]:
    """Hoops (one turn plus a lap of one course width) stepped so that bands meet where the surface is stretched."""
    width = band_width(cfg)
    s_lo, s_hi = ply_limits(duct, cfg)
    phi = np.linspace(-math.pi, math.pi, 361)

    def reach(s: float) -> float:
        """Smallest half-band extent in s [m] round the section at s (the outer side of the bend)."""
        E, _, _, _ = duct.metric_arrays(s, phi)
        return 0.5 * width / float(np.sqrt(np.max(E)))

    stations = [min(s_lo + reach(s_lo), 0.5 * (s_lo + s_hi))]
    while stations[-1] + reach(stations[-1]) < s_hi:
        s = stations[-1]
        nxt = s + 2.0 * reach(s + reach(s))
        stations.append(min(nxt, s_hi))
        if len(stations) > _MAX_COURSES:
            raise InfeasiblePathError("a hoop ply does not reach the trim", cause=f"more than {_MAX_COURSES} hoops")
    phi0 = math.radians(cfg.course.phi0_deg)
    courses = []
    for j, s0 in enumerate(stations):
        turns = 1.0 + width / (2.0 * math.pi * float(duct.radius(s0)))
        start = phi0 + 2.0 * math.pi * _GOLDEN_TURN * j
        course = dataclasses.replace(
            cfg.course,
            kind="constant_angle",
            alpha_deg=math.copysign(90.0, alpha_deg),
            s0_m=float(s0),
            phi0_deg=math.degrees(math.remainder(start, 2.0 * math.pi)),
            turns=turns,
        )
        courses.append(quiet_course(duct, course, cfg.process))
    return tuple(courses)


def offset_courses(duct: SDuct, cfg: Config, alpha_deg: float) -> tuple[Course, ...]:
    """Course 0 the rotational course at phi0, each next the geodesic parallel of its neighbour at one width."""
    alpha, phi0 = math.radians(alpha_deg), math.radians(cfg.course.phi0_deg)
    lo, hi = course_span(duct, cfg, alpha_deg)
    seed_cfg = _course_cfg(duct, cfg, alpha_deg, phi0, "constant_angle")
    s, phi, theta = integrate_courses(duct, "constant_angle", alpha, np.array([phi0]), lo, hi, seed_cfg.spacing_m, 1.0)[
        0
    ]
    courses = [course_from_curve(duct, s, phi, theta, seed_cfg, cfg.process)]
    s_lo, s_hi = ply_limits(duct, cfg)
    rows = np.linspace(s_lo, s_hi, _ROWS)
    first = np.interp(rows, s, phi)
    sign = 0.0
    while len(courses) <= _MAX_COURSES:
        # mirror-symmetric: -alpha plies offset to the other side, so +-alpha plies are mirror images
        side = 1.0 if alpha_deg >= 0.0 else -1.0
        s, phi, theta = _parallel(duct, courses[-1], side * band_width(cfg), lo, hi)
        here = np.interp(rows, s, phi)
        if sign == 0.0:
            sign = math.copysign(1.0, float(np.mean(here - first)))
        if np.all(sign * (here - first) >= 2.0 * math.pi - 1e-9):
            return tuple(courses)
        course = dataclasses.replace(
            seed_cfg, s0_m=float(s[0]), phi0_deg=math.degrees(math.remainder(float(phi[0]), 2.0 * math.pi))
        )
        courses.append(course_from_curve(duct, s, phi, theta, course, cfg.process))
    raise InfeasiblePathError(
        f"offset courses at {alpha_deg:g} deg do not close the circumference",
        cause=f"more than {_MAX_COURSES} courses",
        hint="allowed: part.strategy = 'rotational' or 'steered'",
    )


def _parallel(
    duct: SDuct, course: Course, distance: float, lo: float, hi: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The geodesic parallel at ``|distance|`` [m] (``y_T`` side where > 0), extended or cut to ``lo <= s <= hi``.

    Returns ``(s, phi, theta)`` sampled every ``course.spacing_m`` of its own arc length.
    """
    steps = 4
    turn = math.copysign(0.5 * np.pi, distance)
    y = np.stack([np.asarray(course.s), np.asarray(course.phi), np.asarray(course.alpha) - turn])
    for _ in range(steps):
        y = rk4_step(duct, y, abs(distance) / steps)
    y[2] += turn
    spacing = course.spacing_m
    head = _extend(duct, y[:, 0], -spacing, lambda s: s > lo)
    tail = _extend(duct, y[:, -1], spacing, lambda s: s < hi)
    y = np.concatenate([head[:, ::-1], y, tail], axis=1)
    # the parallel may run off the part past the trims; only the stretch on the ply must be a course
    near = np.flatnonzero((y[0] >= lo - 2.0 * spacing) & (y[0] <= hi + 2.0 * spacing))
    y = y[:, near[0] : near[-1] + 1]
    if np.any(np.diff(y[0]) <= 0.0):
        raise InfeasiblePathError(
            f"the geodesic parallel of a course at {abs(distance) * 1e3:.1f} mm folds",
            cause="s stops increasing along it (a focal line of the offsets)",
            hint="allowed: part.strategy = 'rotational' or 'steered' for this ply",
        )
    arc = arc_length(duct, y[0], y[1])
    l_lo, l_hi = np.interp([lo, hi], y[0], arc)
    grid = l_lo + spacing * np.arange(math.floor((l_hi - l_lo) / spacing + 1e-9) + 1)
    return tuple(np.interp(grid, arc, y[i]) for i in range(3))  # type: ignore[return-value]


def _extend(duct: SDuct, start: FloatArray, step: float, keep_going: object) -> FloatArray:
    """Geodesic continuation from ``start = (s, phi, theta)`` in steps of ``step`` [m] while ``keep_going(s)``."""
    out = []
    y = start.reshape(3, 1)
    while keep_going(float(y[0, 0])):  # type: ignore[operator]
        y = rk4_step(duct, y, step)
        out.append(y[:, 0])
        if len(out) > 10_000:
            break
    return np.array(out).T.reshape(3, -1)
