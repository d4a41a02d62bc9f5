"""The S-inlet mandrel: laws, exact derivatives, curvature and the mesh."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from afpsim.config import MandrelConfig
from afpsim.errors import ConfigError
from afpsim.mandrel import SDuct


def test_published_duct_laws() -> None:
    duct = SDuct.from_config(MandrelConfig(scale=1.0))
    L = 0.4572
    assert duct.length_m == pytest.approx(L)
    assert duct.offset_m == pytest.approx(0.3 * L)
    assert duct.radius(0.0) == pytest.approx(0.0644)
    assert duct.radius(L) == pytest.approx(0.0762)
    # reference/facts.md: smallest bend radius 308.8 mm, steepest slope 25.2 deg at L/2.
    assert duct.min_bend_radius_m == pytest.approx(0.3088, abs=5e-5)
    d = duct.derivatives(np.array([L / 2]), np.array([0.0]))
    c_s = duct.centreline(L / 2 + 1e-7) - duct.centreline(L / 2 - 1e-7)
    assert math.degrees(math.atan2(-c_s[2], c_s[0])) == pytest.approx(25.2, abs=0.05)
    assert d.X.shape == (1, 3)


def test_mandrel_frame_is_on_the_axis_at_mid_length(duct: SDuct) -> None:
    L, H = duct.length_m, duct.offset_m
    np.testing.assert_allclose(duct.centreline(0.0), [-L / 2, 0.0, H / 2], atol=1e-15)
    np.testing.assert_allclose(duct.centreline(L), [L / 2, 0.0, -H / 2], atol=1e-15)
    np.testing.assert_allclose(duct.centreline(L / 2), [0.0, 0.0, 0.0], atol=1e-15)


def test_scaling_k3_gives_the_design_length() -> None:
    assert SDuct.from_config(MandrelConfig(scale=3.0)).length_m == pytest.approx(1.3716)


@pytest.fixture(scope="module")
def samples(duct: SDuct) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(7)
    return rng.uniform(1e-3, duct.length_m - 1e-3, 2000), rng.uniform(-math.pi, math.pi, 2000)


def test_first_and_second_derivatives_match_finite_differences(duct: SDuct, samples) -> None:
    s, phi = samples
    d = duct.derivatives(s, phi)
    h = 1e-5
    np.testing.assert_allclose(d.X, duct.point(s, phi), atol=1e-15)
    fd_s = (duct.point(s + h, phi) - duct.point(s - h, phi)) / (2 * h)
    fd_p = (duct.point(s, phi + h) - duct.point(s, phi - h)) / (2 * h)
    np.testing.assert_allclose(d.X_s, fd_s, atol=1e-9)
    np.testing.assert_allclose(d.X_phi, fd_p, atol=1e-9)
    dp, dm = duct.derivatives(s + h, phi), duct.derivatives(s - h, phi)
    np.testing.assert_allclose(d.X_ss, (dp.X_s - dm.X_s) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(d.X_sphi, (dp.X_phi - dm.X_phi) / (2 * h), atol=1e-8)
    pp, pm = duct.derivatives(s, phi + h), duct.derivatives(s, phi - h)
    np.testing.assert_allclose(d.X_phiphi, (pp.X_phi - pm.X_phi) / (2 * h), atol=1e-8)


def test_parametrisation_is_orthogonal(duct: SDuct, samples) -> None:
    s, phi = samples
    X_s, X_phi = duct.tangents(s, phi)
    cos = np.einsum("ij,ij->i", X_s, X_phi) / (np.linalg.norm(X_s, axis=1) * np.linalg.norm(X_phi, axis=1))
    assert np.max(np.abs(cos)) < 1e-14


def test_normal_matches_finite_difference_surface(duct: SDuct, samples) -> None:
    s, phi = samples
    h = 1e-6
    fd_s = (duct.point(s + h, phi) - duct.point(s - h, phi)) / (2 * h)
    fd_p = (duct.point(s, phi + h) - duct.point(s, phi - h)) / (2 * h)
    n_fd = np.cross(fd_s, fd_p)
    n_fd /= np.linalg.norm(n_fd, axis=1, keepdims=True)
    n = duct.normal(s, phi)
    angle = np.arccos(np.clip(np.einsum("ij,ij->i", n, n_fd), -1, 1))
    assert angle.max() < 1e-7
    # outward: away from the centreline
    radial = duct.point(s, phi) - duct.centreline(s)
    assert np.all(np.einsum("ij,ij->i", n, radial) > 0)


def test_curvature_against_weingarten_finite_differences(duct: SDuct, samples) -> None:
    s, phi = samples
    h = 1e-6
    d = duct.derivatives(s, phi)
    N_s = (duct.normal(s + h, phi) - duct.normal(s - h, phi)) / (2 * h)
    N_p = (duct.normal(s, phi + h) - duct.normal(s, phi - h)) / (2 * h)
    E = np.einsum("ij,ij->i", d.X_s, d.X_s)
    G = np.einsum("ij,ij->i", d.X_phi, d.X_phi)
    curv = duct.curvature(s, phi)
    np.testing.assert_allclose(curv.k_s, -np.einsum("ij,ij->i", N_s, d.X_s) / E, atol=1e-6)
    np.testing.assert_allclose(curv.k_phi, -np.einsum("ij,ij->i", N_p, d.X_phi) / G, atol=1e-6)
    np.testing.assert_allclose(curv.k1 + curv.k2, 2 * curv.mean, atol=1e-12)
    np.testing.assert_allclose(curv.k1 * curv.k2, curv.gaussian, atol=1e-9)


def test_cylinder_curvature_is_exact() -> None:
    cyl = SDuct(length_m=1.0, offset_m=0.0, throat_radius_m=0.2, face_radius_m=0.2)
    s = np.linspace(0, 1, 11)
    curv = cyl.curvature(s, 0.3)
    np.testing.assert_allclose(curv.k_phi, -5.0, atol=1e-12)
    np.testing.assert_allclose(curv.k_s, 0.0, atol=1e-12)
    np.testing.assert_allclose(curv.gaussian, 0.0, atol=1e-12)


@pytest.mark.parametrize("bound", [1e-3, 1e-4])
def test_mesh_is_closed_outward_and_within_the_chordal_bound(duct: SDuct, bound: float) -> None:
    mesh = duct.mesh(bound)
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert mesh.volume > 0.0  # outward normals give a positive signed volume
    s_f, p_f = duct.mesh_face_params(bound)
    n_wall = len(s_f)
    n_face = mesh.face_normals[:n_wall]
    n_true = duct.normal(s_f.mean(axis=1), p_f.mean(axis=1))
    assert np.all(np.einsum("ij,ij->i", n_face, n_true) > 0.99)
    exact_volume_bound = math.pi * max(duct.throat_radius_m, duct.face_radius_m) ** 2 * duct.length_m * 1.1
    assert mesh.volume < exact_volume_bound

    rng = np.random.default_rng(3)
    # mesh -> analytic surface: dense barycentric samples on every wall face region
    k = 150_000
    fi = rng.integers(0, n_wall, k)
    bary = rng.dirichlet([1.0, 1.0, 1.0], k)
    pts = np.einsum("ij,ijk->ik", bary, mesh.triangles[fi])
    _, _, dist = duct.project(pts, np.einsum("ij,ij->i", bary, s_f[fi]), np.einsum("ij,ij->i", bary, p_f[fi]))
    assert np.max(np.abs(dist)) <= bound
    # analytic surface -> mesh
    q = duct.point(rng.uniform(0, duct.length_m, 20_000), rng.uniform(-math.pi, math.pi, 20_000))
    _, d2, _ = trimesh.proximity.closest_point(mesh, q)
    assert np.max(d2) <= bound
    # and the bound is not met by a wide margin only: the mesh is not needlessly fine
    assert np.max(np.abs(dist)) > 0.3 * bound


def test_shape_errors_are_refused() -> None:
    with pytest.raises(ConfigError, match="length_m"):
        SDuct(length_m=0.0, offset_m=0.1, throat_radius_m=0.1, face_radius_m=0.1)
    with pytest.raises(ConfigError, match="throat_radius_m"):
        SDuct(length_m=1.0, offset_m=0.1, throat_radius_m=-0.1, face_radius_m=0.1)
    with pytest.raises(ConfigError, match="folds"):
        SDuct.from_config(MandrelConfig(offset_ratio=2.0))


def test_too_few_sections_for_the_chordal_error_is_refused(duct: SDuct) -> None:
    with pytest.raises(ConfigError, match="n_sections"):
        duct.mesh(1e-4, n_sections=10, n_around=64)
    ns, na = duct.mesh_counts(1e-4)
    assert len(duct.mesh(1e-4, n_sections=ns, n_around=na).faces) == 2 * (ns - 1) * na + 2 * na
