"""Every part that ``afpsim part`` plans posts: small parts through the command line, a sample through the API.

The checks are the replay's (:func:`afpsim.app.part_replay.check_part_program`,
run on the program read back): the controller model's velocities and
accelerations inside every machine limit, every lay-up within the chord and
angle tolerances of its course. The two small parts are also simulated
(``afpsim part --program``) and measured against the courses.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from afpsim.app.cli import main
from afpsim.app.part import run_part
from afpsim.app.part_plan import first_courses, part_machine, with_part_machine
from afpsim.app.part_replay import check_part_program
from afpsim.app.post_part import write_part_post
from afpsim.config import Config, load_config
from afpsim.contracts import PART_NC_FILE, POST_REPORT_FILE
from afpsim.errors import InfeasiblePathError
from afpsim.layup import build_plies
from afpsim.nc_profile import load_nc_profile
from afpsim.output.nc_read import read_program

SMALL = """
[course]
s0_m = {s0}
trim_start_m = {s0}
trim_end_m = {end}

[part]
plies_deg = [90.0]
executor = "serial"
self_motion_offsets_deg = [0.0]
bidirectional = false
"""


def _within_limits(ctl: dict[str, Any]) -> None:
    """Peak velocity and acceleration ratios (controller model / machine limit) of every joint at most 1."""
    assert max(ctl["peak_acceleration_ratio"].values()) <= 1.0 + 1e-9
    assert max(ctl["peak_velocity_ratio"].values()) <= 1.0 + 1e-9


def _replay_checks(cfg: Config, nc: Path) -> dict[str, Any]:
    """The replay's checks on the written program (limits, every lay-up against its course)."""
    cfg = with_part_machine(cfg)
    machine = part_machine(cfg)
    program = read_program(nc / PART_NC_FILE, load_nc_profile(), machine, max_tows=cfg.process.tow_count)
    check = check_part_program(program, cfg, machine, build_plies(cfg))
    _within_limits(check)
    assert check["max_chord_deviation_mm"] <= cfg.post.chord_tolerance_m * 1e3 * (1 + 1e-6)
    assert check["max_chord_tool_axis_deg"] <= cfg.post.angle_tolerance_deg * (1 + 1e-6)
    return check


@pytest.mark.slow
@pytest.mark.parametrize(("s0", "end"), [(0.6, 0.65), (0.5, 0.6)])
def test_a_small_part_posts_and_replays(s0: float, end: float, tmp_path: Path) -> None:
    """A whole 90 deg ply between close trims: planned, posted, replayed through MuJoCo (all by the CLI)."""
    toml = tmp_path / "a.toml"
    toml.write_text(SMALL.format(s0=s0, end=end))
    cfg = load_config(toml)
    base = ["--config", str(toml), "--quiet"]
    assert main(["part", *base, "--no-sim", "--out", str(tmp_path / "p")]) == 0
    assert main(["post", *base, "--part", str(tmp_path / "p"), "--out", str(tmp_path / "n")]) == 0
    post = json.loads((tmp_path / "n" / POST_REPORT_FILE).read_text())
    _within_limits(post["controller"])
    assert post["worst"]["layup_chord_mm"] <= cfg.post.chord_tolerance_m * 1e3 * (1 + 1e-6)
    _replay_checks(cfg, tmp_path / "n")
    assert main(["part", *base, "--program", str(tmp_path / "n" / PART_NC_FILE), "--out", str(tmp_path / "r")]) == 0
    report = json.loads((tmp_path / "r" / "report.json").read_text())
    sim = report["simulation"]
    # the rows of these parts simulate to about 0.08 mm; the program adds at most its chord tolerance
    assert sim["max_in_plane_err_mm"] <= 0.15 and sim["max_tool_axis_err_deg"] <= 0.05
    assert sim["min_force_within_band_share"] >= 0.95 and sim["liftoffs"] == 0


