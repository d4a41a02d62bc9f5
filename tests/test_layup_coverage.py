"""Coverage of whole plies: exact cases, the coverage rule's limits, an independent brute-force check."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from afpsim.config import Config, MandrelConfig, PartConfig
from afpsim.layup import PlyCoverage, PlyLayout, analyse_coverage, build_ply
from afpsim.mandrel import SDuct
from afpsim.surface_curves import geodesic_offset

W_TOW = 0.00635
BAND = 8 * W_TOW


def _with_part(cfg: Config, **kw: object) -> Config:
    return dataclasses.replace(cfg, part=dataclasses.replace(cfg.part, **kw))


def _cylinder_cfg(n: int, alpha_deg: float) -> Config:
    """A cylinder whose circumference holds exactly n courses at alpha (a hair less, so n is the count)."""
    radius = n * BAND / (2.0 * math.pi * math.cos(math.radians(alpha_deg))) * (1.0 - 1e-7)
    diameter = 2.0 * radius / 3.0
    mandrel = MandrelConfig(offset_ratio=0.0, base_throat_diameter_m=diameter, base_face_diameter_m=diameter)
    return Config(mandrel=mandrel, part=PartConfig(plies_deg=(alpha_deg,), strategy="rotational"))


@pytest.fixture(scope="module")
def cylinder() -> tuple[Config, PlyLayout, PlyCoverage]:
    cfg = _cylinder_cfg(20, 45.0)
    layout = build_ply(cfg, 0)
    return cfg, layout, analyse_coverage(cfg, layout)


def test_cylinder_ply_abuts_exactly_and_cuts_no_tow(cylinder: tuple[Config, PlyLayout, PlyCoverage]) -> None:
    cfg, layout, cov = cylinder
    assert layout.strategy == "rotational"
    assert len(layout.courses) == 20
    assert cov.summary.tow_cuts == 0 and cov.summary.tow_adds == 0
    assert len(layout.tows) == 20 * 8  # one segment per tow, trim to trim
    # away from the trims (where square tow ends leave their saw-tooth) nothing is open or doubled
    s_lo, s_hi = cfg.course.trim_start_m, SDuct.from_config(cfg.mandrel).length_m - cfg.course.trim_end_m
    interior = (cov.s_m > s_lo + BAND) & (cov.s_m < s_hi - BAND)
    layers = cov.layers[interior]
    assert np.count_nonzero(layers != 1) == 0
    assert cov.summary.overlap_area_share == 0.0
    # the only gap is the saw-tooth of square tow ends on the trims: with c = 0.5 each end leaves a right
    # triangle of legs w/2 inside the ply (w^2/8); raster resolution ~1 mm along the trims
    sawtooth = 20 * 8 * 2 * W_TOW**2 / 8.0 / cov.summary.ply_area_m2
    assert cov.summary.gap_area_share == pytest.approx(sawtooth, rel=0.1)
    assert cov.summary.max_angle_deviation_deg < 1e-6  # offset tows of a helix keep its angle on a cylinder


def test_ply_area_is_the_analytic_area_between_the_trims(cfg: Config) -> None:
    layout = build_ply(_with_part(cfg, plies_deg=(90.0,), raster_cell_m=0.002), 0)
    cov = analyse_coverage(_with_part(cfg, plies_deg=(90.0,), raster_cell_m=0.002), layout)
    duct = SDuct.from_config(cfg.mandrel)
    s_lo, s_hi = cfg.course.trim_start_m, duct.length_m - cfg.course.trim_end_m
    x, w = np.polynomial.legendre.leggauss(64)
    s = s_lo + 0.5 * (s_hi - s_lo) * (x + 1.0)
    phi = math.pi * (x + 1.0)
    E, G, _, _ = duct.metric_arrays(s[:, None], phi[None, :])
    exact = float(np.einsum("i,j,ij->", w, w, np.sqrt(E * G)) * 0.5 * (s_hi - s_lo) * math.pi)
    assert cov.summary.ply_area_m2 == pytest.approx(exact, rel=1e-3)
    # Pappus for a tube: round a section the bend term of sqrt(E) averages out, so the area is
    # int 2 pi R |c'| ds up to the radius slope (R' <= 0.05 here: a few 1e-4)
    z1 = np.gradient(duct.centreline(s)[:, 2], s)
    pappus = float(np.sum(w * 2.0 * math.pi * duct.radius(s) * np.sqrt(1.0 + z1**2)) * 0.5 * (s_hi - s_lo))
    assert exact == pytest.approx(pappus, rel=2e-3)


@pytest.mark.parametrize("coverage", [0.0, 1.0])
def test_coverage_rule_limits(cfg: Config, coverage: float) -> None:
    """c = 0 lays no tow over another (zero overlap), c = 1 leaves nothing open (zero gap)."""
    c = _with_part(cfg, plies_deg=(45.0,), coverage=coverage)
    cov = analyse_coverage(c, build_ply(c, 0))
    if coverage == 0.0:
        assert cov.summary.overlap_area_share == 0.0
        assert cov.summary.gap_area_share > 0.02  # the price: every partly covered tow is cut
    else:
        assert cov.summary.gap_area_share == 0.0
        assert cov.summary.overlap_area_share > 0.02


def _brute_force_layers(cfg: Config, layout: PlyLayout, s: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Tows over each surface point, by testing it against every laid tow segment's footprint.

    Independent of the raster: tow centrelines from afpsim.paths' own geodesic offset, footprints as
    the points within w/2 across the tow (3-D, in the tangent plane) and between the segment's ends.
    """
    duct = SDuct.from_config(cfg.mandrel)
    w, n = cfg.process.tow_width_m, cfg.process.tow_count
    q = duct.point(s, phi)
    normal_q = duct.normal(s, phi)
    pts, tangents, arcs, keys = [], [], [], []
    for c, course in enumerate(layout.courses):
        for k in range(n):
            d = (k + 0.5 - 0.5 * n) * w
            theta = np.asarray(course.alpha) + (-0.5 * np.pi if d > 0 else 0.5 * np.pi)
            ts, tp = geodesic_offset(duct, np.asarray(course.s), np.asarray(course.phi), theta, abs(d))
            p = duct.point(ts, tp)
            pts.append(p)
            tangents.append(np.gradient(p, axis=0))
            arcs.append(np.asarray(course.arc_length))
            keys.append(np.full(len(p), c * n + k))
    P, T, A, K = (np.concatenate(x) for x in (pts, tangents, arcs, keys))
    T /= np.linalg.norm(T, axis=1, keepdims=True)
    h = layout.courses[0].spacing_m
    pairs = cKDTree(P).query_ball_point(q, r=math.hypot(0.5 * w, h) * 1.01)
    qi = np.repeat(np.arange(len(q)), [len(x) for x in pairs])
    pj = np.concatenate([np.asarray(x, dtype=int) for x in pairs])
    rel = q[qi] - P[pj]
    along = np.einsum("ij,ij->i", rel, T[pj])
    across = np.einsum("ij,ij->i", rel, np.cross(normal_q[qi], T[pj]))
    l_at = A[pj] + along
    t = layout.tows
    seg_key = t.course * n + t.tow
    inside = (np.abs(along) <= 0.5 * h) & (np.abs(across) <= 0.5 * w)
    layers = np.zeros(len(q), dtype=int)
    hit_q, hit_seg = [], []
    for m in range(len(t)):
        sel = inside & (K[pj] == seg_key[m]) & (l_at >= t.s_start[m]) & (l_at < t.s_end[m])
        hit_q.append(np.unique(qi[sel]))
        hit_seg.append(np.full(len(hit_q[-1]), m))
    np.add.at(layers, np.concatenate(hit_q), 1)
    return layers


