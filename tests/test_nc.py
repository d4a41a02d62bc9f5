"""Machine programs: the profile, the written program (independent parser, round trip, chord), bad programs, replay."""

from __future__ import annotations

import dataclasses
import math
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

from afpsim.app.post import PostResult, post_course
from afpsim.app.run import run_pipeline
from afpsim.config import Config
from afpsim.contracts import POST_REPORT_FILE, PROGRAM_FILE, RUN_FILES
from afpsim.errors import InfeasiblePathError, MachineFileError
from afpsim.kinematics import T_mandrel_tcp
from afpsim.machine import Machine
from afpsim.nc_profile import NCProfile, default_profile_path, load_nc_profile
from afpsim.output.controller import BlendedMotion
from afpsim.output.nc_read import NCProgram, NCProgramError, parse_program
from afpsim.output.replay import replay_program
from afpsim.paths import Course, course_for
from afpsim.planning.planner import plan_course


@pytest.fixture(scope="module")
def profile() -> NCProfile:
    return load_nc_profile()


@pytest.fixture(scope="module")
def course(cfg: Config) -> Course:
    return course_for(cfg)


@pytest.fixture(scope="module")
def posted(cfg: Config, machine: Machine, course: Course, profile: NCProfile) -> PostResult:
    """The default course posted once for the module (about 5 s)."""
    return post_course(cfg, machine, course, plan_course(cfg, machine, course).trajectory, profile)


@pytest.fixture(scope="module")
def program(posted: PostResult, profile: NCProfile, machine: Machine) -> NCProgram:
    return parse_program(posted.text, profile, machine, PROGRAM_FILE)


def _layup(program: NCProgram) -> tuple[int, int]:
    idx = program.points("layup")
    return int(idx[0]) - 1, int(idx[-1])


# ------------------------------------------------------------------ profile
def test_profile_maps_every_joint_to_an_iso_address(profile: NCProfile) -> None:
    assert profile.addresses == ("A", "X", "Y", "Z", "C", "B", "D")
    assert profile.feed_mode == "G93"
    assert profile.tag == "afpsim-cell-iso 1.0.0"


def test_profile_is_packaged_beside_the_machine_file() -> None:
    from fnmatch import fnmatch

    from afpsim._toml import tomllib
    from afpsim.machine import default_machine_path

    assert default_profile_path().parent == default_machine_path().parent
    pyproject = tomllib.loads((Path(__file__).parent.parent / "pyproject.toml").read_text())
    tool = pyproject["tool"]["setuptools"]
    assert tool["package-dir"]["afpsim.models"] == "models"  # the wheel ships models/ as afpsim.models ...
    assert any(fnmatch("nc_profile.toml", pat) for pat in tool["package-data"]["afpsim.models"])  # ... with it
    assert load_nc_profile(default_profile_path()).source == str(default_profile_path())


