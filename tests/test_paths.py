"""Tests of afpsim.paths: every assertion compares with an independent computation."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import trimesh
from scipy.integrate import solve_ivp

from afpsim.app.commands import write_path_outputs
from afpsim.config import Config, CourseConfig, ProcessConfig
from afpsim.contracts import DESIRED_PATH_HEADER
from afpsim.errors import ConfigError
from afpsim.mandrel import SDuct
from afpsim.paths import (
    Course,
    SteeringRadiusWarning,
    course_summary,
    generate_course,
    write_desired_path_csv,
)

ROOT = Path(__file__).resolve().parents[1]
CFG = Config()
DUCT = SDuct.from_config(CFG.mandrel)
CYLINDER = SDuct(length_m=1.0, offset_m=0.0, throat_radius_m=0.2, face_radius_m=0.2)
# A straight duct of varying radius: a surface of revolution about the x axis of M.
FLARE = SDuct(length_m=1.0, offset_m=0.0, throat_radius_m=0.15, face_radius_m=0.25)


def make(duct: SDuct = DUCT, process: ProcessConfig = CFG.process, **changes: object) -> Course:
    # dataclasses.replace on purpose: it skips the config range checks, so the
    # function's own validation is what the bad-input tests see.
    course = dataclasses.replace(CourseConfig(), **changes)  # type: ignore[arg-type]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SteeringRadiusWarning)
        return generate_course(duct, course, process)


@pytest.fixture(scope="module")
def courses() -> dict[str, tuple[SDuct, Course]]:
    return {
        "default": (DUCT, make()),
        "negative": (DUCT, make(alpha_deg=-30.0, phi0_deg=100.0)),
        "steep": (DUCT, make(alpha_deg=75.0, phi0_deg=-40.0)),
        "geodesic": (DUCT, make(kind="geodesic", alpha_deg=30.0, phi0_deg=20.0)),
        "hoop": (DUCT, make(alpha_deg=90.0, s0_m=0.7, turns=1.0)),
        "flare_geodesic": (FLARE, make(FLARE, kind="geodesic", alpha_deg=50.0, phi0_deg=10.0)),
    }


NAMES = ["default", "negative", "steep", "geodesic", "hoop", "flare_geodesic"]


def fd_first(p: np.ndarray, h: float) -> np.ndarray:
    """Fourth-order central first derivative at the interior samples 2..n-3."""
    return (-p[4:] + 8.0 * p[3:-1] - 8.0 * p[1:-3] + p[:-4]) / (12.0 * h)


def fd_second(p: np.ndarray, h: float) -> np.ndarray:
    """Fourth-order central second derivative at the interior samples 2..n-3."""
    return (-p[4:] + 16.0 * p[3:-1] - 30.0 * p[2:-2] + 16.0 * p[1:-3] - p[:-4]) / (12.0 * h * h)


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def angle_to_axis(duct: SDuct, s: np.ndarray, phi: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Angle of tangent vectors from e_s towards e_phi [rad]."""
    d = duct.derivatives(s, phi)
    return np.arctan2(np.einsum("ij,ij->i", t, unit(d.X_phi)), np.einsum("ij,ij->i", t, unit(d.X_s)))


# ------------------------------------------------------------------ surface
def test_closed_form_metric_matches_exact_derivatives() -> None:
    s = np.linspace(0.0, DUCT.length_m, 37)
    phi = np.linspace(-math.pi, math.pi, 29)
    for si in s:
        d = DUCT.derivatives(si, phi)
        E = np.einsum("ij,ij->i", d.X_s, d.X_s)
        G = np.einsum("ij,ij->i", d.X_phi, d.X_phi)
        E_phi = 2.0 * np.einsum("ij,ij->i", d.X_s, d.X_sphi)
        G_s = 2.0 * np.einsum("ij,ij->i", d.X_phi, d.X_sphi)
        got = np.array([DUCT.metric(float(si), float(p)) for p in phi])
        np.testing.assert_allclose(got[:, 0], E, rtol=1e-13)
        np.testing.assert_allclose(got[:, 1], G, rtol=1e-13)
        np.testing.assert_allclose(got[:, 2], E_phi, rtol=1e-11, atol=1e-13)
        np.testing.assert_allclose(got[:, 3], G_s, rtol=1e-11, atol=1e-13)


