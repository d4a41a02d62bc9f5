"""One test per defect of issue 10, through the command line as a user meets it.

Each test failed on the main branch before the fix (the closing note of the
issue lists the before/after of each); defect 6 (roller width) is the
collision branch's. They use only the command line and the file contracts.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from afpsim.app.cli import main

SHORT_TOML = "[course]\nalpha_deg = 45.0\ns0_m = 0.6\nphi0_deg = -30.0\ntrim_end_m = 0.6216\n"
REPO = Path(__file__).resolve().parent.parent


def run_cli(*args: str, capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def afpsim(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "afpsim", *args], capture_output=True, text=True, timeout=timeout)


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(scope="module")
def plans(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """joint_trajectory.csv of the short course, of a geodesic course from the same start, and at scale 2.9."""
    root = tmp_path_factory.mktemp("plans")
    out: dict[str, Path] = {}
    for name, extra in (
        ("good", ""),
        ("geodesic", 'kind = "geodesic"\n'),
        ("scale", "[mandrel]\nscale = 2.9\n"),
    ):
        (root / f"{name}.toml").write_text(SHORT_TOML + extra)
        res = afpsim("plan", "--config", str(root / f"{name}.toml"), "--out", str(root / name), "--quiet")
        assert res.returncode == 0, res.stderr
        out[name] = root / name / "joint_trajectory.csv"
    return out


# ------------------------------------------------------------------ defect 0
def test_0_packaged_models_are_a_real_folder() -> None:
    """From a wheel, afpsim.models must be a real folder (a namespace package gives a MultiplexedPath)."""
    models = Path(str(resources.files("afpsim.models")))
    assert (models / "machine.toml").is_file(), models


# ------------------------------------------------------------------ defect 1
def _half(path: Path, where: Path) -> Path:
    lines = path.read_text().splitlines()
    where.write_text("\n".join(lines[: len(lines) // 2]) + "\n")
    return where


def _step(path: Path, where: Path) -> Path:
    lines = path.read_text().splitlines()
    row = lines[200].split(",")
    row[4] = repr(float(row[4]) + 0.05)  # z jumps 5 cm for one row (50 m/s)
    lines[200] = ",".join(row)
    where.write_text("\n".join(lines) + "\n")
    return where


@pytest.mark.parametrize("case", ["geodesic", "scale", "half", "step"])
def test_1_a_plan_that_does_not_match_the_course_is_refused(
    plans: dict[str, Path], tmp_path: Path, case: str, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "short.toml").write_text(SHORT_TOML)
    plan = {
        "geodesic": lambda: plans["geodesic"],
        "scale": lambda: plans["scale"],
        "half": lambda: _half(plans["good"], tmp_path / "half.csv"),
        "step": lambda: _step(plans["good"], tmp_path / "step.csv"),
    }[case]()
    out = tmp_path / "out"
    code, _, err = run_cli("run", "--config", str(tmp_path / "short.toml"), "--plan", str(plan), "--out", str(out),
                           "--quiet", capsys=capsys)  # fmt: skip
    assert code == 2, err
    line = one_line(err)
    assert "plan file" in line and "line " in line and "allowed:" in line, line
    if case == "step":
        assert "line 201" in line and "velocity of 'z'" in line, line
    assert not out.exists()


# ------------------------------------------------------------------ defect 2
@pytest.mark.slow
def test_2_simulated_errors_are_measured_against_the_desired_path(plans: dict[str, Path], tmp_path: Path) -> None:
    """A plan made for a mandrel 0.3 % larger, let through with a 10 mm tolerance: the report must show the miss."""
    cfg = tmp_path / "c.toml"
    cfg.write_text(SHORT_TOML + "[mandrel]\nscale = 2.99\n[sim]\nplan_position_tolerance_m = 0.01\n"
                   "plan_angle_tolerance_deg = 1.0\n")  # fmt: skip
    out = tmp_path / "out"
    res = afpsim("run", "--config", str(cfg), "--plan", str(plans["good"]), "--out", str(out), "--quiet")
    assert res.returncode == 0, res.stderr
    report = json.loads((out / "report.json").read_text())
    desired = np.loadtxt(out / "desired_path.csv", delimiter=",", skiprows=1)
    sim = np.loadtxt(out / "simulated_path.csv", delimiter=",", skiprows=1)
    duration = np.loadtxt(out / "joint_trajectory.csv", delimiter=",", skiprows=1)[-1, 0]
    sim = sim[(sim[:, 0] >= 0.0) & (sim[:, 0] <= duration)]
    # independent measure: distance of the simulated nip from the nearest desired sample, normal part removed
    _, k = cKDTree(desired[:, 1:4]).query(sim[:, 1:4])
    w, x, y, z = desired[k, 4:8].T
    z_axis = np.column_stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    err = sim[:, 1:4] - desired[k, 1:4]
    in_plane = np.linalg.norm(err - np.einsum("ij,ij->i", err, z_axis)[:, None] * z_axis, axis=1) * 1e3
    spacing_mm = 2.0
    assert np.max(in_plane) > 1.0  # the plan really misses the course by millimetres
    assert report["simulation"]["max_in_plane_err_mm"] >= np.max(in_plane) - spacing_mm / 2
    assert not report["targets"]["max_in_plane_err_mm"]["met"]


# ------------------------------------------------------------------ defect 3
@pytest.mark.parametrize(
    ("name", "text", "command"),
    [
        ("file as --out", None, "file"),
        ("under a file", None, "under"),
        ("config not UTF-8", b"[course]\nalpha_deg = 45.0 # \xff\xfe\n", "plan"),
        ("config not UTF-8 (run)", b"\xff\xfe", "run"),
        ("config not UTF-8 (config)", b"\xff\xfe", "config"),
        ("machine file not UTF-8", b"\xff", "machine"),
    ],
)
def test_3_os_errors_and_undecodable_files_exit_2_with_one_line(
    tmp_path: Path, name: str, text: bytes | None, command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "short.toml").write_text(SHORT_TOML)
    (tmp_path / "afile").write_text("not a folder")
    args: list[str]
    if command == "file":
        args = ["plan", "--config", str(tmp_path / "short.toml"), "--out", str(tmp_path / "afile")]
    elif command == "under":
        args = ["plan", "--config", str(tmp_path / "short.toml"), "--out", str(tmp_path / "afile" / "out")]
    elif command == "machine":
        (tmp_path / "m.toml").write_bytes(text or b"")
        (tmp_path / "c.toml").write_text(f'[machine]\nfile = "{tmp_path / "m.toml"}"\n')
        args = ["plan", "--config", str(tmp_path / "c.toml"), "--out", str(tmp_path / "out")]
    else:
        (tmp_path / "c.toml").write_bytes(text or b"")
        args = [command, "--config", str(tmp_path / "c.toml")]
        if command != "config":
            args += ["--out", str(tmp_path / "out")]
    before = sorted(p.name for p in tmp_path.iterdir())
    code, _, err = run_cli(*args, "--quiet", capsys=capsys)
    assert code == 2, err
    line = one_line(err)
    assert str(tmp_path) in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert (tmp_path / "afile").read_text() == "not a folder"


@pytest.mark.parametrize(
    ("toml", "key"),
    [
        ("[course]\nspacing_m = 1e-5\n", "course.spacing_m"),
        ("[mandrel]\nchordal_error_m = 1.5e-5\n", "chordal_error_m"),
    ],
)
def test_3_a_value_too_fine_to_compute_is_refused_at_once(
    tmp_path: Path, toml: str, key: str, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "c.toml").write_text(toml)
    command = "path" if "course" in toml else "scene"
    code, _, err = run_cli(command, "--config", str(tmp_path / "c.toml"), "--out", str(tmp_path / "o"), capsys=capsys)
    assert code == 2, err
    line = one_line(err)
    assert key in line and "allowed:" in line and ("samples" in line or "faces" in line), line
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ defect 4
HOOKED = """
import os, signal, sys
class _Hook:
    def find_spec(self, name, path=None, target=None):
        if name == "trimesh.path":  # imported inside trimesh's own `except BaseException`
            sys.meta_path.remove(self)
            os.kill(os.getpid(), signal.SIGINT)
        return None