@pytest.mark.parametrize(
    ("old", "new", "words"),
    [
        ('feed_mode = "G93"', 'feed_mode = "G94"', ("profile.feed_mode", "'G94'", "allowed: 'G93'")),
        ('address = "D"', 'address = "X"', ("axis[6].address", "used twice")),
        ("blend_fraction = 1.0", "blend_fraction = 1.5", ("profile.blend_fraction", "0 < value <= 1")),
        ('tow_add = "M110"', 'tow_add = "M121"', ("'M121'", "used twice")),
        ("linear_decimals = 4", "linear_decimal = 4", ("unknown key 'profile.linear_decimal'",)),
    ],
)
def test_bad_profile_is_one_line_naming_key_and_allowed(tmp_path: Path, old: str, new: str, words: tuple[str]) -> None:
    text = default_profile_path().read_text()
    assert old in text
    bad = tmp_path / "p.toml"
    bad.write_text(text.replace(old, new, 1))
    with pytest.raises(MachineFileError) as exc:
        load_nc_profile(bad)
    msg = str(exc.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg


# --------------------------------------------------------------- controller
def test_blended_motion_is_continuous_and_keeps_block_times(machine: Machine) -> None:
    """Scalar check of the parabolic blends: C1 motion, straight between blends, accelerations within limits."""
    rng = np.random.default_rng(3)
    T = np.concatenate([[0.0], np.cumsum(rng.uniform(0.02, 0.05, 12))])
    Q = np.cumsum(rng.normal(0.0, 3e-4, (13, 7)), axis=0)
    motion = BlendedMotion(T, Q, machine.acceleration_limits, 1.0)
    t = np.linspace(0.0, motion.duration, 20001)
    q, qd, qdd = motion.sample(t)
    dt = t[1] - t[0]
    # qd is q's derivative: the trapezoid rule is exact on each parabola, off by < a dt / 4 where a blend starts or ends
    assert np.abs(np.diff(q, axis=0) / dt - 0.5 * (qd[1:] + qd[:-1])).max() < machine.acceleration_limits.max() * dt / 4
    assert np.abs(np.diff(qd, axis=0)).max() < 2 * machine.acceleration_limits.max() * dt  # no velocity jump
    assert np.all(np.abs(qdd) <= machine.acceleration_limits * (1 + 1e-12))
    assert np.all(motion.h[1:] + motion.h[:-1] <= np.diff(T) + 1e-15)  # blends never overlap
    # outside the blends the motion is the straight block: at T_k + h_k it is on the chord
    k = 5
    u = T[k] + motion.h[k] + 1e-6 - motion.t0
    v = (Q[k + 1] - Q[k]) / (T[k + 1] - T[k])
    assert np.allclose(motion.sample([u])[0][0], Q[k] + v * (motion.h[k] + 1e-6), atol=1e-12)
    assert np.allclose(motion.sample([0.0])[0][0], Q[0]) and np.allclose(motion.sample([motion.duration])[0][0], Q[-1])


# ---------------------------------------------------------- the written program
def test_program_parses_with_an_independent_parser(posted: PostResult, program: NCProgram) -> None:
    """pygcode (PyPI) confirms every block's words, the modal G93 state on every G1 block and a feed on each.

    pygcode is a LinuxCNC-style parser written without afpsim's dialect. It
    reads every block's words (letter and value) and these must be exactly the
    words afpsim wrote; its machine model tracks the modal groups, so it tells
    which feed-rate mode (G93) is in force at every G1 block. Its machine
    model knows neither a D axis nor afpsim's M codes: it reads those words but
    is told to leave them uninterpreted (``ignore_invalid_modal``), so it
    confirms their syntax, not their meaning.
    """
    from pygcode import GCodeLinearMove, Line, Machine

    m = Machine()
    m.ignore_invalid_modal = True
    g1_blocks = 0
    for number, raw in enumerate(posted.text.splitlines(), start=1):
        line = Line(raw)
        ours = raw.split("(")[0].split()
        if raw.strip() == "%":
            continue
        theirs = [f"{w.letter}{w.value}" for w in line.block.words]
        assert len(theirs) == len(ours), f"line {number}: {raw!r}"
        for a, b in zip(ours, theirs, strict=True):
            assert a[0] == b[0] and math.isclose(float(a[1:]), float(b[1:]), abs_tol=1e-12), f"line {number}"
        if line.block.words and line.block.words[0].letter != "O":
            m.process_block(line.block)
        if any(isinstance(g, GCodeLinearMove) for g in line.block.gcodes):
            g1_blocks += 1
            assert str(m.mode.feed_rate_mode).strip() == "G93", f"line {number}"
            assert any(w.letter == "F" for w in line.block.words), f"line {number}: G1 without F"
    assert g1_blocks == program.motion_blocks == len(posted.T) - 1 + 2  # lay-up plus approach and retract


def test_round_trip_equals_the_plan_at_the_block_points(
    posted: PostResult, program: NCProgram, profile: NCProfile, machine: Machine
) -> None:
    first, last = _layup(program)
    Q = program.Q[first : last + 1]
    assert Q.shape == posted.Q.shape
    scale = np.abs(profile.scale(machine))
    resolution = 0.5 * 10.0 ** -np.array(profile.decimals(machine), dtype=float)
    assert np.all(np.abs(Q - posted.Q) * scale <= resolution + 1e-9)
    T = program.T[first : last + 1] - program.T[first]
    # inverse time: 60 / F per block; F has 3 decimals, so each block time is good to ~1e-8 s here
    assert np.abs(T - (posted.T - posted.T[0])).max() < 1e-6
    events = [(e.kind, e.tow) for e in program.events]
    assert events.count(("compaction_on", 0)) == 1 and events.count(("compaction_off", 0)) == 1
    assert [tow for kind, tow in events if kind == "tow_add"] == list(range(1, 9))
    assert [tow for kind, tow in events if kind == "tow_cut"] == list(range(1, 9))


def _dense_course(course: Course, spacing: float = 5.0e-6) -> tuple[cKDTree, np.ndarray, np.ndarray]:
    """The course resampled every 5 um for a brute nearest-sample distance (independent of afpsim.output.chord).

    The nearest sample is at most 2.5 um along the course from the nearest
    point, so near the tolerance the distance reads at most 0.06 um long.
    """
    s = np.arange(course.arc_length[0], course.arc_length[-1], spacing)
    p = CubicSpline(course.arc_length, course.p_mandrel_tcp, axis=0)(s)
    z = CubicSpline(course.arc_length, course.R_mandrel_tcp[:, :, 2], axis=0)(s)
    return cKDTree(p), p, z / np.linalg.norm(z, axis=1, keepdims=True)


@pytest.mark.parametrize("blended", [False, True], ids=["linear", "controller"])
def test_tcp_stays_within_the_chord_tolerance_between_blocks(
    blended: bool, cfg: Config, program: NCProgram, profile: NCProfile, machine: Machine, course: Course
) -> None:
    """Dense FK between the program's block points: straight joint chords, and the controller's blended motion."""
    first, last = _layup(program)
    tree, _, z_ref = _dense_course(course)
    if blended:
        motion = program.motion(machine, profile.blend_fraction, first, last)
        q = motion.sample(np.linspace(0.0, motion.duration, 40001))[0]
    else:
        u = np.linspace(0.0, 1.0, 101)[None, :, None]
        Q = program.Q[first : last + 1]
        q = (Q[:-1, None, :] + u * (Q[1:, None, :] - Q[:-1, None, :])).reshape(-1, 7)
    T = T_mandrel_tcp(machine, q)
    d, i = tree.query(T[:, :3, 3])
    cos = np.clip(np.einsum("ij,ij->i", T[:, :3, 2], z_ref[i]), -1.0, 1.0)
    assert d.max() <= cfg.post.chord_tolerance_m + 1e-7
    assert np.degrees(np.arccos(cos)).max() <= cfg.post.angle_tolerance_deg + 1e-3
    assert d.max() > 0.5 * cfg.post.chord_tolerance_m  # the blocks use the tolerance, not a fraction of it


def test_controller_stays_inside_the_machine_limits(program: NCProgram, profile: NCProfile, machine: Machine) -> None:
    motion = program.motion(machine, profile.blend_fraction)
    assert np.all(motion.peak_acceleration() <= machine.acceleration_limits * (1 + 1e-9))
    assert np.all(motion.peak_velocity() <= machine.velocity_limits)


def test_adaptive_blocks_beat_a_fixed_interval_post(posted: PostResult) -> None:
    report = posted.report
    assert posted.fixed_blocks == report["fixed_interval"]["blocks"]
    assert report["adaptive"]["blocks_chord_search"] < report["adaptive"]["blocks"] < posted.fixed_blocks
    assert report["adaptive"]["worst_chord_mm"] <= 0.05


# ------------------------------------------------------------- bad programs
@pytest.mark.parametrize(
    ("old", "new", "words"),
    [
        ("N40 G1", "N40 Q5 G1", ("unknown word 'Q5'",)),
        ("N40 G1", "N40 G2", ("unknown word 'G2'", "allowed G codes")),
        ("F120.", "", ("without a feed",)),
        (r"N150 G1 A[-\d.]+", "N150 G1 A-200.5", ("axis 'A-200.5' (mandrel) is beyond", "-180 <= value <= 180")),
        ("N150 G1 A", "N150 G1 A-100.5 A", ("address A twice in one block", "allowed: once per block")),
        ("F120.", "F1. F120.", ("address F twice in one block ('F1.', 'F120.')",)),
        ("N150 G1 A", "N150 G1 A1" + "0" * 400 + " A", ("too many digits",)),
        ("M110 P3", "M110", ("needs the tow number",)),
        ("AFPSIM-CELL-ISO 1.0.0", "AFPSIM-CELL-ISO 0.9.0", ("allowed: profile afpsim-cell-iso 1.0.0",)),
    ],
)
def test_bad_programs_name_the_line(
    posted: PostResult, profile: NCProfile, machine: Machine, old: str, new: str, words: tuple[str, ...]
) -> None:
    lines = posted.text.splitlines()
    number = next(i for i, line in enumerate(lines, start=1) if re.search(old, line))
    lines[number - 1] = re.sub(old, new, lines[number - 1], count=1)
    with pytest.raises(NCProgramError) as exc:
        parse_program("\n".join(lines), profile, machine, "bad.nc")
    msg = str(exc.value)
    assert "\n" not in msg
    if "PROFILE" not in lines[number - 1]:
        assert exc.value.line == number and f"line {number}:" in msg
    for w in words:
        assert w in msg


def afpsim(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "afpsim", *args], capture_output=True, text=True, timeout=300)