@pytest.mark.parametrize("name", NAMES)
def test_samples_and_edges_lie_on_analytic_surface(courses: dict[str, tuple[SDuct, Course]], name: str) -> None:
    duct, c = courses[name]
    for p, sphi in (
        (c.p_mandrel_tcp, np.column_stack([c.s, c.phi])),
        (c.p_mandrel_left, c.sphi_left),
        (c.p_mandrel_right, c.sphi_right),
    ):
        s, phi, dist = duct.project(p, sphi[:, 0] + 0.01, sphi[:, 1] - 0.02)
        assert np.max(np.abs(dist)) <= 1e-9
        np.testing.assert_allclose(s, sphi[:, 0], atol=1e-9)
        np.testing.assert_allclose(phi, sphi[:, 1], atol=1e-9)


def test_samples_within_chordal_bound_of_mesh(courses: dict[str, tuple[SDuct, Course]]) -> None:
    chordal = CFG.mandrel.chordal_error_m
    mesh = DUCT.mesh(chordal)
    for name in ("default", "geodesic", "hoop"):
        p = courses[name][1].p_mandrel_tcp
        _, distance, _ = trimesh.proximity.closest_point(mesh, p)
        assert np.max(distance) <= chordal


# ------------------------------------------------------------------- frames
@pytest.mark.parametrize("name", NAMES)
def test_frames_orthonormal_right_handed_and_normal(courses: dict[str, tuple[SDuct, Course]], name: str) -> None:
    duct, c = courses[name]
    R = c.R_mandrel_tcp
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    n = duct.normal(c.s, c.phi)
    z = R[:, :, 2]
    tilt = np.arctan2(np.linalg.norm(np.cross(z, -n), axis=-1), np.einsum("ij,ij->i", z, -n))
    assert np.max(tilt) <= 1e-9
    assert np.max(np.abs(np.einsum("ij,ij->i", R[:, :, 0], n))) <= 1e-12


@pytest.mark.parametrize("name", NAMES)
def test_quaternions_match_rotations(courses: dict[str, tuple[SDuct, Course]], name: str) -> None:
    R, q = courses[name][1].R_mandrel_tcp, courses[name][1].quat_wxyz
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-14)
    w, x, y, z = q.T
    R_q = np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )
    np.testing.assert_allclose(R_q, R, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) > 0.0)


# ------------------------------------------------------------ constant angle
@pytest.mark.parametrize("name", ["default", "negative", "steep", "hoop"])
def test_constant_angle_holds_alpha(courses: dict[str, tuple[SDuct, Course]], name: str) -> None:
    duct, c = courses[name]
    alpha = math.radians(c.course.alpha_deg)
    from_frames = angle_to_axis(duct, c.s, c.phi, c.R_mandrel_tcp[:, :, 0])
    assert np.max(np.abs(from_frames - alpha)) <= 1e-6
    # independent of the frames: tangent from 4th-order differences of the sampled positions
    t_fd = fd_first(c.p_mandrel_tcp, c.spacing_m)
    from_positions = angle_to_axis(duct, c.s[2:-2], c.phi[2:-2], t_fd)
    assert np.max(np.abs(from_positions - alpha)) <= 1e-7


