"""``afpsim part`` end to end on a small part: files, report, simulation, the recording read back; exit codes."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import mujoco
import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from afpsim.app.cli import main
from afpsim.app.executors import executor
from afpsim.app.part import EVENTS_HEADER, PROGRAM_HEADER, TOWS_HEADER, run_part
from afpsim.app.part_plan import (
    PartInfeasibleError,
    first_courses,
    part_machine,
    plan_part,
    transit_limits,
    with_part_machine,
)
from afpsim.config import Config, CourseConfig, PartConfig
from afpsim.contracts import ROLLER_GEOM, TCP_SITE
from afpsim.layup import PlyLayout, TowSegments, build_plies
from afpsim.mandrel import SDuct
from afpsim.paths import generate_course
from afpsim.planning.part_program import LAYUP, PartProgram, build_part_program
from afpsim.scene import build_model
from afpsim.sim.part import PartSimResult, simulate_part, to_sim_program
from afpsim.sim.program import feedforward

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


# The three hoops of the default 90 deg ply that reached 0.110-0.127 mm in the default part while
# the roller collided as a flat rigid cylinder: near the ends of the duct the surface is concave
# along the roller axis, the cylinder bridged on its rims and its rims caught the slab edges.
WORST_HOOPS = (2, 13, 27)


def only_courses(ply: PlyLayout, keep: tuple[int, ...]) -> PlyLayout:
    """The ply cut down to the courses ``keep`` (ascending; renumbered 0..) and their tows."""
    rows = np.isin(ply.tows.course, keep)
    tows = dataclasses.replace(
        ply.tows, **{f.name: getattr(ply.tows, f.name)[rows] for f in dataclasses.fields(ply.tows)}
    )
    renumber = np.searchsorted(np.asarray(keep), tows.course).astype(ply.tows.course.dtype)
    tows = dataclasses.replace(tows, course=renumber)
    return dataclasses.replace(ply, courses=tuple(ply.courses[i] for i in keep), tows=tows)


@pytest.fixture(scope="module")
def worst_hoops() -> tuple[Config, PlyLayout, PartProgram, PartSimResult]:
    cfg = with_part_machine(Config(part=PartConfig(plies_deg=(90.0,), executor="serial")))
    ply = only_courses(build_plies(cfg)[0], WORST_HOOPS)
    with executor("serial") as run:
        plan = plan_part(cfg, (ply,), run)
    machine = part_machine(cfg)
    duct = SDuct.from_config(cfg.mandrel)
    program = build_part_program(machine, duct, plan.sequences, transit_limits(cfg, machine), cfg.scene.timestep_s)
    model, assets = build_model(cfg, machine)
    return cfg, ply, program, simulate_part(model, machine, program, (ply,), cfg, duct=assets.duct)


@pytest.mark.slow
def test_the_worst_hoops_of_the_default_part_meet_the_bounds(
    worst_hoops: tuple[Config, PlyLayout, PartProgram, PartSimResult],
) -> None:
    """Issue 12's bounds on every segment of the three hoops (0.101-0.108 mm with the flat rigid roller)."""
    _, _, _, sim = worst_hoops
    assert len(sim.courses) >= 3
    for c in sim.courses:
        assert c["max_in_plane_err_mm"] <= 0.05, c  # the bound is 0.1 mm; the crowned roller leaves < 0.03 mm
        assert c["max_tool_axis_err_deg"] <= 0.05, c
        assert c["force_within_band_share"] >= 0.95, c
        assert c["liftoffs"] == 0, c
    assert sim.transit_contact_steps == 0 and sim.result.warnings == {}


@pytest.mark.slow
def test_the_roller_presses_at_the_nip_where_the_part_is_concave_across_it(
    worst_hoops: tuple[Config, PlyLayout, PartProgram, PartSimResult],
) -> None:
    """Across the roller (y_T) the contact force's centre stays at the nip: no bridging on the rims.

    The feedforward plans the compaction force at the nip along the surface normal; a flat rigid
    roller on a stretch concave along its axis pushed on its two rims (y_T = +-25.4 mm), with a
    moment and side forces the servos had to take up.
    """
    cfg, _, program, sim = worst_hoops
    machine = part_machine(cfg)
    model, _ = build_model(cfg, machine)
    prog = to_sim_program(program)
    stroke = float(model.jnt_range[7, 1] - model.jnt_range[7, 0])
    qfrc, cylinder = feedforward(model, prog, cfg.process.compaction_force_n, stroke)
    data = mujoco.MjData(model)
    data.qpos[:7] = prog.q[0]
    data.qpos[7] = min(prog.standoff[0], 0.5 * stroke)
    mujoco.mj_forward(model, data)
    roller, site = model.geom(ROLLER_GEOM).id, model.site(TCP_SITE).id
    f6 = np.zeros(6)
    lay = np.flatnonzero(program.phase == LAYUP)
    worst, checked = 0.0, 0
    for k in range(int(lay[-1]) + 1):
        data.ctrl[:7], data.ctrl[7], data.qfrc_applied[:] = prog.q[k], cylinder[k], qfrc[k]
        mujoco.mj_step(model, data)
        if program.phase[k] != LAYUP or k % 10:
            continue
        R, p0 = data.site_xmat[site].reshape(3, 3), data.site_xpos[site]
        moment = total = 0.0
        for i in range(data.ncon):
            if roller in (data.contact[i].geom1, data.contact[i].geom2):
                mujoco.mj_contactForce(model, data, i, f6)
                moment += f6[0] * float(R[:, 1] @ (data.contact[i].pos - p0))
                total += f6[0]
        assert total > 0.5 * cfg.process.compaction_force_n
        worst, checked = max(worst, abs(moment / total)), checked + 1
    assert checked > 500 and worst < 1e-3  # [m]; the flat roller's centre wandered to 10-20 mm