sys.meta_path.insert(0, _Hook())
from afpsim.app.cli import main
raise SystemExit(main(sys.argv[1:]))
"""


def test_4_sigint_during_the_heavy_imports_exits_130_and_writes_nothing(tmp_path: Path) -> None:
    (tmp_path / "short.toml").write_text(SHORT_TOML)
    (tmp_path / "hooked.py").write_text(HOOKED)
    out = tmp_path / "out"
    res = subprocess.run(
        [sys.executable, str(tmp_path / "hooked.py"), "plan", "--config", str(tmp_path / "short.toml"), "--out",
         str(out)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert res.returncode == 130, res.stderr
    assert "interrupted" in one_line(res.stderr)
    assert not out.exists() and not list(tmp_path.glob(".afpsim-*"))


def test_4_sigterm_while_staging_exits_143_and_leaves_no_staging_folder(tmp_path: Path) -> None:
    (tmp_path / "short.toml").write_text(SHORT_TOML)
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    proc = subprocess.Popen(
        [sys.executable, "-m", "afpsim", "run", "--config", str(tmp_path / "short.toml"), "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline and proc.poll() is None:
        stage = list(out.glob(".afpsim-*"))
        if stage and any(stage[0].iterdir()):
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before it could be stopped"
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, stderr
    assert "interrupted" in one_line(stderr)
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt"]


# ------------------------------------------------------------------ defect 5
def test_5_a_failed_run_leaves_no_new_folder(tmp_path: Path) -> None:
    """An infeasible course (exit 3, found while planning inside the staged run) adds no folder."""
    (tmp_path / "hoop.toml").write_text("[course]\nalpha_deg = 90.0\nturns = 1.0\ns0_m = 0.05\nphi0_deg = 0.0\n")
    out = tmp_path / "new" / "out"
    res = afpsim("run", "--config", str(tmp_path / "hoop.toml"), "--out", str(out))
    assert res.returncode == 3, res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hoop.toml"]


def test_5_a_folder_holds_one_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``plan`` into an earlier ``run``'s folder removes that run's other files; inputs and other files stay."""
    out = tmp_path / "out"
    out.mkdir()
    earlier = ["scene.xml", "mandrel.stl", "simulated_path.csv", "recording.rrd", "paths.png", "report.json"]
    for name in earlier:
        (out / name).write_text("from an earlier run")
    (out / "notes.txt").write_text("mine")
    (out / "short.toml").write_text(SHORT_TOML)
    code, _, err = run_cli("plan", "--config", str(out / "short.toml"), "--out", str(out), "--quiet", capsys=capsys)
    assert code == 0, err
    written = ["desired_path.csv", "joint_trajectory.csv", "manifold.png", "report.json"]
    assert sorted(p.name for p in out.iterdir()) == sorted([*written, "notes.txt", "short.toml"])
    manifest = json.loads((out / "report.json").read_text())["manifest"]
    assert sorted(manifest["files"]) == sorted(written)
    assert sorted(manifest["removed"]) == sorted(set(earlier) - set(written))