def _sample(n: int, seed: int) -> list[dict[str, Any]]:
    """Short one-ply parts: every ply angle in turn; station, directions and self-motion offset drawn (seeded).

    Hoops (90 deg) span 5 cm of the duct and axial courses (0 deg) 10 cm, from 0.2 .. 0.6 m; the
    helical plies span 40 cm from 0.3 .. 0.5 m (the ply book is not defined for much shorter ones).
    """
    rng = np.random.default_rng(seed)
    out = []
    angles = (0.0, 45.0, 90.0, -45.0, 30.0)
    for i in range(n):
        angle = angles[i % len(angles)]
        helix = 0.0 < abs(angle) < 90.0
        s0 = float(np.round(rng.uniform(0.3, 0.5) if helix else rng.uniform(0.2, 0.6), 2))
        span = 0.4 if helix else (0.05 if abs(angle) == 90.0 else 0.1)
        out.append({
            "angle": angle,
            "s0": s0,
            "end": round(s0 + span, 2),
            "bidirectional": bool(rng.integers(2)),
            "offset": float(rng.choice([0.0, 10.0, -10.0])),
        })  # fmt: skip
    return out


SAMPLE = _sample(8, seed=23)


@pytest.mark.slow
@pytest.mark.parametrize("case", SAMPLE, ids=lambda c: f"{c['angle']:g}deg-s{c['s0']:g}-{c['offset']:g}")
def test_every_planned_short_part_posts_within_the_tolerances(case: dict[str, Any], tmp_path: Path) -> None:
    """The first course of a short ply: whatever ``afpsim part`` plans, ``afpsim post --part`` posts."""
    base = Config()
    cfg = dataclasses.replace(
        base,
        course=dataclasses.replace(base.course, s0_m=case["s0"], trim_start_m=case["s0"], trim_end_m=case["end"]),
        part=dataclasses.replace(
            base.part,
            plies_deg=(case["angle"],),
            executor="serial",
            self_motion_offsets_deg=(case["offset"],),
            bidirectional=case["bidirectional"],
        ),
    )
    try:
        run_part(cfg, tmp_path / "p", plies=[first_courses(p, 2) for p in build_plies(cfg)], simulate=False)
    except InfeasiblePathError as exc:  # a part the planner refuses (exit 3) is not this test's concern
        pytest.skip(f"not planned: {exc}")
    report = write_part_post(cfg, tmp_path / "p", tmp_path / "n")
    _within_limits(report["controller"])
    check = _replay_checks(cfg, tmp_path / "n")
    assert math.isfinite(check["max_chord_deviation_mm"])


def test_a_tolerance_below_the_written_resolution_exits_2_naming_the_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """0.1 um is the linear axes' last digit: no program can keep it, and the message names what works."""
    toml = tmp_path / "a.toml"
    toml.write_text(SMALL.format(s0=0.6, end=0.65) + "\n[post]\nchord_tolerance_m = 1e-7\nangle_tolerance_deg = 1e-5\n")
    cfg = load_config(toml)
    run_part(cfg, tmp_path / "p", plies=[first_courses(p, 1) for p in build_plies(cfg)], simulate=False)
    code = main(["post", "--config", str(toml), "--part", str(tmp_path / "p"), "--out", str(tmp_path / "n")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert "post.chord_tolerance_m" in err and "allowed: post.chord_tolerance_m >= " in err
    assert not (tmp_path / "n").exists()


def test_a_hoop_whose_end_overlaps_its_start_measures_on_the_course() -> None:
    """Every point of the course is on it: the nearest point is sought past the other pass's vertices.

    The hoops of a 90 deg ply at s0 = 0.5 m close on themselves: the course's end passes a few
    micrometres beside its start, where the nearest polyline vertex can lie on the other pass.
    """
    from afpsim.mandrel import SDuct
    from afpsim.output.chord import CourseReference
    from afpsim.planning.part_program import desired_poses

    cfg = with_part_machine(Config(**_small_sections(0.5, 0.6)))
    duct = SDuct.from_config(cfg.mandrel)
    worst = 0.0
    for course in build_plies(cfg)[0].courses:
        arc = np.linspace(course.arc_length[0], course.arc_length[-1], 20 * course.arc_length.size)
        T = desired_poses(duct, course, arc)
        dev = CourseReference(course).measure(T[:, :3, 3], T[:, :3, :3])
        worst = max(worst, float(dev.distance.max()))
    assert worst < 1e-6


def _small_sections(s0: float, end: float) -> dict[str, Any]:
    base = Config()
    return {
        "course": dataclasses.replace(base.course, s0_m=s0, trim_start_m=s0, trim_end_m=end),
        "part": dataclasses.replace(
            base.part, plies_deg=(90.0,), executor="serial", self_motion_offsets_deg=(0.0,), bidirectional=False
        ),  # fmt: skip
    }