@pytest.mark.parametrize("alpha_deg", [45.0, 60.0, -20.0])
def test_constant_angle_on_cylinder_is_the_closed_form_helix(alpha_deg: float) -> None:
    R, L = CYLINDER.throat_radius_m, CYLINDER.length_m
    phi0 = math.radians(30.0)
    c = make(CYLINDER, alpha_deg=alpha_deg, s0_m=0.1, phi0_deg=30.0)
    a = math.radians(alpha_deg)
    assert c.length_m == pytest.approx((L - 0.05 - 0.1) / math.cos(a), rel=1e-12)
    s = 0.1 + c.arc_length * math.cos(a)
    phi = phi0 + c.arc_length * math.sin(a) / R
    helix = np.column_stack([s - 0.5 * L, R * np.sin(phi), R * np.cos(phi)])
    assert np.max(np.linalg.norm(c.p_mandrel_tcp - helix, axis=-1)) <= 1e-9
    pitch = 2.0 * math.pi * R / math.tan(abs(a))
    axial_per_rad = np.polyfit(
        np.unwrap(np.arctan2(c.p_mandrel_tcp[:, 1], c.p_mandrel_tcp[:, 2])), c.p_mandrel_tcp[:, 0], 1
    )[0]
    assert abs(axial_per_rad) * 2.0 * math.pi == pytest.approx(pitch, rel=1e-9)


def test_band_edges_on_cylinder_are_the_unrolled_offsets() -> None:
    R = CYLINDER.throat_radius_m
    c = make(CYLINDER, alpha_deg=40.0, s0_m=0.1)
    a, h = math.radians(40.0), 0.5 * c.width_m
    assert c.width_m == pytest.approx(CFG.process.tow_count * CFG.process.tow_width_m, rel=1e-15)
    # a cylinder unrolls isometrically onto the plane, where geodesics are straight lines
    left = CYLINDER.point(c.s - h * math.sin(a), c.phi + h * math.cos(a) / R)
    right = CYLINDER.point(c.s + h * math.sin(a), c.phi - h * math.cos(a) / R)
    assert np.max(np.linalg.norm(c.p_mandrel_left - left, axis=-1)) <= 1e-9
    assert np.max(np.linalg.norm(c.p_mandrel_right - right, axis=-1)) <= 1e-9


def test_band_edges_on_s_duct(courses: dict[str, tuple[SDuct, Course]]) -> None:
    c = courses["default"][1]
    h = 0.5 * c.width_m
    y_t = c.R_mandrel_tcp[:, :, 1]
    for edge, side in ((c.p_mandrel_left, -1.0), (c.p_mandrel_right, 1.0)):
        v = edge - c.p_mandrel_tcp
        chord = np.linalg.norm(v, axis=-1)
        # a chord is shorter than its geodesic by about kappa^2 h^3 / 24 (kappa <= 1/R_min ~ 5.2 1/m)
        assert np.all(chord <= h + 1e-12)
        assert np.all(chord >= h * (1.0 - (5.2 * h) ** 2 / 24.0 * 1.5))
        assert np.all(side * np.einsum("ij,ij->i", v, y_t) / chord > 0.99)


# -------------------------------------------------------- in-plane curvature
@pytest.mark.parametrize("name", NAMES)
def test_kappa_g_matches_finite_differences(courses: dict[str, tuple[SDuct, Course]], name: str) -> None:
    duct, c = courses[name]
    h = c.spacing_m
    t = unit(fd_first(c.p_mandrel_tcp, h))
    accel = fd_second(c.p_mandrel_tcp, h)
    n = duct.normal(c.s[2:-2], c.phi[2:-2])
    kappa_fd = np.einsum("ij,ij->i", accel, np.cross(n, t))
    assert np.max(np.abs(kappa_fd - c.kappa_g[2:-2])) <= 1e-6
    if c.course.kind == "geodesic":
        assert np.max(np.abs(kappa_fd)) <= 1e-6
        assert np.max(np.abs(c.kappa_g)) <= 1e-9


@pytest.mark.parametrize("alpha_deg", [30.0, -60.0])
def test_constant_angle_kappa_g_on_surface_of_revolution(alpha_deg: float) -> None:
    c = make(FLARE, alpha_deg=alpha_deg)
    h = 1e-5
    dr = (FLARE.radius(c.s + h) - FLARE.radius(c.s - h)) / (2.0 * h)
    # facts.md: kappa_g = sin(a) (dr/ds_m) / r with ds_m the meridian arc length
    expected = math.sin(math.radians(alpha_deg)) * dr / np.sqrt(1.0 + dr**2) / FLARE.radius(c.s)
    np.testing.assert_allclose(c.kappa_g, expected, atol=1e-8)


