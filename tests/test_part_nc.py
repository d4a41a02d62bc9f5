"""Part programs: ``afpsim post --part DIR`` (part.nc) on a tiny part; the program read back against the rows.

The tiny part is one 90 deg ply cut to its first two courses (``first_courses``),
one direction, one self-motion offset: planned, programmed (no simulation) in
about two seconds; the course has seams, so the program has six lay-up
segments with their transits.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from afpsim.app.cli import main
from afpsim.app.part import run_part
from afpsim.app.part_plan import first_courses, part_machine
from afpsim.app.post_part import PHASE_NAMES, read_part_dir, runs
from afpsim.config import Config, config_to_toml, load_config
from afpsim.contracts import PART_NC_FILE, POST_REPORT_FILE
from afpsim.layup import build_plies
from afpsim.nc_profile import load_nc_profile
from afpsim.output.chord import CourseReference
from afpsim.output.nc_blocks import motion_deviation
from afpsim.output.nc_read import NCProgram, parse_program

TINY = """
[course]
s0_m = 0.5
trim_start_m = 0.5
trim_end_m = 0.6

[part]
plies_deg = [90.0]
executor = "serial"
self_motion_offsets_deg = [0.0]
bidirectional = false
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[Config, Path, Path]:
    """The tiny part's folder and its part.nc folder (written through the command line)."""
    root = tmp_path_factory.mktemp("partnc")
    (root / "tiny.toml").write_text(TINY)
    cfg = load_config(root / "tiny.toml")
    run_part(cfg, root / "part", plies=[first_courses(p, 2) for p in build_plies(cfg)], simulate=False)
    code = main(["post", "--config", str(root / "tiny.toml"), "--part", str(root / "part"), "--out",
                 str(root / "nc"), "--quiet"])  # fmt: skip
    assert code == 0
    return cfg, root / "part", root / "nc"


@pytest.fixture(scope="module")
def program(tiny: tuple[Config, Path, Path]) -> NCProgram:
    cfg, _, nc = tiny
    text = (nc / PART_NC_FILE).read_text()
    return parse_program(text, load_nc_profile(), part_machine(cfg), PART_NC_FILE, cfg.process.tow_count)


def test_the_part_program_is_written_with_the_profile_header(tiny: tuple[Config, Path, Path]) -> None:
    _, _, nc = tiny
    text = (nc / PART_NC_FILE).read_text()
    profile = load_nc_profile()
    assert f"PROFILE {profile.tag}".upper() in text.splitlines()[2]
    report = json.loads((nc / POST_REPORT_FILE).read_text())
    assert report["profile"]["version"] == profile.version
    assert report["program"]["bytes"] == len(text.encode())
    assert report["worst"]["layup_chord_mm"] <= 0.05
    assert "G93" in text and text.rstrip().endswith("%")


def test_round_trip_equals_the_part_program_at_the_block_points(
    tiny: tuple[Config, Path, Path], program: NCProgram
) -> None:
    """Every block point (program clock) is the part program there, to the written resolution.

    Block points fall anywhere between rows: they are compared with a cubic
    spline through the rows of their section (the post's rule; on the course
    its error between 1 kHz rows is below 1e-3 of the written resolution, and
    a linear interpolation would be off by up to ``a h^2 / 8``, which a blend
    of a few milliseconds reads as a share of an acceleration limit). The
    written values must be those, rounded to the decimals, on the program's
    clock: that runs on the written feed words, within ``drift`` (1 us) of
    the rows' clock over the whole part, which moves a point by at most its
    joint speed times ``drift``.
    """
    cfg, part, _ = tiny
    machine = part_machine(cfg)
    profile = load_nc_profile()
    rows = read_part_dir(part)
    scale = np.abs(profile.scale(machine))
    half = 0.5 * 10.0 ** -np.array(profile.decimals(machine), dtype=float)
    assert program.T[0] == 0.0 and np.all(np.abs(program.Q[0] - rows.q[0]) * scale <= half + 1e-9)
    assert abs(program.T[-1] - rows.t[-1]) < 1e-6  # the program takes the part program's time
    drift = json.loads((tiny[2] / POST_REPORT_FILE).read_text())["round_trip"]["max_block_time_error_s"]
    assert drift < 1e-6
    drift = 1e-6
    speed = np.abs(np.gradient(rows.q, rows.t, axis=0))
    phase = np.array(program.phase)
    checked = 0
    every = runs(rows.phase)
    for r, (name, a, b) in enumerate(every):
        lo = a if r and every[r - 1][0] == "settle" else max(a - 1, 0)
        hi = b if r + 1 < len(every) and every[r + 1][0] == "settle" else b - 1  # an approach ends on the settle
        k = np.flatnonzero((program.T > rows.t[lo] + 1e-9) & (program.T <= rows.t[hi] + 1e-6) & (phase == name))
        want = CubicSpline(rows.t[lo : hi + 1], rows.q[lo : hi + 1], axis=0)(program.T[k])
        v = np.column_stack([np.interp(program.T[k], rows.t, speed[:, j]) for j in range(7)])
        err = np.abs(program.Q[k] - want) * scale
        assert np.all(err <= half * (1 + 1e-6) + v * drift * scale + 1e-9), (name, a, (err / half).max())
        checked += len(k)
    assert checked == len(program.T) - 1 - sum(1 for p in program.phase if p == "settle")


