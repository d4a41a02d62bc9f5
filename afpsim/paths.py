"""Desired placement courses on the analytic S-duct surface (DESIGN.md section 4).

A course is the centreline of a tow band, started at ``(s0, phi0)`` with fiber
angle ``alpha`` measured from the local axial direction ``e_s = X_s/|X_s|``
towards ``e_phi = X_phi/|X_phi|``. The parametrisation is orthogonal
(``F = X_s . X_phi = 0``), so with ``E = |X_s|^2``, ``G = |X_phi|^2``, arc length
``l`` and local angle ``theta`` the course obeys

- ``ds/dl = cos(theta) / sqrt(E)``, ``dphi/dl = sin(theta) / sqrt(G)``;
- Liouville's formula for the in-plane (geodesic) curvature, positive towards
  ``N x t``::

      kappa_g = dtheta/dl + (ln G)_s sin(theta) / (2 sqrt(E))
                          - (ln E)_phi cos(theta) / (2 sqrt(G))

  A constant-angle course has ``dtheta/dl = 0``; a geodesic course has
  ``kappa_g = 0``, which fixes ``dtheta/dl``.

The ODE is integrated in arc length on the exact surface (DOP853, tolerances
1e-12, dense output) and stopped by terminal events at the trim limits of s or
after ``turns`` turns round the part. Samples are taken every ``spacing_m`` of
arc length; positions come from the exact surface and frames from its exact
derivatives. Everything is expressed in the mandrel frame M (SI units).

Tool frame T at each sample: ``x_T`` the feed direction (unit tangent t),
``z_T = -N`` (N the outward unit normal), ``y_T = z_T x x_T = -(N x t)``. The
band's *left* edge lies on the ``N x t`` side (left of the feed when looking at
the part from outside), the *right* edge on the ``y_T`` side.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from afpsim.config import Config, CourseConfig, ProcessConfig
from afpsim.contracts import DESIRED_PATH_HEADER
from afpsim.errors import ConfigError, InfeasiblePathError
from afpsim.files import write_csv
from afpsim.mandrel import SDuct
from afpsim.surface_curves import (
    continuous_quaternions,
    geodesic_offset,
    geodesic_rate,
    in_plane_curvature,
    steering_violations,
    tool_frames,
)

FloatArray = NDArray[np.float64]

KINDS = ("constant_angle", "geodesic")
MAX_SAMPLES = 100_000
"""Most samples one course may have: 200 m of course at the default 2 mm spacing (a 100-turn hoop is 72 000).