@pytest.mark.parametrize("alpha_deg", [50.0, -35.0, 80.0])
def test_geodesic_obeys_clairaut(alpha_deg: float) -> None:
    c = make(FLARE, kind="geodesic", alpha_deg=alpha_deg)
    p = c.p_mandrel_tcp
    r = np.hypot(p[:, 1], p[:, 2])
    e_circ = np.column_stack([np.zeros(len(p)), p[:, 2], -p[:, 1]]) / r[:, None]
    invariant = r * np.einsum("ij,ij->i", c.R_mandrel_tcp[:, :, 0], e_circ)
    assert np.max(np.abs(invariant / invariant[0] - 1.0)) <= 1e-8
    t_fd = unit(fd_first(p, c.spacing_m))
    invariant_fd = r[2:-2] * np.einsum("ij,ij->i", t_fd, e_circ[2:-2])
    assert np.max(np.abs(invariant_fd / invariant[0] - 1.0)) <= 1e-7


# ------------------------------------------------------------------ spacing
def test_spacing_is_arc_length_by_reintegration_in_s(courses: dict[str, tuple[SDuct, Course]]) -> None:
    c = courses["default"][1]
    a = math.radians(c.course.alpha_deg)

    def rhs(s: float, y: np.ndarray) -> list[float]:
        d = DUCT.derivatives(s, y[0])
        sqrt_e, sqrt_g = float(np.linalg.norm(d.X_s)), float(np.linalg.norm(d.X_phi))
        return [math.tan(a) * sqrt_e / sqrt_g, sqrt_e / math.cos(a)]

    sol = solve_ivp(rhs, (c.s[0], c.s[-1]), [c.phi[0], 0.0], method="Radau", rtol=1e-12, atol=1e-13, t_eval=c.s)
    assert sol.success
    np.testing.assert_allclose(sol.y[0], c.phi, atol=1e-9)
    assert np.max(np.abs(np.diff(sol.y[1]) / c.spacing_m - 1.0)) <= 1e-6


@pytest.mark.parametrize("name", NAMES)
def test_spacing_is_arc_length_by_curvature_corrected_chords(
    courses: dict[str, tuple[SDuct, Course]], name: str
) -> None:
    duct, c = courses[name]
    d = duct.derivatives(c.s, c.phi)
    n = unit(np.cross(d.X_s, d.X_phi))
    t = c.R_mandrel_tcp[:, :, 0]
    ts, tp = np.einsum("ij,ij->i", t, unit(d.X_s)), np.einsum("ij,ij->i", t, unit(d.X_phi))
    E, G = np.einsum("ij,ij->i", d.X_s, d.X_s), np.einsum("ij,ij->i", d.X_phi, d.X_phi)
    kappa_n = (
        np.einsum("ij,ij->i", d.X_ss, n) * ts**2 / E
        + 2.0 * np.einsum("ij,ij->i", d.X_sphi, n) * ts * tp / np.sqrt(E * G)
        + np.einsum("ij,ij->i", d.X_phiphi, n) * tp**2 / G
    )
    kappa = np.sqrt(kappa_n**2 + c.kappa_g**2)
    k_mid = 0.5 * (kappa[1:] + kappa[:-1])
    chord = np.linalg.norm(np.diff(c.p_mandrel_tcp, axis=0), axis=-1)
    arc = 2.0 * np.arcsin(0.5 * k_mid * chord) / k_mid
    assert np.max(np.abs(arc / c.spacing_m - 1.0)) <= 1e-6
    np.testing.assert_allclose(c.arc_length, np.arange(c.n_samples) * c.spacing_m, rtol=0, atol=1e-15 * c.length_m)
    assert c.arc_length[-1] <= c.length_m < c.arc_length[-1] + c.spacing_m


# ------------------------------------------------------- stops, hoops, turns
def test_default_course_runs_between_the_trims(courses: dict[str, tuple[SDuct, Course]]) -> None:
    c = courses["default"][1]
    assert c.stop_reason == "trim_end"
    assert c.s[0] == 0.05
    s_hi = DUCT.length_m - 0.05
    assert s_hi - c.spacing_m <= c.s[-1] <= s_hi
    assert np.all(np.diff(c.s) > 0.0)
    assert 800 <= c.n_samples <= 2000


