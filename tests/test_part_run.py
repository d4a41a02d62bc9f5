"""``afpsim part`` end to end on a small part: files, report, simulation, the recording read back; exit codes."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from afpsim.app.cli import main
from afpsim.app.part import EVENTS_HEADER, PROGRAM_HEADER, TOWS_HEADER, run_part
from afpsim.app.part_plan import PartInfeasibleError, first_courses
from afpsim.config import Config, CourseConfig, PartConfig
from afpsim.layup import PlyLayout, TowSegments, build_plies
from afpsim.mandrel import SDuct
from afpsim.paths import generate_course

CFG = Config(
    course=CourseConfig(s0_m=0.5, trim_start_m=0.5, trim_end_m=0.6),
    part=PartConfig(plies_deg=(45.0, 90.0), executor="serial", self_motion_offsets_deg=(0.0, 10.0)),
)


@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("part")
    report = run_part(CFG, out, plies=[first_courses(p, 2) for p in build_plies(CFG)])
    return out, report


@pytest.mark.slow
def test_the_part_is_written_simulated_and_reported(small_run: tuple[Path, dict]) -> None:
    out, report = small_run
    for name in ("courses.csv", "tows.csv", "part_program.csv", "events.csv", "simulated_path.csv", "report.json",
                 "recording.rrd", "part.png", "scene.xml"):  # fmt: skip
        assert (out / name).stat().st_size > 0, name
    with open(out / "part_program.csv") as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == PROGRAM_HEADER
    assert {r[10] for r in rows[1:]} == {"layup", "retract", "transit", "approach", "settle"}
    assert all((r[11] != "") == (r[10] == "layup") for r in rows[1:])
    with open(out / "events.csv") as f:
        events = list(csv.reader(f))
    assert tuple(events[0]) == EVENTS_HEADER and {e[4] for e in events[1:]} == {"add", "cut"}
    part = json.loads((out / "report.json").read_text())["part"]
    assert [p["angle_deg"] for p in part["plies"]] == [45.0, 90.0]
    assert part["total_time_s"] == pytest.approx(part["layup_time_s"] + part["transit_time_s"])
    assert 0.0 < part["efficiency"] < 1.0 and part["deposition_rate_kg_h"] > 0.0
    for p in part["plies"]:  # the transit clearance: every body of the head and arm, the least named
        if p["transits"]:
            by_body = p["transit_clearance_by_body_mm"]
            assert p["min_transit_clearance_body"] in by_body and p["min_transit_margin_mm"] >= 0.0
            assert p["min_transit_clearance_mm"] == pytest.approx(min(by_body.values()))
    sim = report["simulation"]
    assert len(sim["courses"]) >= 4
    assert sim["max_in_plane_err_mm"] <= 0.1 and sim["max_tool_axis_err_deg"] <= 0.05
    assert sim["min_force_within_band_share"] >= 0.95 and sim["liftoffs"] == 0
    assert sim["contact_steps_off_part"] == 0


@pytest.mark.slow
def test_the_recording_holds_every_laid_tow_segment(small_run: tuple[Path, dict]) -> None:
    out, report = small_run
    tows = np.loadtxt(out / "tows.csv", delimiter=",", skiprows=1, ndmin=2)
    with open(out / "tows.csv") as f:
        assert tuple(f.readline().strip().split(",")) == TOWS_HEADER
    strips = 0
    per_course: dict[str, int] = {}
    for chunk in RrdReader(out / "recording.rrd").stream().to_chunks():
        entity = chunk.entity_path.lstrip("/")
        if "/laminate/" not in entity or "/tows_" not in entity:
            continue
        cells = pa.Table.from_batches([chunk.to_record_batch()]).column("LineStrips3D:strips").to_pylist()
        assert len(cells) == 1  # logged once, when the course's segment is laid
        strips += len(cells[0])
        course = entity.split("/tows_")[0]
        per_course[course] = per_course.get(course, 0) + len(cells[0])
    assert strips == len(tows) == report["recording"]["tow_segments"]
    for entity, count in per_course.items():
        ply, course = (int(part.split("_")[1]) for part in entity.split("/")[-2:])
        assert count == np.count_nonzero((tows[:, 0] == ply) & (tows[:, 1] == course))
    assert report["recording"]["bytes"] < 100e6


def test_a_part_with_infeasible_courses_names_every_one(tmp_path: Path) -> None:
    cfg = Config(part=PartConfig(executor="serial", continuous_mandrel=False, self_motion_offsets_deg=(0.0,),
                                 bidirectional=False))  # fmt: skip
    # started at phi0 = 0 or 90 deg the +45 deg course's 360 deg of wrap leaves the +-180 deg mandrel (DESIGN.md 7)
    duct = SDuct.from_config(cfg.mandrel)
    bad = tuple(
        generate_course(duct, dataclasses.replace(cfg.course, phi0_deg=phi), cfg.process) for phi in (0.0, 90.0)
    )
    n = np.zeros(0, dtype=np.int64)
    ply = PlyLayout(0, 45.0, "rotational", bad, TowSegments(n, n, n * 0.0, n * 0.0, n > 0, n > 0))
    with pytest.raises(PartInfeasibleError) as info:
        run_part(cfg, tmp_path, plies=[ply], simulate=False)
    assert [(p, c) for p, c, _ in info.value.failures] == [(0, 0), (0, 1)]
    assert all("blocks it" in why for _, _, why in info.value.failures)
    assert not any(tmp_path.iterdir())


def test_the_command_refuses_a_bad_executor(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["part", "--executor", "spark", "--out", "never"])
    assert info.value.code == 2
    assert "invalid choice" in capsys.readouterr().err