Generating a course costs about 2 kB and 15 us per sample (measured on the
default duct), planning it far more; the count is known from the course's
length before any sample is made, so a finer spacing is refused at once."""
_BYTES_PER_SAMPLE = 2.0e3
_SECONDS_PER_SAMPLE = 1.5e-5

_RTOL = 1e-12
_ATOL = 1e-12


class SteeringRadiusWarning(UserWarning):
    """A course bends in-plane more tightly than the tows can be steered."""


@dataclass(frozen=True, eq=False)
class Course:
    """One sampled course in the mandrel frame M; arrays are read-only.

    Attributes:
        arc_length: Arc length of each sample from the start [m], shape
            ``(n,)``; ``arc_length[k] = k * spacing_m``.
        s: Surface station of each sample [m], shape ``(n,)``.
        phi: Surface angle round the section, unwrapped [rad], shape ``(n,)``.
        alpha: Local fiber angle from e_s towards e_phi [rad], shape ``(n,)``.
        p_mandrel_tcp: TCP positions on the surface in M [m], shape ``(n, 3)``.
        R_mandrel_tcp: Tool-frame rotations in M, columns ``x_T, y_T, z_T``,
            shape ``(n, 3, 3)``.
        quat_wxyz: The same rotations as unit quaternions (w, x, y, z), signs
            kept continuous along the course, shape ``(n, 4)``.
        kappa_g: In-plane (geodesic) curvature, positive towards ``N x t``
            [1/m], shape ``(n,)``.
        p_mandrel_left: Band edge on the ``N x t`` side in M [m], ``(n, 3)``.
        p_mandrel_right: Band edge on the ``y_T`` side in M [m], ``(n, 3)``.
        sphi_left: ``(s [m], phi [rad])`` of the left edge, ``(n, 2)``.
        sphi_right: ``(s [m], phi [rad])`` of the right edge, ``(n, 2)``.
        length_m: Arc length of the whole course, up to the stop event [m].
        width_m: Band width ``tow_count * tow_width_m`` [m].
        spacing_m: Arc length between samples [m].
        min_radius_m: Smallest steering radius ``1/max|kappa_g|`` found at the
            samples [m] (``inf`` where the course never bends in-plane).
        violations: Arc-length intervals ``(l_start, l_end)`` [m] where the
            steering radius is below ``process.min_steering_radius_m``.
        stop_reason: ``'trim_end'``, ``'trim_start'`` or ``'turns'``.
        course: The course configuration it was generated from.
        process: The process configuration it was checked against.
    """

    arc_length: FloatArray
    s: FloatArray
    phi: FloatArray
    alpha: FloatArray
    p_mandrel_tcp: FloatArray
    R_mandrel_tcp: FloatArray
    quat_wxyz: FloatArray
    kappa_g: FloatArray
    p_mandrel_left: FloatArray
    p_mandrel_right: FloatArray
    sphi_left: FloatArray
    sphi_right: FloatArray
    length_m: float
    width_m: float
    spacing_m: float
    min_radius_m: float
    violations: tuple[tuple[float, float], ...]
    stop_reason: str
    course: CourseConfig
    process: ProcessConfig

    @property
    def n_samples(self) -> int:
        """Number of samples n."""
        return int(self.arc_length.shape[0])

    @property
    def edges(self) -> tuple[FloatArray, FloatArray]:
        """``(p_mandrel_left, p_mandrel_right)``, each ``(n, 3)`` [m]."""
        return self.p_mandrel_left, self.p_mandrel_right


# --------------------------------------------------------------- validation
def trim_limits(duct: SDuct, course: CourseConfig) -> tuple[float, float]:
    """The stations ``(s_lo, s_hi)`` [m] between the trims; trim_start_m from the entry, trim_end_m from the exit.

    Raises:
        ConfigError: the trims meet or overlap on the duct (one line naming both keys and the duct's length).
    """
    L = duct.length_m
    if course.trim_start_m + course.trim_end_m >= L:
        raise ConfigError(
            f"course.trim_start_m = {course.trim_start_m:g} and course.trim_end_m = {course.trim_end_m:g} overlap "
            f"on the {L:g} m duct; allowed: trim_start_m + trim_end_m < {L:g}"
        )
    return course.trim_start_m, L - course.trim_end_m


def _check_inputs(duct: SDuct, course: CourseConfig, process: ProcessConfig) -> tuple[float, float]:
    """Check the inputs at the API boundary; return the trim limits ``(s_lo, s_hi)`` [m]."""
    if course.kind not in KINDS:
        raise ConfigError(
            f"course.kind = {course.kind!r} is not allowed; allowed: one of {', '.join(map(repr, KINDS))}"
        )
    numbers = {
        "course.s0_m": course.s0_m,
        "course.phi0_deg": course.phi0_deg,
        "course.alpha_deg": course.alpha_deg,
        "course.spacing_m": course.spacing_m,
        "course.trim_start_m": course.trim_start_m,
        "course.trim_end_m": course.trim_end_m,
        "course.turns": course.turns,
        "process.tow_width_m": process.tow_width_m,
        "process.min_steering_radius_m": process.min_steering_radius_m,
    }
    for key, value in numbers.items():
        if not math.isfinite(value):
            raise ConfigError(f"{key} = {value!r} must be a finite number")
    if not -90.0 <= course.alpha_deg <= 90.0:
        raise ConfigError(f"course.alpha_deg = {course.alpha_deg!r} is out of range; allowed: -90 <= value <= 90")
    if course.spacing_m <= 0.0:
        raise ConfigError(f"course.spacing_m = {course.spacing_m!r} is out of range; allowed: 0 < value")
    for key, value in (("course.trim_start_m", course.trim_start_m), ("course.trim_end_m", course.trim_end_m)):
        if value < 0.0:
            raise ConfigError(f"{key} = {value!r} is out of range; allowed: 0 <= value")
    if not 0.0 <= course.turns <= 100.0:
        raise ConfigError(f"course.turns = {course.turns!r} is out of range; allowed: 0 <= value <= 100")
    if process.tow_width_m <= 0.0:
        raise ConfigError(f"process.tow_width_m = {process.tow_width_m!r} is out of range; allowed: 0 < value")
    if process.tow_count < 1:
        raise ConfigError(f"process.tow_count = {process.tow_count!r} is out of range; allowed: 1 <= value")
    if process.min_steering_radius_m <= 0.0:
        raise ConfigError(
            f"process.min_steering_radius_m = {process.min_steering_radius_m!r} is out of range; allowed: 0 < value"
        )
    s_lo, s_hi = trim_limits(duct, course)
    if not s_lo <= course.s0_m <= s_hi:
        raise ConfigError(
            f"course.s0_m = {course.s0_m!r} is outside the trim limits; allowed: {s_lo:g} <= value <= {s_hi:g}"
        )
    if abs(course.alpha_deg) == 90.0 and course.turns == 0.0:
        raise ConfigError(
            f"course.turns = 0 must be > 0 for a hoop (course.alpha_deg = {course.alpha_deg:g}) "
            "because it never reaches the trim limits; allowed: 0 < value <= 100"
        )
    return s_lo, s_hi


# ------------------------------------------------------------------- metric
def _length_bound(duct: SDuct, course: CourseConfig, s_lo: float, s_hi: float) -> float:
    """Upper bound of the course length [m], used as the integration horizon."""
    # |X_s| peaks on the inside or the outside of the bend, phi = pi or 0.
    s = np.linspace(0.0, duct.length_m, 2001)[:, None]
    d = duct.derivatives(s, np.array([0.0, np.pi])[None, :])
    sqrt_e_max = float(np.max(np.linalg.norm(d.X_s, axis=-1)))
    r_max = max(duct.throat_radius_m, duct.face_radius_m)
    if course.kind == "geodesic":
        # The angle of a geodesic drifts, so no closed bound exists; allow many
        # passes along and round the duct before calling it a runaway.
        return 100.0 * (sqrt_e_max * (s_hi - s_lo) + 2.0 * math.pi * r_max * max(course.turns, 1.0))
    alpha = math.radians(course.alpha_deg)
    bounds = []
    if abs(course.alpha_deg) < 90.0:
        bounds.append(sqrt_e_max * (s_hi - s_lo) / math.cos(alpha))
    if course.turns > 0.0 and course.alpha_deg != 0.0:
        bounds.append(2.0 * math.pi * r_max * course.turns / abs(math.sin(alpha)))
    return 1.5 * min(bounds) + 1e-3


# -------------------------------------------------------------- integration
def _integrate(
    duct: SDuct, course: CourseConfig, s_lo: float, s_hi: float
) -> tuple[Callable[[FloatArray], FloatArray], float, str]:
    """Integrate the course ODE; return its dense solution, length [m] and stop reason."""
    alpha0 = math.radians(course.alpha_deg)
    phi0 = math.radians(course.phi0_deg)
    hoop = abs(course.alpha_deg) == 90.0
    # cos(pi/2) is 6e-17, not 0: a hoop must stay on its section exactly.
    cos_a = 0.0 if hoop else math.cos(alpha0)
    sin_a = math.copysign(1.0, alpha0) if hoop else math.sin(alpha0)

    rhs: Callable[[float, FloatArray], list[float]]
    if course.kind == "constant_angle":

        def rhs(_l: float, y: FloatArray) -> list[float]:
            E, G, _, _ = duct.metric(y[0], y[1])
            return [cos_a / math.sqrt(E), sin_a / math.sqrt(G), 0.0]

    else:

        def rhs(_l: float, y: FloatArray) -> list[float]:
            E, G, E_phi, G_s = duct.metric(y[0], y[1])
            sqrt_e, sqrt_g = math.sqrt(E), math.sqrt(G)
            c, s = math.cos(y[2]), math.sin(y[2])
            return [c / sqrt_e, s / sqrt_g, E_phi * c / (2.0 * E * sqrt_g) - G_s * s / (2.0 * G * sqrt_e)]

    events: list[Any] = []
    reasons: list[str] = []
    # A constant-angle hoop never changes s; a trim event on it would be 0 == 0 forever.
    if not (hoop and course.kind == "constant_angle"):

        def at_start(_l: float, y: FloatArray) -> float:
            return float(y[0] - s_lo)

        def at_end(_l: float, y: FloatArray) -> float:
            return float(y[0] - s_hi)

        at_start.terminal, at_start.direction = True, -1.0  # type: ignore[attr-defined]
        at_end.terminal, at_end.direction = True, 1.0  # type: ignore[attr-defined]
        events += [at_start, at_end]
        reasons += ["trim_start", "trim_end"]
    if course.turns > 0.0:
        target = 2.0 * math.pi * course.turns

        def wound(_l: float, y: FloatArray) -> float:
            return abs(float(y[1]) - phi0) - target

        wound.terminal, wound.direction = True, 1.0  # type: ignore[attr-defined]
        events.append(wound)
        reasons.append("turns")

    horizon = _length_bound(duct, course, s_lo, s_hi)
    sol = solve_ivp(
        rhs,
        (0.0, horizon),
        [course.s0_m, phi0, alpha0],
        method="DOP853",
        rtol=_RTOL,
        atol=_ATOL,
        dense_output=True,
        events=events or None,
    )
    if sol.status < 0:
        raise InfeasiblePathError(f"course.kind = {course.kind!r}: the course ODE failed ({sol.message})")
    if sol.status == 0:
        raise ConfigError(
            f"course.turns = {course.turns:g}: the course does not end within {horizon:.4g} m (a runaway winding); "
            "allowed: turns > 0, or a start and angle that reach a trim limit"
        )
    hit = next(i for i, t in enumerate(sol.t_events) if len(t))
    return sol.sol, float(sol.t[-1]), reasons[hit]


def _frozen(a: FloatArray) -> FloatArray:
    a = np.ascontiguousarray(a, dtype=float)
    a.setflags(write=False)
    return a


# ------------------------------------------------------------------- public
def generate_course(duct: SDuct, course: CourseConfig, process: ProcessConfig) -> Course:
    """Generate and sample one course on the analytic surface.

    Pure: the result depends on the arguments only.

    Args:
        duct: The mandrel surface.
        course: Start, fiber angle, kind, spacing, trim limits and turns.
        process: Tow width and count (band width) and minimum steering radius.

    Returns:
        The sampled :class:`Course`.

    Raises:
        ConfigError: on an angle outside [-90, 90] deg, a start outside the trim
            limits, overlapping trims, a spacing <= 0 or longer than the course,
            a hoop without ``turns``, or a course of more than ``MAX_SAMPLES``.
        InfeasiblePathError: if the ODE solver fails (not seen on valid ducts).

    Warns:
        SteeringRadiusWarning: once, when the course bends in-plane more
            tightly than ``process.min_steering_radius_m`` anywhere.
    """
    s_lo, s_hi = _check_inputs(duct, course, process)
    dense, length, stop_reason = _integrate(duct, course, s_lo, s_hi)
    n = _sample_count(course, length, s_lo, s_hi)
    arc = np.arange(n, dtype=np.float64) * np.float64(course.spacing_m)
    state = dense(np.minimum(arc, length))
    s, phi = state[0], state[1]
    theta = np.full(n, math.radians(course.alpha_deg)) if course.kind == "constant_angle" else state[2]

    d = duct.derivatives(s, phi)
    R_mandrel_tcp = tool_frames(d, theta)
    rate = np.zeros(n) if course.kind == "constant_angle" else geodesic_rate(d, theta)
    kappa_g = in_plane_curvature(d, theta, rate, R_mandrel_tcp[:, :, 1])

    width = process.tow_count * process.tow_width_m
    # both edges in one batch: the RK4 cost is per-call overhead as much as arithmetic
    s_edge, phi_edge = geodesic_offset(
        duct, np.tile(s, 2), np.tile(phi, 2), np.concatenate([theta + 0.5 * np.pi, theta - 0.5 * np.pi]), 0.5 * width
    )
    out = assemble_course(
        duct,
        arc,
        np.stack([s, phi, theta]),
        d.X,
        R_mandrel_tcp,
        kappa_g,
        (np.stack([s_edge[:n], phi_edge[:n]], axis=-1), np.stack([s_edge[n:], phi_edge[n:]], axis=-1)),
        length,
        stop_reason,
        course,
        process,
    )
    if out.violations:
        worst = int(np.argmax(np.abs(kappa_g)))
        spans = ", ".join(f"[{a:.3f}, {b:.3f}]" for a, b in out.violations)
        warnings.warn(
            f"course bends tighter than process.min_steering_radius_m = {process.min_steering_radius_m:g} m: "
            f"smallest radius {out.min_radius_m:.3g} m at l = {arc[worst]:.3f} m; "
            f"violating arc-length intervals [m]: {spans}",
            SteeringRadiusWarning,
            stacklevel=2,
        )
    return out


def _sample_count(course: CourseConfig, length: float, s_lo: float, s_hi: float) -> int:
    """Samples of a course ``length`` [m] long at ``course.spacing_m``; refuse a degenerate or oversized course."""
    spacing = course.spacing_m
    if length <= 1e-12:
        raise ConfigError(
            f"course.s0_m = {course.s0_m!r} starts on the trim limit the course runs into; "
            f"allowed: {s_lo:g} <= value < {s_hi:g}"
        )
    if spacing > length:
        raise ConfigError(
            f"course.spacing_m = {spacing:g} is larger than the course ({length:.6g} m); "
            f"allowed: 0 < value <= {length:.6g}"
        )
    n = math.floor(length / spacing + 1e-9) + 1
    if n > MAX_SAMPLES:
        raise ConfigError(
            f"course.spacing_m = {spacing:g} gives {n} samples over the {length:.4g} m course "
            f"(estimated {n * _BYTES_PER_SAMPLE / 1e9:.2g} GB and {n * _SECONDS_PER_SAMPLE:.2g} s for the course "
            f"alone, planning far more); allowed: course.spacing_m >= {1.0005 * length / (MAX_SAMPLES - 1):.4g} "
            f"(at most {MAX_SAMPLES} samples)"
        )
    return n


def assemble_course(
    duct: SDuct,
    arc: FloatArray,
    s_phi_theta: FloatArray,
    p_mandrel_tcp: FloatArray,
    R_mandrel_tcp: FloatArray,
    kappa_g: FloatArray,
    edges_sphi: tuple[FloatArray, FloatArray],
    length: float,
    stop_reason: str,
    course: CourseConfig,
    process: ProcessConfig,
) -> Course:
    """The :class:`Course` of a sampled surface curve: frozen arrays, quaternions, steering facts.

    Args:
        duct: The surface.
        arc: Arc length of the samples [m], ``(n,)``.
        s_phi_theta: Surface parameters and feed angle of the samples [m, rad, rad], ``(3, n)``.
        p_mandrel_tcp: Surface points in M [m], ``(n, 3)``.
        R_mandrel_tcp: Tool frames in M, ``(n, 3, 3)``.
        kappa_g: In-plane curvature [1/m], ``(n,)``.
        edges_sphi: ``(s, phi)`` of the left and the right band edge, each ``(n, 2)``.
        length: Arc length of the whole course [m].
        stop_reason: Why it ends (``trim_end``, ``trim_start``, ``turns``).
        course, process: What it was generated from and checked against.
    """
    s, phi, theta = s_phi_theta
    left, right = edges_sphi
    peak = float(np.max(np.abs(kappa_g)))
    return Course(
        arc_length=_frozen(arc),
        s=_frozen(s),
        phi=_frozen(phi),
        alpha=_frozen(theta),
        p_mandrel_tcp=_frozen(p_mandrel_tcp),
        R_mandrel_tcp=_frozen(R_mandrel_tcp),
        quat_wxyz=_frozen(continuous_quaternions(R_mandrel_tcp)),
        kappa_g=_frozen(kappa_g),
        p_mandrel_left=_frozen(duct.point(left[:, 0], left[:, 1])),
        p_mandrel_right=_frozen(duct.point(right[:, 0], right[:, 1])),
        sphi_left=_frozen(np.ascontiguousarray(left)),
        sphi_right=_frozen(np.ascontiguousarray(right)),
        length_m=length,
        width_m=process.tow_count * process.tow_width_m,
        spacing_m=course.spacing_m,
        min_radius_m=math.inf if peak == 0.0 else 1.0 / peak,
        violations=steering_violations(arc, kappa_g, 1.0 / process.min_steering_radius_m),
        stop_reason=stop_reason,
        course=course,
        process=process,
    )


def course_for(cfg: Config) -> Course:
    """The desired course a configuration describes (mandrel, course and process sections)."""
    return generate_course(SDuct.from_config(cfg.mandrel), cfg.course, cfg.process)


def write_desired_path_csv(path: str | Path, course: Course) -> None:
    """Write ``desired_path.csv``: header ``s,x,y,z,qw,qx,qy,qz``, tool poses in M.

    ``s`` is the course arc length [m], ``x, y, z`` the TCP position in M [m],
    ``qw..qz`` the tool-frame orientation in M.
    """
    write_csv(path, DESIRED_PATH_HEADER, np.column_stack([course.arc_length, course.p_mandrel_tcp, course.quat_wxyz]))


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def course_summary(course: Course, generation_time_s: float | None = None) -> dict[str, Any]:
    """JSON-serialisable key facts of a course (SI units, angles in deg where the key says so).

    Args:
        course: The sampled course.
        generation_time_s: Wall time of :func:`generate_course` [s], if timed.
    """
    cfg = course.course
    alpha_deg = np.degrees(course.alpha)
    phi_deg = np.degrees(course.phi)
    out: dict[str, Any] = {
        "kind": cfg.kind,
        "alpha_deg": cfg.alpha_deg,
        "s0_m": cfg.s0_m,
        "phi0_deg": cfg.phi0_deg,
        "length_m": course.length_m,
        "n_samples": course.n_samples,
        "spacing_m": course.spacing_m,
        "stop_reason": course.stop_reason,
        "width_m": course.width_m,
        "tow_count": course.process.tow_count,
        "tow_width_m": course.process.tow_width_m,
        "s_range_m": [float(course.s.min()), float(course.s.max())],
        "phi_range_deg": [float(phi_deg.min()), float(phi_deg.max())],
        "alpha_range_deg": [float(alpha_deg.min()), float(alpha_deg.max())],
        "max_abs_kappa_g_1_m": float(np.max(np.abs(course.kappa_g))),
        "min_steering_radius_m": _finite_or_none(course.min_radius_m),
        "allowed_min_steering_radius_m": course.process.min_steering_radius_m,
        "steering_violations_m": [[a, b] for a, b in course.violations],
        "layup_time_s": course.length_m / course.process.layup_speed_m_s,
    }
    if generation_time_s is not None:
        out["generation_time_s"] = float(generation_time_s)
    return out