@pytest.mark.slow
def test_coverage_agrees_with_brute_force(default_book: dict[int, tuple[PlyLayout, PlyCoverage]], cfg: Config) -> None:
    layout, cov = default_book[0]
    duct = SDuct.from_config(cfg.mandrel)
    s_lo, s_hi = cfg.course.trim_start_m, duct.length_m - cfg.course.trim_end_m
    rng = np.random.default_rng(11)
    m = 180  # jittered m x m strata over (s, phi)
    i, j = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
    s = s_lo + (s_hi - s_lo) * (i.ravel() + rng.random(m * m)) / m
    phi = 2.0 * math.pi * (j.ravel() + rng.random(m * m)) / m
    E, G, _, _ = duct.metric_arrays(s, phi)
    weight = np.sqrt(E * G)
    layers = _brute_force_layers(cfg, layout, s, phi)
    gap = float(np.sum(weight * (layers == 0)) / np.sum(weight))
    overlap = float(np.sum(weight * (layers >= 2)) / np.sum(weight))
    assert gap == pytest.approx(cov.summary.gap_area_share, abs=0.002)
    assert overlap == pytest.approx(cov.summary.overlap_area_share, abs=0.002)
    assert 0.005 < gap < 0.1 and 0.005 < overlap < 0.1  # a real ply, not an empty or doubled one
