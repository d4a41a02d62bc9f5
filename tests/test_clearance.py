"""Machine-part clearance: the distance function, the head check and the lazy DP mask."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from afpsim.clearance import part_distance, points_near_part
from afpsim.config import Config, CourseConfig, MachineConfig, PlanConfig
from afpsim.machine import default_machine_path
from afpsim.mandrel import SDuct
from afpsim.planning.planner import plan_course


@pytest.mark.slow
def test_part_distance_agrees_with_trimesh_on_the_mesh(cfg: Config, duct: SDuct) -> None:
    """10k points within 0.2 m: |analytic - mesh| <= chordal error + 0.1 mm."""
    import trimesh

    p = points_near_part(duct, 10_000, np.random.default_rng(0))
    mesh = duct.mesh(cfg.mandrel.chordal_error_m)
    d_mesh = -trimesh.proximity.signed_distance(mesh, p)  # trimesh: positive inside
    err = np.abs(part_distance(duct, p) - d_mesh)
    assert err.max() <= cfg.mandrel.chordal_error_m + 1e-4


def test_part_distance_of_surface_points_and_offsets(duct: SDuct) -> None:
    rng = np.random.default_rng(1)
    s, phi = rng.uniform(0.0, duct.length_m, 500), rng.uniform(-np.pi, np.pi, 500)
    off = rng.uniform(0.0, 0.1, 500)  # outside: inside points near an end are nearer the cap
    p = duct.point(s, phi) + off[:, None] * duct.normal(s, phi)
    np.testing.assert_allclose(part_distance(duct, p), off, atol=1e-6)
    # beyond the engine face on the axis of the end section: the distance is the gap to the cap
    end = duct.centreline(duct.length_m)
    np.testing.assert_allclose(part_distance(duct, end + [[0.05, 0.0, 0.0]]), [0.05], atol=1e-12)


FLAT_NOSE = ("nose_lo_m = [0.035, -0.065, -0.080]", "nose_hi_m = [0.185, 0.065, 0.0]", "nose_pitch_deg = 20.0")


def _flat_nose_machine(tmp_path: Path) -> Path:
    """The default head with its nose flat (no feed angle), 150 mm long, 12 mm above the nip plane."""
    text = default_machine_path().read_text()
    for line in FLAT_NOSE:
        assert line in text
    text = text.replace(FLAT_NOSE[0], "nose_lo_m = [0.035, -0.065, -0.092]")
    text = text.replace(FLAT_NOSE[1], "nose_hi_m = [0.185, 0.065, -0.012]")
    text = text.replace(FLAT_NOSE[2], "nose_pitch_deg = 0.0")
    path = tmp_path / "machine.toml"
    path.write_text(text)
    return path


def test_head_hitting_a_concave_stretch_is_refused_with_exit_3(tmp_path: Path) -> None:
    """An axial course over the inside of the first bend: a flat 150 mm nose sags onto the part."""
    machine = _flat_nose_machine(tmp_path)
    conf = tmp_path / "c.toml"
    conf.write_text(f'[machine]\nfile = "{machine}"\n[course]\nalpha_deg = 0.0\nphi0_deg = -175.0\n')
    out = tmp_path / "o"
    res = subprocess.run(
        [sys.executable, "-m", "afpsim", "plan", "--config", str(conf), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 3, res.stderr
    line = res.stderr.strip()
    assert "\n" not in line and "s = " in line and "'nose'" in line and "head.nose_min_clearance_m" in line
    # the default head, its nose at the tow feed angle, lays the same course
    plan = plan_course(Config(course=CourseConfig(alpha_deg=0.0, phi0_deg=-175.0)))
    assert plan.report["clearance"]["per_body"]["nose"]["min_mm"] > 2.0


def test_default_course_keeps_every_body_above_its_minimum_and_meets_nothing_in_mujoco() -> None:
    from afpsim.machine import machine_for
    from afpsim.scene import build_model
    from afpsim.sim.simulate import sim_metrics, simulate

    cfg = Config()
    plan = plan_course(cfg)
    c = plan.report["clearance"]
    assert c["below_minimum"] == []
    for body in c["per_body"].values():
        assert body["min_mm"] >= body["min_allowed_mm"]
    machine = machine_for(cfg)
    model, assets = build_model(cfg, machine)
    metrics = sim_metrics(simulate(model, machine, plan.trajectory, cfg, duct=assets.duct))
    assert metrics["unplanned_contacts"] == {"count": 0, "pairs": {}}


@pytest.mark.slow
def test_lazy_clearance_gives_the_full_masks_route() -> None:
    short = CourseConfig(trim_end_m=0.9)
    plans = {
        m: plan_course(Config(course=short, plan=PlanConfig(clearance=m, psi_samples=240))) for m in ("lazy", "full")
    }
    lazy, full = plans["lazy"].route, plans["full"].route
    assert lazy is not None and full is not None
    np.testing.assert_array_equal(lazy.j, full.j)
    np.testing.assert_array_equal(lazy.slot, full.slot)
    assert lazy.cost == pytest.approx(full.cost, rel=1e-12)
    assert plans["full"].report["clearance"]["blocked_nodes"] > 0  # the mask is not empty: the check has work to do


def _short_head_heavy_mandrel(tmp_path: Path) -> Path:
    """A cell whose head is short (0.25 m) and whose mandrel is costly to turn: the ram comes down to the part."""
    text = default_machine_path().read_text()
    for old, new in (
        ("length_m = 0.40 ", "length_m = 0.25 "),
        ("cost_weight = 0.3            # [1/rad]", "cost_weight = 30.0           # [1/rad]"),
    ):
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "machine.toml"
    path.write_text(text)
    return path


@pytest.mark.slow
def test_clearance_blind_route_drives_the_ram_into_the_part_and_the_aware_one_does_not(tmp_path: Path) -> None:
    from afpsim.machine import machine_for
    from afpsim.planning.clearance import plan_clearance
    from afpsim.scene import build_model
    from afpsim.sim.simulate import sim_metrics, simulate

    machine_file = _short_head_heavy_mandrel(tmp_path)
    contacts, clearance = {}, {}
    for mode in ("off", "lazy"):
        cfg = Config(
            machine=MachineConfig(file=str(machine_file)),
            # the full-grid optimum: the coarse-to-fine search's blind route starts 2.5 deg away (cost +0.8 %)
            # and meets the part with wrist1's housing too
            plan=PlanConfig(clearance=mode, search="full"),
            course=CourseConfig(alpha_deg=-45.0, phi0_deg=175.0),
        )
        plan = plan_course(cfg)
        machine = machine_for(cfg)
        clearance[mode] = plan_clearance(cfg, machine, plan.course, plan.q)
        model, assets = build_model(cfg, machine)
        contacts[mode] = sim_metrics(simulate(model, machine, plan.trajectory, cfg, duct=assets.duct))[
            "unplanned_contacts"
        ]
    assert "ram_housing" in clearance["off"]["below_minimum"]
    assert clearance["off"]["per_body"]["ram_housing"]["min_mm"] < 0.0  # the planner's own measure: inside the part
    assert contacts["off"]["count"] > 0
    assert all("ram_housing" in pair and "mandrel_slab" in pair for pair in contacts["off"]["pairs"])
    assert clearance["lazy"]["below_minimum"] == []
    assert contacts["lazy"] == {"count": 0, "pairs": {}}


def test_parabola_stations_cosines_match_numpy_and_clip_at_the_ends() -> None:
    """The reference distance's stations s -+ step (the compiled one takes its cosines and sines the same way):
    by the angle sum they are np.cos/np.sin's."""
    import math

    from distance_reference import _stations

    L, step = 1.3, 1e-3
    w = math.pi / L
    s = np.concatenate([[0.0, 2e-4, L - 2e-4, L], np.random.default_rng(3).uniform(0.0, L, 200)])
    t, c, sn = _stations(w, L, s, step)
    assert np.array_equal(t, np.clip(s + step * np.array([-1.0, 0.0, 1.0])[:, None], 0.0, L))
    assert np.abs(c - np.cos(w * t)).max() < 1e-15
    assert np.abs(sn - np.sin(w * t)).max() < 1e-15