def test_tow_events_are_block_points_at_their_instants(tiny: tuple[Config, Path, Path], program: NCProgram) -> None:
    """Each add / cut of events.csv is one M-code with its tow (1-based), at its time, after a block point there."""
    cfg, part, _ = tiny
    rows = read_part_dir(part)
    codes = load_nc_profile().codes
    ev = [e for e in program.events if e.kind in ("tow_add", "tow_cut")]
    assert len(ev) == rows.ev_t.size > 0
    want = sorted(zip(rows.ev_t.tolist(), (~rows.ev_add).tolist(), (rows.ev_tow + 1).tolist(), strict=True))
    got = sorted((e.t, e.kind == "tow_cut", e.tow) for e in ev)
    for (t1, cut1, tow1), (t2, cut2, tow2) in zip(want, got, strict=True):
        assert (cut1, tow1) == (cut2, tow2) and abs(t1 - t2) < 1e-6
    assert np.min(np.abs(np.array([e.t for e in ev])[:, None] - program.T[None, :]), axis=1).max() < 1e-12
    assert all(e.section == "layup" for e in ev)
    text = (tiny[2] / PART_NC_FILE).read_text()
    assert f"{codes.tow_add} {codes.tow_word}1" in text and f"{codes.tow_cut} {codes.tow_word}1" in text
    assert max(e.tow for e in ev) <= cfg.process.tow_count


def test_compaction_is_on_over_every_layup_and_off_between(tiny: tuple[Config, Path, Path], program: NCProgram) -> None:
    rows = read_part_dir(tiny[1])
    layups = sum(1 for phase, _, _ in runs(rows.phase) if phase == "layup")
    kinds = [e.kind for e in program.events if e.kind in ("compaction_on", "compaction_off", "dwell")]
    assert kinds == ["compaction_on", "dwell", "compaction_off"] * layups
    on = [e.t for e in program.events if e.kind == "compaction_on"]
    off = [e.t for e in program.events if e.kind == "compaction_off"]
    ev = [e.t for e in program.events if e.kind in ("tow_add", "tow_cut")]
    assert all(any(a <= t <= b for a, b in zip(on, off, strict=True)) for t in ev)
    assert set(program.phase[1:]) <= set(PHASE_NAMES)  # the first point is the G0 before any section


def test_layup_stays_within_the_chord_tolerance_between_blocks(
    tiny: tuple[Config, Path, Path], program: NCProgram
) -> None:
    """The controller's motion through each lay-up section, sampled every 0.1 mm of TCP travel, against its course."""
    cfg, _, _ = tiny
    machine = part_machine(cfg)
    profile = load_nc_profile()
    plies = build_plies(cfg)
    phase = np.array(program.phase)
    idx = np.flatnonzero(phase == "layup")
    starts = idx[np.concatenate([[True], np.diff(idx) > 1])]
    ends = idx[np.concatenate([np.diff(idx) > 1, [True]])]
    worst = 0.0
    for a, b in zip(starts, ends, strict=True):
        ply, course = (int(w) for w in program.label[a].split()[1::2])
        ref = CourseReference(plies[ply].courses[course])
        motion = program.motion(machine, profile.blend_fraction, int(a) - 1, int(b))
        _, dist, angle = motion_deviation(ref, machine, motion, 1e-4)
        worst = max(worst, float(dist.max()))
        assert math.degrees(angle.max()) <= cfg.post.angle_tolerance_deg * 1.001
    assert len(starts) == 6
    assert 0.5 * cfg.post.chord_tolerance_m < worst <= cfg.post.chord_tolerance_m * 1.001


