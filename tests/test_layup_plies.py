"""Ply book: strategies, course counts, steering, tow segments as a property of the ply."""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest

from afpsim.config import Config, ConfigError, config_from_dict
from afpsim.layup import PlyCoverage, PlyLayout, build_ply
from afpsim.layup.strategies import course_count, integrate_courses, rotational_courses
from afpsim.mandrel import SDuct
from afpsim.paths import generate_course

Book = dict[int, tuple[PlyLayout, PlyCoverage]]


def _with_part(cfg: Config, **kw: object) -> Config:
    return dataclasses.replace(cfg, part=dataclasses.replace(cfg.part, **kw))


def test_part_config_is_validated() -> None:
    cfg = config_from_dict({"part": {"plies_deg": [0, 45, 90], "coverage": 0.25}})
    assert cfg.part.plies_deg == (0.0, 45.0, 90.0)
    for bad, key in (
        ({"plies_deg": [0.0, 95.0]}, "part.plies_deg[1]"),
        ({"plies_deg": []}, "part.plies_deg"),
        ({"strategy": "spiral"}, "part.strategy"),
        ({"coverage": -0.1}, "part.coverage"),
        ({"min_tow_length_m": -1.0}, "part.min_tow_length_m"),
        ({"bogus": 1}, "part.bogus"),
    ):
        with pytest.raises(ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
            config_from_dict({"part": bad})


def test_ply_index_out_of_range(cfg: Config) -> None:
    with pytest.raises(ConfigError, match="allowed: 0 <= value <= 3"):
        build_ply(cfg, 4)


def test_vectorised_course_matches_generate_course(cfg: Config, duct: SDuct) -> None:
    """The strategies' RK4 + Hermite integration and afpsim.paths' DOP853 give the same constant-angle course."""
    course_cfg = dataclasses.replace(cfg.course, s0_m=0.05, phi0_deg=30.0, alpha_deg=45.0)
    ref = generate_course(duct, course_cfg, cfg.process)
    s, phi, theta = integrate_courses(
        duct,
        "constant_angle",
        math.radians(45.0),
        np.array([math.radians(30.0)]),
        0.05,
        duct.length_m - 0.05,
        cfg.course.spacing_m,
        1.0,
    )[0]
    n = min(len(s), ref.n_samples)
    assert np.max(np.abs(s[:n] - ref.s[:n])) < 1e-8
    assert np.max(np.abs(phi[:n] - ref.phi[:n])) < 1e-8
    assert np.all(theta == math.radians(45.0))


def test_rotational_count_is_the_smallest_that_closes(cfg: Config, duct: SDuct) -> None:
    """n courses keep every neighbour within a course width across the fiber; n - 1 do not (checked exactly)."""
    n = course_count(duct, cfg, 45.0, "constant_angle")
    width = cfg.process.tow_count * cfg.process.tow_width_m
    rows = np.linspace(0.06, duct.length_m - 0.06, 300)

    def widest(m: int) -> float:
        phi0 = math.radians(cfg.course.phi0_deg) + 2 * math.pi * np.arange(m) / m
        courses = [
            generate_course(
                duct,
                dataclasses.replace(
                    cfg.course,
                    s0_m=0.0,
                    trim_start_m=0.0,
                    trim_end_m=0.0,
                    phi0_deg=math.degrees(math.remainder(p, 2 * math.pi)),
                ),
                cfg.process,
            )
            for p in phi0
        ]
        phi = np.stack([np.interp(rows, c.s, np.unwrap(c.phi)) for c in courses], axis=1)
        # unwrap start angles continuously round the part
        phi += (phi0 - np.array([c.phi[0] for c in courses]))[None, :]
        gaps = np.diff(np.concatenate([phi, phi[:, :1] + 2 * math.pi], axis=1), axis=1)
        return float(np.max(duct.radius(rows)[:, None] * gaps) * math.cos(math.radians(45.0)))

    assert widest(n) <= width * 1.002
    assert widest(n - 1) > width
    # the bends spread neighbours: far more than the 2 pi R_f cos(alpha) / w = 20 of a straight tube
    assert n > 2 * math.pi * duct.face_radius_m * math.cos(math.radians(45.0)) / width + 5


def test_zero_degree_rotational_breaks_the_steering_radius_and_steered_holds_it(cfg: Config, duct: SDuct) -> None:
    rot = rotational_courses(duct, cfg, 0.0, "constant_angle")
    bad = [c for c in rot if c.violations]
    assert 8 <= len(bad) <= len(rot) // 2  # ~10 of 24 start angles in the survey
    assert 0.88 < min(c.min_radius_m for c in rot) < 0.93
    steered = rotational_courses(duct, cfg, 0.0, "steered")
    assert not any(c.violations for c in steered)
    assert min(c.min_radius_m for c in steered) >= cfg.process.min_steering_radius_m
    drift = max(float(np.max(np.abs(c.alpha))) for c in steered)
    assert 0.0 < math.degrees(drift) < 1.0


def test_default_book_strategies_pass_the_steering_radius(default_book: Book) -> None:
    strategies = {i: lay.strategy for i, (lay, _) in default_book.items()}
    assert strategies == {0: "rotational", 1: "rotational", 2: "steered", 3: "hoop"}
    for _, cov in default_book.values():
        assert cov.summary.steering_violations == ()
        assert cov.summary.min_steering_radius_m >= 1.0


def test_default_book_coverage_at_half_coverage(default_book: Book, cfg: Config) -> None:
    """c = 0.5: no gap or overlap wider than one tow; areas as measured (the 2 % target: see README, Plies)."""
    w_mm = 1e3 * cfg.process.tow_width_m
    for _, cov in default_book.values():
        assert cov.summary.max_gap_width_mm <= w_mm
        assert cov.summary.max_overlap_width_mm <= w_mm
        assert cov.summary.gap_area_share <= 0.035 and cov.summary.overlap_area_share <= 0.03
        assert cov.summary.max_angle_deviation_deg < 1.5
    hoops = default_book[3][1]
    assert hoops.summary.gap_area_share <= 0.02 and hoops.summary.overlap_area_share <= 0.02


def test_tow_segments_are_well_formed(default_book: Book, cfg: Config) -> None:
    for lay, cov in default_book.values():
        t = lay.tows
        assert len({len(t.course), len(t.tow), len(t.s_start), len(t.s_end), len(t.add), len(t.cut)}) == 1
        assert np.all(t.s_end - t.s_start >= cfg.part.min_tow_length_m - 1e-9)
        assert np.all((t.tow >= 0) & (t.tow < cfg.process.tow_count))
        lengths = np.array([c.length_m for c in lay.courses])[t.course]
        assert np.all((t.s_start >= 0.0) & (t.s_end <= lengths + 1e-12))
        assert cov.summary.tow_cuts == int(t.cut.sum()) and cov.summary.tow_adds == int(t.add.sum())
        # segments of one tow never overlap
        for c in range(len(lay.courses)):
            for k in range(cfg.process.tow_count):
                m = (t.course == c) & (t.tow == k)
                order = np.argsort(t.s_start[m])
                assert np.all(t.s_start[m][order][1:] >= t.s_end[m][order][:-1])


def test_build_is_pure_and_picklable(cfg: Config) -> None:
    c = _with_part(cfg, plies_deg=(90.0,), raster_cell_m=0.002)
    a, b = build_ply(c, 0), pickle.loads(pickle.dumps(build_ply(c, 0)))
    assert len(a.courses) == len(b.courses)
    for name in ("course", "tow", "s_start", "s_end", "add", "cut"):
        np.testing.assert_array_equal(getattr(a.tows, name), getattr(b.tows, name))


def test_coverage_reads_its_summary_through_and_pickles(default_book: Book) -> None:
    _, cov = default_book[3]
    again = pickle.loads(pickle.dumps(cov))
    assert again.gap_area_share == cov.summary.gap_area_share
    assert again.violations == cov.summary.steering_violations
    assert again.layers.shape == (len(cov.s_m), len(cov.phi_rad))
    with pytest.raises(AttributeError):
        _ = cov.no_such_figure