@pytest.mark.parametrize("alpha_deg", [90.0, -90.0])
def test_hoop_winds_its_turns_on_one_section(alpha_deg: float) -> None:
    c = make(alpha_deg=alpha_deg, s0_m=0.7, turns=1.0)
    r = float(DUCT.radius(0.7))
    assert c.stop_reason == "turns"
    assert np.all(c.s == 0.7)
    assert c.length_m == pytest.approx(2.0 * math.pi * r, rel=1e-10)
    assert c.n_samples == math.floor(2.0 * math.pi * r / c.spacing_m) + 1
    np.testing.assert_allclose(c.phi - c.phi[0], math.copysign(1.0, alpha_deg) * c.arc_length / r, atol=1e-10)


def test_turns_stop_a_steep_helix() -> None:
    c = make(alpha_deg=80.0, turns=0.75)
    assert c.stop_reason == "turns"
    wound = c.phi[-1] - c.phi[0]
    r_min = min(DUCT.throat_radius_m, DUCT.face_radius_m)
    assert 1.5 * math.pi - c.spacing_m / r_min <= wound <= 1.5 * math.pi


def test_generation_is_deterministic() -> None:
    a, b = make(kind="geodesic"), make(kind="geodesic")
    assert a.length_m == b.length_m
    np.testing.assert_array_equal(a.p_mandrel_tcp, b.p_mandrel_tcp)
    np.testing.assert_array_equal(a.quat_wxyz, b.quat_wxyz)
    with pytest.raises(ValueError):
        a.p_mandrel_tcp[0, 0] = 1.0


# ------------------------------------------------------------------ steering
def test_steering_violations_are_reported_once(courses: dict[str, tuple[SDuct, Course]]) -> None:
    ref = courses["default"][1]
    limit = 1.3 * ref.min_radius_m
    process = dataclasses.replace(CFG.process, min_steering_radius_m=limit)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        c = generate_course(DUCT, CourseConfig(), process)
    assert [w.category for w in caught] == [SteeringRadiusWarning]
    assert "process.min_steering_radius_m" in str(caught[0].message)
    assert c.violations
    inside = np.zeros(c.n_samples, dtype=bool)
    for a, b in c.violations:
        assert a < b
        inside |= (c.arc_length >= a) & (c.arc_length <= b)
    np.testing.assert_array_equal(inside, np.abs(c.kappa_g) > 1.0 / limit)
    assert c.min_radius_m == pytest.approx(1.0 / np.max(np.abs(c.kappa_g)))

    relaxed = dataclasses.replace(CFG.process, min_steering_radius_m=0.9 * ref.min_radius_m)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert generate_course(DUCT, CourseConfig(), relaxed).violations == ()


# ----------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("changes", "key", "phrase"),
    [
        ({"alpha_deg": 95.0}, "course.alpha_deg", "-90 <= value <= 90"),
        ({"alpha_deg": -90.5}, "course.alpha_deg", "-90 <= value <= 90"),
        ({"s0_m": 2.0}, "course.s0_m", "outside the trim limits; allowed: 0.05 <= value <= 1.3216"),
        ({"s0_m": 0.01}, "course.s0_m", "outside the trim limits"),
        ({"spacing_m": 0.0}, "course.spacing_m", "0 < value"),
        ({"spacing_m": -0.002}, "course.spacing_m", "0 < value"),
        ({"spacing_m": 5.0, "phi0_deg": 0.0}, "course.spacing_m", "is larger than the course (1.8644"),
        ({"trim_start_m": 0.8, "trim_end_m": 0.6}, "course.trim_start_m", "overlap"),
        ({"trim_end_m": -0.1}, "course.trim_end_m", "0 <= value"),
        ({"alpha_deg": 90.0}, "course.turns", "hoop"),
        ({"kind": "spiral"}, "course.kind", "'constant_angle', 'geodesic'"),
        ({"phi0_deg": math.nan}, "course.phi0_deg", "finite"),
        ({"s0_m": DUCT.length_m - 0.05}, "course.s0_m", "starts on the trim limit"),
        ({"spacing_m": 1e-6}, "course.spacing_m", "samples"),
    ],
)
def test_bad_input_raises_one_line_config_error(changes: dict[str, Any], key: str, phrase: str) -> None:
    with pytest.raises(ConfigError) as info:
        make(**changes)
    message = str(info.value)
    assert message.startswith(key), message
    assert phrase in message, message
    assert "\n" not in message