# ------------------------------------------------------------------ defect 7
def test_7_baseline_home_is_checked_before_any_work(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import afpsim.scene

    def no_scene(*args: object, **kwargs: object) -> None:
        raise AssertionError("the scene was built before baseline.home was checked")

    monkeypatch.setattr(afpsim.scene, "stage_scene", no_scene)
    (tmp_path / "c.toml").write_text(SHORT_TOML + "[baseline]\nhome = [10.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0]\n")
    code, _, err = run_cli("run", "--ik", "mink", "--config", str(tmp_path / "c.toml"), "--out", str(tmp_path / "o"),
                           capsys=capsys)  # fmt: skip
    assert code == 2, err
    assert "baseline.home[0]" in one_line(err)


def test_7_a_warning_is_one_line_even_under_quiet(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "c.toml").write_text(SHORT_TOML + "[process]\nmin_steering_radius_m = 100.0\n")
    code, out, err = run_cli("path", "--config", str(tmp_path / "c.toml"), "--out", str(tmp_path / "o"), "--quiet",
                             capsys=capsys)  # fmt: skip
    assert code == 0 and out == ""
    assert one_line(err).startswith("afpsim: warning: course bends tighter than process.min_steering_radius_m")


def test_7_numbers_in_messages_are_plain(
    plans: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = plans["good"].read_text().splitlines()
    row = lines[10].split(",")
    row[4] = "1.5"  # z beyond its +-1 m range
    lines[10] = ",".join(row)
    (tmp_path / "p.csv").write_text("\n".join(lines) + "\n")
    (tmp_path / "c.toml").write_text(SHORT_TOML)
    code, _, err = run_cli("run", "--config", str(tmp_path / "c.toml"), "--plan", str(tmp_path / "p.csv"), "--out",
                           str(tmp_path / "o"), capsys=capsys)  # fmt: skip
    assert code == 2
    line = one_line(err)
    assert "= 1.5;" in line and "np." not in line, line


def test_7_hoop_claim_in_docs_matches_the_planner(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """docs/bench.md: a one-turn hoop at s0 = 0.05 m, phi0 = -175 deg plans on the Table 1 mandrel range."""
    (tmp_path / "c.toml").write_text("[course]\nalpha_deg = 90.0\nturns = 1.0\ns0_m = 0.05\nphi0_deg = -175.0\n")
    code, _, err = run_cli("plan", "--config", str(tmp_path / "c.toml"), "--out", str(tmp_path / "o"), "--quiet",
                           capsys=capsys)  # fmt: skip
    assert code == 0, err
    text = " ".join((REPO / "docs" / "bench.md").read_text().split())
    assert "hoops 360 deg: they need the continuous" not in text
    assert "s0 = 0.05 or 0.2 m, phi0 = -175 deg plans without the option" in text