def test_cli_bad_program_exits_2_with_the_line(tmp_path: Path, posted: PostResult) -> None:
    bad = tmp_path / "bad.nc"
    bad.write_text(posted.text.replace("N160 G1", "N160 G1 W3", 1))
    out = tmp_path / "out"
    r = afpsim("run", "--program", str(bad), "--out", str(out))
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "line" in r.stderr and "'W3'" in r.stderr
    assert not out.exists() or not any(out.iterdir())


def test_program_for_another_course_is_refused(tmp_path: Path, posted: PostResult, machine: Machine) -> None:
    path = tmp_path / PROGRAM_FILE
    path.write_text(posted.text)
    other = dataclasses.replace(Config(), course=dataclasses.replace(Config().course, phi0_deg=-174.0))
    with pytest.raises(NCProgramError, match="leaves the course"):
        replay_program(path, other, machine, course_for(other))


def test_too_fast_program_is_refused(tmp_path: Path, posted: PostResult, machine: Machine, course: Course) -> None:
    lines = []
    for line in posted.text.splitlines():
        if " G1 A" in line and " F" in line:
            head, feed = line.rsplit(" F", 1)
            line = f"{head} F{float(feed) * 3:.3f}"
        lines.append(line)
    path = tmp_path / PROGRAM_FILE
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InfeasiblePathError, match=r"the controller moves '.*' at .*; allowed: <= .* \(machine limit\)"):
        replay_program(path, Config(), machine, course)