def test_the_controller_stays_inside_the_machine_limits(tiny: tuple[Config, Path, Path], program: NCProgram) -> None:
    machine = part_machine(tiny[0])
    motion = program.motion(machine, load_nc_profile().blend_fraction)
    assert np.all(motion.peak_acceleration() <= machine.acceleration_limits * (1 + 1e-9))
    assert np.all(motion.peak_velocity() <= machine.velocity_limits)


def test_a_part_folder_of_another_configuration_is_refused(
    tiny: tuple[Config, Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg, part, _ = tiny
    other = tmp_path / "other.toml"
    other.write_text(TINY + "\n[process]\ntow_count = 7\n")  # another band: the hoops lie elsewhere
    code = main(["post", "--config", str(other), "--part", str(part), "--out", str(tmp_path / "nc")])
    assert code == 2
    assert "off that course" in capsys.readouterr().err
    assert not (tmp_path / "nc").exists()
    assert config_to_toml(cfg)


# ---------------------------------------------------------- afpsim part --program
def _edit(text: str, phase: str, change: Any) -> tuple[str, int]:
    """The program with the 5th G1 block of the first ``phase`` section changed; returns it and that line."""
    lines = text.splitlines()
    start = next(i for i, s in enumerate(lines) if s.startswith(f"(SECTION {phase.upper()}"))
    n = [i for i in range(start, len(lines)) if " G1 " in f" {lines[i]} "][4]
    lines[n] = change(lines[n])
    return "\n".join(lines) + "\n", n + 1


def test_the_part_program_replays_through_the_part_simulation(tiny: tuple[Config, Path, Path], tmp_path: Path) -> None:
    """NC -> controller -> MuJoCo; every lay-up measured against its course (measured figures in the README)."""
    _, _, nc = tiny
    toml = nc.parent / "tiny.toml"
    code = main(["part", "--config", str(toml), "--program", str(nc / PART_NC_FILE), "--out", str(tmp_path / "r"),
                 "--quiet"])  # fmt: skip
    assert code == 0
    for name in ("simulated_path.csv", "report.json", "scene.xml"):
        assert (tmp_path / "r" / name).stat().st_size > 0
    report = json.loads((tmp_path / "r" / "report.json").read_text())
    sim, prog = report["simulation"], report["program"]
    assert len(sim["courses"]) == 6 and {c["course"] for c in sim["courses"]} == {0, 1}
    assert prog["max_chord_deviation_mm"] <= 0.05 * 1.001
    assert max(prog["peak_acceleration_ratio"].values()) <= 1.0 + 1e-9
    # the rows simulated directly reach 0.082 mm here; the program adds its chord tolerance
    assert sim["max_in_plane_err_mm"] <= 0.15 and sim["max_tool_axis_err_deg"] <= 0.05
    assert sim["min_force_within_band_share"] >= 0.95 and sim["liftoffs"] == 0 and sim["contact_steps_off_part"] == 0


def test_a_too_fast_block_exits_3_naming_its_line(
    tiny: tuple[Config, Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, _, nc = tiny
    feed = re.compile(r"F([0-9.]+)")
    text, line = _edit((nc / PART_NC_FILE).read_text(), "transit",
                       lambda s: feed.sub(lambda m: f"F{float(m.group(1)) * 4:.3f}", s))  # fmt: skip
    (tmp_path / "fast.nc").write_text(text)
    code = main(["part", "--config", str(nc.parent / "tiny.toml"), "--program", str(tmp_path / "fast.nc"),
                 "--out", str(tmp_path / "r")])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 3 and "allowed" in err and not (tmp_path / "r").exists()
    assert abs(int(re.search(r"line (\d+)", err).group(1)) - line) <= 1, err  # type: ignore[union-attr]


def test_a_layup_block_off_the_course_exits_2_naming_its_line(
    tiny: tuple[Config, Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, _, nc = tiny
    axis = re.compile(r"Z(-?[0-9.]+)")
    text, line = _edit((nc / PART_NC_FILE).read_text(), "layup",
                       lambda s: axis.sub(lambda m: f"Z{float(m.group(1)) + 0.2:.4f}", s))  # fmt: skip
    (tmp_path / "off.nc").write_text(text)
    code = main(["part", "--config", str(nc.parent / "tiny.toml"), "--program", str(tmp_path / "off.nc"),
                 "--out", str(tmp_path / "r")])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and "leaves ply 0 course 0" in err and not (tmp_path / "r").exists()
    assert abs(int(re.search(r"line (\d+)", err).group(1)) - line) <= 1, err  # type: ignore[union-attr]
