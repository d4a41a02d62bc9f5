"""``afpsim run``: the whole pipeline on a short course, its files, bad plan files and interruptions."""

from __future__ import annotations

import io
import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest
from rerun.chunk import RrdReader

from afpsim.app import run as run_module
from afpsim.app.run import Progress, run_pipeline, summary_table
from afpsim.config import Config, CourseConfig, SimConfig
from afpsim.contracts import DESIRED_PATH_HEADER, JOINT_NAMES, RUN_FILES, SIMULATED_PATH_HEADER, TRAJECTORY_HEADER
from afpsim.errors import ConfigError

# about 0.2 m at 45 deg across the middle of the duct
SHORT = CourseConfig(alpha_deg=45.0, s0_m=0.6, phi0_deg=-30.0, trim_end_m=1.3716 - 0.75)
SHORT_TOML = "[course]\nalpha_deg = 45.0\ns0_m = 0.6\nphi0_deg = -30.0\ntrim_end_m = 0.6216\n"
HEADERS = {
    "desired_path.csv": DESIRED_PATH_HEADER,
    "joint_trajectory.csv": TRAJECTORY_HEADER,
    "simulated_path.csv": SIMULATED_PATH_HEADER,
}


def afpsim(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "afpsim", *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def short_run(tmp_path_factory: Any) -> tuple[Path, subprocess.CompletedProcess[str]]:
    root = tmp_path_factory.mktemp("run")
    (root / "short.toml").write_text(SHORT_TOML)
    out = root / "out"
    res = afpsim("run", "--config", str(root / "short.toml"), "--out", str(out), "--quiet")
    return out, res


def test_short_course_through_afpsim_run_meets_the_bounds(short_run: tuple[Path, Any]) -> None:
    out, res = short_run
    assert res.returncode == 0, res.stderr
    assert res.stdout == "" and res.stderr == ""
    report = json.loads((out / "report.json").read_text())
    sim = report["simulation"]
    assert sim["max_in_plane_err_mm"] <= 0.1
    assert sim["max_tool_axis_err_deg"] <= 0.05
    assert sim["max_normal_offset_mm"] <= 0.5
    assert sim["force_within_band_share"] >= 0.95
    assert sim["liftoff_intervals_s"] == []
    assert sim["mujoco_warnings"] == {}
    assert report["scene"]["collision"]["max_deviation_mm"] <= 0.02
    met = {k: v["met"] for k, v in report["targets"].items() if k != "real_time_factor"}  # speed: benchmarks/
    assert all(met.values()), met
    assert report["course"]["length_m"] == pytest.approx(0.235, abs=0.03)


def test_every_output_file_exists_parses_and_has_its_header(short_run: tuple[Path, Any]) -> None:
    out, _ = short_run
    assert sorted(p.name for p in out.iterdir()) == sorted(RUN_FILES)
    for name, header in HEADERS.items():
        lines = (out / name).read_text().splitlines()
        assert lines[0] == ",".join(header), name
        data = np.loadtxt(out / name, delimiter=",", skiprows=1)
        assert data.shape[1] == len(header) and data.shape[0] > 10 and np.all(np.isfinite(data)), name
    traj = np.loadtxt(out / "joint_trajectory.csv", delimiter=",", skiprows=1)
    sim = np.loadtxt(out / "simulated_path.csv", delimiter=",", skiprows=1)
    assert np.all(np.diff(traj[:, 0]) > 0) and np.all(np.diff(sim[:, 0]) > 0)
    # the simulated path shares the plan's clock: 0 where the course starts
    assert sim[0, 0] < 0.0 < sim[-1, 0] and traj[0, 0] == 0.0
    model = mujoco.MjModel.from_xml_path(str(out / "scene.xml"))
    assert tuple(model.joint(i).name for i in range(7)) == JOINT_NAMES
    report = json.loads((out / "report.json").read_text())
    assert {"config", "versions", "scene", "course", "plan", "simulation", "targets", "recording", "timings"} <= set(
        report
    )
    assert report["recording"]["bytes"] == (out / "recording.rrd").stat().st_size
    for png in ("paths.png", "manifold.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_recording_holds_the_mandrel_both_paths_and_the_series(short_run: tuple[Path, Any]) -> None:
    out, _ = short_run
    entities: dict[str, set[str]] = {}
    for chunk in RrdReader(out / "recording.rrd").stream().to_chunks():
        fields = {f.name for f in chunk.to_record_batch().schema}
        entities.setdefault(chunk.entity_path.lstrip("/"), set()).update(fields | set(chunk.timeline_names))
    assert "Mesh3D:vertex_positions" in entities["world/mandrel/mesh"]
    assert {"Transform3D:quaternion", "sim_time", "waypoint"} <= entities["world/mandrel"]
    for path in ("world/mandrel/desired_path", "world/mandrel/simulated_path"):
        assert "LineStrips3D:strips" in entities[path]
    for series in ("plots/force/contact_n", "plots/errors/in_plane_mm", "plots/joints/mandrel"):
        assert {"Scalars:scalars", "sim_time", "waypoint"} <= entities[series]


def test_summary_table(short_run: tuple[Path, Any]) -> None:
    out, _ = short_run
    text = summary_table(json.loads((out / "report.json").read_text()))
    for row in ("in-plane error", "normal offset", "tool-axis error", "compaction force", "real-time factor"):
        assert row in text


def test_a_plan_file_is_simulated_as_planned(short_run: tuple[Path, Any], tmp_path: Path) -> None:
    out, _ = short_run
    cfg = Config(course=SHORT, sim=SimConfig(plan_file=str(out / "joint_trajectory.csv")))
    report = run_pipeline(cfg, tmp_path / "again")
    assert report["plan"]["method"] == "plan file"
    first = json.loads((out / "report.json").read_text())["simulation"]
    again = report["simulation"]
    assert again["max_in_plane_err_mm"] <= 0.1 and again["force_within_band_share"] >= 0.95
    assert again["max_in_plane_err_mm"] == pytest.approx(first["max_in_plane_err_mm"], abs=0.01)
    assert "no manifold route" in report["figures"]["manifold.png"]


def _bad_plan(good: Path, case: str, where: Path) -> Path:
    lines = good.read_text().splitlines()
    row = lines[10].split(",")
    if case == "wrong columns":
        lines[0] = "t,mandrel,x,y,z,wrist1,wrist2,wrist3,extra"
    elif case == "nan":
        row[4] = "nan"
        lines[10] = ",".join(row)
    elif case == "joint out of range":
        row[1 + JOINT_NAMES.index("z")] = "1.5"
        lines[10] = ",".join(row)
    elif case == "time not increasing":
        lines[11] = lines[10]
    path = where / f"{case.replace(' ', '_')}.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("case", ["wrong columns", "nan", "joint out of range", "time not increasing"])
def test_bad_plan_file_exits_2_with_one_line_and_writes_nothing(
    short_run: tuple[Path, Any], tmp_path: Path, case: str
) -> None:
    plan = _bad_plan(short_run[0] / "joint_trajectory.csv", case, tmp_path)
    (tmp_path / "c.toml").write_text(SHORT_TOML + f'\n[sim]\nplan_file = "{plan}"\n')
    out = tmp_path / "out"
    res = afpsim("run", "--config", str(tmp_path / "c.toml"), "--out", str(out))
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "plan file" in lines[0] and "Traceback" not in res.stderr, res.stderr
    assert not out.exists() or list(out.iterdir()) == []


def test_unknown_ik_is_refused() -> None:
    with pytest.raises(ConfigError, match="allowed: 'manifold', 'mink'"):
        run_pipeline(Config(course=SHORT), "unused", ik="newton")


def test_interrupt_during_recording_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A Ctrl-C while the recording is half written publishes no file, not even the finished ones."""
    from afpsim.output import record

    def half_then_interrupt(path: Path, *args: Any, **kwargs: Any) -> None:
        Path(path).write_bytes(b"RRF2 half a recording")
        raise KeyboardInterrupt

    monkeypatch.setattr(record, "write_recording", half_then_interrupt)
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        run_pipeline(Config(course=SHORT), out)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_ctrl_c_exits_130_and_leaves_no_file(tmp_path: Path) -> None:
    (tmp_path / "short.toml").write_text(SHORT_TOML)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "afpsim", "run", "--config", str(tmp_path / "short.toml"), "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120.0
    # interrupt once the run is writing its staged files
    while time.monotonic() < deadline and proc.poll() is None:
        stage = list(tmp_path.glob(".afpsim-*"))  # a new --out is staged beside it
        if stage and any(stage[0].iterdir()):
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["short.toml"]


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bar_only_on_a_terminal() -> None:
    quiet = io.StringIO()
    with Progress(True, quiet).stage("simulate") as update:
        update(0.5)
    assert quiet.getvalue() == ""
    tty = _Terminal()
    with Progress(True, tty).stage("simulate") as update:
        update(0.5)
    text = tty.getvalue()
    assert "simulate" in text and " 50.0 %" in text and text.endswith("100.0 %\n")
    silent = _Terminal()
    with Progress(False, silent).stage("simulate") as update:
        update(0.5)
    assert silent.getvalue() == ""


def test_targets_block_marks_what_is_missed() -> None:
    sim = {
        "max_in_plane_err_mm": 0.2,
        "max_tool_axis_err_deg": 0.01,
        "max_normal_offset_mm": 0.1,
        "force_within_band_share": 0.99,
        "liftoff_intervals_s": [[0.1, 0.2]],
        "mujoco_warnings": {},
        "real_time_factor": 30.0,
    }
    targets = run_module.run_targets(sim, 0.01)
    assert not targets["max_in_plane_err_mm"]["met"] and not targets["liftoff_intervals"]["met"]
    assert targets["max_tool_axis_err_deg"]["met"] and targets["real_time_factor"]["met"]