def test_uneven_block_times_exceed_the_acceleration_limit(
    tmp_path: Path, posted: PostResult, machine: Machine, course: Course
) -> None:
    """One lay-up block 40 % faster: its neighbours' blends no longer fit, and the replay names that block."""
    lines = posted.text.splitlines()
    k = next(i for i, line in enumerate(lines) if line.startswith("N800 G1"))
    head, feed = lines[k].rsplit(" F", 1)
    lines[k] = f"{head} F{float(feed) * 1.4:.3f}"
    path = tmp_path / PROGRAM_FILE
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InfeasiblePathError, match=r"line (\d+): the controller accelerates") as exc:
        replay_program(path, Config(), machine, course)
    assert abs(int(str(exc.value).split("line ")[1].split(":")[0]) - (k + 1)) <= 1


def test_block_numbers_are_optional(posted: PostResult, cfg: Config, machine: Machine, profile: NCProfile) -> None:
    from afpsim.output.nc import course_sections, format_program

    plain = dataclasses.replace(profile, block_numbers=False)
    start, sections = course_sections(cfg, machine, posted.T, posted.Q)
    text, _ = format_program(plain, machine, start, sections, [], "no numbers")
    assert not any(line.startswith("N") for line in text.splitlines())
    program = parse_program(text, plain, machine)
    first, last = _layup(program)
    assert np.allclose(program.Q[first : last + 1], parse_program(posted.text, profile, machine).Q[first : last + 1])


# ------------------------------------------------------------------ the CLI
def test_post_writes_the_program_and_its_report(tmp_path: Path) -> None:
    r = afpsim("post", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([PROGRAM_FILE, POST_REPORT_FILE])
    assert "lay-up blocks" in r.stdout


def test_post_takes_a_plan_file(tmp_path: Path, cfg: Config, machine: Machine, course: Course) -> None:
    from afpsim.app.post import write_post_outputs
    from afpsim.planning.planner import write_trajectory_csv

    plan_csv = tmp_path / "joint_trajectory.csv"
    write_trajectory_csv(plan_csv, plan_course(cfg, machine, course).trajectory, cfg.plan.control_rate_hz)
    report = write_post_outputs(cfg, tmp_path / "out", plan_file=str(plan_csv))
    assert report["plan"]["source"] == str(plan_csv)
    assert report["adaptive"]["worst_chord_mm"] <= 0.05
    assert report["adaptive"]["blocks"] < report["fixed_interval"]["blocks"]
    assert (tmp_path / "out" / PROGRAM_FILE).is_file()


def test_run_refuses_plan_and_program_together(tmp_path: Path) -> None:
    r = afpsim("run", "--plan", "a.csv", "--program", "b.nc", "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and "not allowed together" in r.stderr


# ----------------------------------------------------------------- replay
@pytest.mark.slow
def test_replayed_default_course_meets_the_run_targets(tmp_path: Path, posted: PostResult) -> None:
    """The whole default course: program -> controller -> MuJoCo, measured against the course's desired poses."""
    path = tmp_path / PROGRAM_FILE
    path.write_text(posted.text)
    report: dict[str, Any] = run_pipeline(Config(), tmp_path / "out", program=str(path))
    sim = report["simulation"]
    assert sim["max_in_plane_err_mm"] <= 0.1
    assert sim["max_tool_axis_err_deg"] <= 0.05
    assert sim["force_within_band_share"] >= 0.95
    assert sim["liftoff_intervals_s"] == []
    assert report["plan"]["method"] == "NC program"
    assert report["plan"]["max_chord_deviation_mm"] <= 0.05
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted(RUN_FILES)