def test_bad_process_raises_config_error() -> None:
    with pytest.raises(ConfigError, match=r"^process\.min_steering_radius_m = 0\.0 "):
        make(process=dataclasses.replace(CFG.process, min_steering_radius_m=0.0))


# ------------------------------------------------------------------- outputs
def test_desired_path_csv_round_trip(courses: dict[str, tuple[SDuct, Course]], tmp_path: Path) -> None:
    c = courses["geodesic"][1]
    path = tmp_path / "desired_path.csv"
    write_desired_path_csv(path, c)
    lines = path.read_text().splitlines()
    assert lines[0] == "s,x,y,z,qw,qx,qy,qz" == ",".join(DESIRED_PATH_HEADER)
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert data.shape == (c.n_samples, 8)
    np.testing.assert_allclose(data[:, 0], c.arc_length, atol=1e-12)
    np.testing.assert_allclose(data[:, 1:4], c.p_mandrel_tcp, atol=1e-11)
    np.testing.assert_allclose(data[:, 4:], c.quat_wxyz, atol=1e-11)


def test_write_path_outputs(tmp_path: Path) -> None:
    out = tmp_path / "out"
    summary = write_path_outputs(CFG, out)
    assert sorted(p.name for p in out.iterdir()) == ["course.png", "desired_path.csv"]
    assert (out / "course.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = (out / "desired_path.csv").read_text().splitlines()
    assert len(rows) - 1 == summary["n_samples"]
    text = json.dumps(summary, allow_nan=False)
    assert json.loads(text)["length_m"] == pytest.approx(summary["length_m"])
    assert summary["width_m"] == pytest.approx(0.0508)
    assert summary["generation_time_s"] > 0.0


def test_write_path_outputs_adds_nothing_on_bad_input(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    bad = dataclasses.replace(CFG, course=dataclasses.replace(CFG.course, s0_m=2.0))
    with pytest.raises(ConfigError):
        write_path_outputs(bad, out)
    assert [p.name for p in out.iterdir()] == ["keep.txt"]


def test_course_summary_is_json(courses: dict[str, tuple[SDuct, Course]]) -> None:
    for _, c in courses.values():
        summary = course_summary(c, 0.01)
        json.dumps(summary, allow_nan=False)
        assert summary["n_samples"] == c.n_samples
        assert summary["steering_violations_m"] == [list(v) for v in c.violations]


# ----------------------------------------------------------------------- CLI
def _cli_has_path_command() -> bool:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    try:
        done = subprocess.run(
            [sys.executable, "-m", "afpsim", "path", "--help"], cwd=ROOT, env=env, capture_output=True, timeout=60
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0


@pytest.mark.parametrize(
    ("toml", "key"),
    [("[course]\ns0_m = 2.0\n", "course.s0_m"), ("[course]\nalpha_deg = 95.0\n", "course.alpha_deg")],
)
def test_cli_path_bad_input_exits_2(tmp_path: Path, toml: str, key: str) -> None:
    if not _cli_has_path_command():
        pytest.skip("afpsim.app.cli has no 'path' command yet")
    config = tmp_path / "bad.toml"
    config.write_text(toml)
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    done = subprocess.run(
        [sys.executable, "-m", "afpsim", "path", "--config", str(config), "--out", str(out)],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    stderr = done.stderr.strip()
    assert len(stderr.splitlines()) == 1, stderr
    assert key in stderr
    assert "Traceback" not in done.stderr
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
