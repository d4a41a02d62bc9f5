"""Fuzz the output folder: every state a hostile ``--out`` can be in, for three commands.

Each case prepares ``--out`` (missing, empty, an earlier run's files, a folder
at a file name, a FIFO, a socket or a symlink to a device at one of afpsim's
names, read-only, the command's own inputs inside it, locked by another
process, ...), runs the command line in-process and checks the one rule a
user relies on: either the command exits 0, its files are published and every
file that was there and is not afpsim's, or is an input, is unchanged; or it
exits 2 with one line on stderr and ``--out`` is exactly as it was (names,
kinds, contents, link targets). Nothing may block: a watchdog fails a case
that runs past 60 s. Each case also states the exit code it must give, so a
command that refused everything would fail too.

The commands are ``afpsim path``, ``afpsim manifold --pose 0`` and ``afpsim
plan`` with their figures stubbed and the plan computed once, so the whole
suite runs in seconds.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import stat
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from afpsim.app import commands
from afpsim.app.cli import main
from afpsim.config import load_config
from afpsim.contracts import AFPSIM_FILES

SHORT = "[course]\nalpha_deg = 45.0\ns0_m = 0.6\nphi0_deg = -30.0\ntrim_end_m = 0.6216\n"
WRITES = {
    "path": ("desired_path.csv", "course.png"),
    "manifold": ("manifold.json", "manifold.png"),
    "plan": ("desired_path.csv", "joint_trajectory.csv", "manifold.png", "report.json"),
}
ARGS = {"path": ["path"], "manifold": ["manifold", "--pose", "0"], "plan": ["plan"]}
LOCK_HOLDER = """
import sys, time
from afpsim.files import output_lock
with output_lock(sys.argv[1]):
    print("held", flush=True)
    time.sleep(60)
"""

Snapshot = dict[str, tuple[str, Any]]


def snapshot(root: Path) -> Snapshot:
    """Every entry under ``root``: its kind and its content, link target or nothing (FIFOs are not opened)."""
    out: Snapshot = {}
    if not os.path.lexists(root):
        return out
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            mode = os.lstat(p).st_mode
            rel = str(p.relative_to(root))
            if stat.S_ISLNK(mode):
                out[rel] = ("link", os.readlink(p))
            elif stat.S_ISREG(mode):
                out[rel] = ("file", p.read_bytes())
            elif stat.S_ISDIR(mode):
                out[rel] = ("dir", None)
            else:
                out[rel] = ("special", stat.S_IFMT(mode))
    return out


@pytest.fixture(scope="module")
def plan_result() -> Any:
    cfg = load_config_text(SHORT)
    from afpsim.machine import machine_for

    return commands.plan_course(cfg, machine_for(cfg))


def load_config_text(text: str) -> Any:
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "c.toml").write_text(text)
        return load_config(Path(d) / "c.toml")


@pytest.fixture(autouse=True)
def _stubs(monkeypatch: pytest.MonkeyPatch, plan_result: Any) -> None:
    def figure(*args: Any, **kwargs: Any) -> None:
        path = next(a for a in (*args, *kwargs.values()) if isinstance(a, Path))
        path.write_bytes(b"\x89PNG stub")

    for name in ("plot_course", "plot_pose_manifold", "plot_manifold_map"):
        monkeypatch.setattr(commands, name, figure)
    monkeypatch.setattr(commands, "plan_course", lambda cfg, machine: plan_result)


@pytest.fixture
def watchdog() -> Iterator[None]:
    def fire(signum: int, frame: object) -> None:
        raise TimeoutError("the command blocked")

    old = signal.signal(signal.SIGALRM, fire)
    signal.alarm(60)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _earlier(out: Path) -> None:
    out.mkdir()
    for name in ("scene.xml", "mandrel.stl", "recording.rrd", "simulated_path.csv", "manifold.png"):
        (out / name).write_text("from an earlier run")
    (out / "future.csv").write_text("listed by the earlier manifest")
    (out / "report.json").write_text(json.dumps({"manifest": {"files": ["future.csv", "report.json"]}}))
    (out / "notes.txt").write_text("mine")
    (out / "sub").mkdir()
    (out / "sub" / "desired_path.csv").write_text("mine, in a subfolder")


def _fifo(name: str) -> Callable[[Path], None]:
    def make(out: Path) -> None:
        out.mkdir(exist_ok=True)
        os.mkfifo(out / name)

    return make


def _link(name: str, to: str) -> Callable[[Path], None]:
    def make(out: Path) -> None:
        out.mkdir(exist_ok=True)
        if to == "fifo":
            os.mkfifo(out / "a.fifo")
            os.symlink(out / "a.fifo", out / name)
        elif to == "user file":
            (out.parent / "precious.txt").write_text("the user's")
            os.symlink(out.parent / "precious.txt", out / name)
        else:
            os.symlink(to, out / name)

    return make


def _folder_at(name: str) -> Callable[[Path], None]:
    def make(out: Path) -> None:
        _earlier(out)
        (out / name).unlink(missing_ok=True)
        (out / name).mkdir()
        (out / name / "inside.txt").write_text("mine")

    return make


def _socket(name: str) -> Callable[[Path], None]:
    def make(out: Path) -> None:
        out.mkdir(exist_ok=True)
        cwd = os.getcwd()
        os.chdir(out)  # a short relative name: socket paths are limited to about 100 bytes
        try:
            s = socket.socket(socket.AF_UNIX)
            s.bind(name)
            s.close()
        finally:
            os.chdir(cwd)

    return make


def _read_only(out: Path) -> None:
    _earlier(out)
    out.chmod(0o555)


def _stale_lock(out: Path) -> None:
    _earlier(out)
    (out / ".afpsim.lock").write_text("999999999\n")  # left by a killed process: its lock went with it
    (out / ".afpsim-leftover").mkdir()  # a staging folder of a killed run


# (name, how --out is prepared, {command: expected exit code}; a missing command: 0)
STATES: list[tuple[str, Callable[[Path], None], dict[str, int]]] = [
    ("missing", lambda out: None, {}),
    ("missing, nested", lambda out: None, {}),
    ("empty", lambda out: out.mkdir(), {}),
    ("earlier outputs", _earlier, {}),
    ("a stale lock and staging folder", _stale_lock, {}),
    ("folder at desired_path.csv", _folder_at("desired_path.csv"), {"path": 2, "plan": 2}),
    ("folder at course.png", _folder_at("course.png"), {"path": 2}),
    ("folder at manifold.png", _folder_at("manifold.png"), {"manifold": 2, "plan": 2}),
    ("folder at joint_trajectory.csv", _folder_at("joint_trajectory.csv"), {"plan": 2}),
    ("folder at report.json", _folder_at("report.json"), {"plan": 2}),
    ("folder at scene.xml (not written)", _folder_at("scene.xml"), {}),
    ("FIFO at report.json", _fifo("report.json"), {"path": 2, "manifold": 2, "plan": 2}),
    ("FIFO at desired_path.csv", _fifo("desired_path.csv"), {"path": 2, "manifold": 2, "plan": 2}),
    ("FIFO at a name not afpsim's", _fifo("mine.fifo"), {}),
    ("socket at manifold.json", _socket("manifold.json"), {"path": 2, "manifold": 2, "plan": 2}),
    ("report.json -> /dev/zero", _link("report.json", "/dev/zero"), {"path": 2, "manifold": 2, "plan": 2}),
    ("course.png -> /dev/null", _link("course.png", "/dev/null"), {"path": 2, "manifold": 2, "plan": 2}),
    ("manifold.png -> a FIFO", _link("manifold.png", "fifo"), {"path": 2, "manifold": 2, "plan": 2}),
    ("desired_path.csv -> a folder", _link("desired_path.csv", "/"), {"path": 2, "plan": 2}),
    ("desired_path.csv -> nothing", _link("desired_path.csv", "/nonexistent/x"), {}),
    ("desired_path.csv -> a user's file", _link("desired_path.csv", "user file"), {}),
    ("read-only", _read_only, {"path": 2, "manifold": 2, "plan": 2}),
]
INPUT_STATES = ["config at desired_path.csv", "config at scene.xml", "config at report.json", "config inside"]
INPUT_CODES = {"config at report.json": {"plan": 2}}  # report.json is the commit point: not kept, refused
CASES = [(s[0], c) for s in STATES for c in WRITES] + [(s, c) for s in INPUT_STATES for c in WRITES]


def _expected(state: str, command: str) -> int:
    if state == "read-only" and os.geteuid() == 0:
        return 0  # root writes anyway
    codes = next((s[2] for s in STATES if s[0] == state), INPUT_CODES.get(state, {}))
    return codes.get(command, 0)


def _prepare(tmp_path: Path, state: str) -> tuple[Path, Path]:
    out = tmp_path / ("a/b/out" if state == "missing, nested" else "out")
    config = tmp_path / "c.toml"
    config.write_text(SHORT)
    if state in INPUT_STATES:
        _earlier(out)
        name = {"config inside": "my.toml"}.get(state, state.split(" at ")[-1])
        config = out / name
        config.write_text(SHORT)
    else:
        next(s[1] for s in STATES if s[0] == state)(out)
    return out, config


@pytest.mark.parametrize(("state", "command"), CASES)
def test_out_state(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], watchdog: None, state: str, command: str
) -> None:
    out, config = _prepare(tmp_path, state)
    around = snapshot(tmp_path)
    before = snapshot(out)
    inputs = {config: config.read_bytes()}
    try:
        code = main([*ARGS[command], "--config", str(config), "--out", str(out), "--quiet"])
    finally:
        if state == "read-only":
            out.chmod(0o755)
    _, err = capsys.readouterr()
    after = snapshot(out)
    assert code == _expected(state, command), (state, command, err)
    assert not [n for n in after if Path(n).name.startswith(".afpsim") and n not in before], after.keys()
    for path, data in inputs.items():
        assert path.read_bytes() == data, "an input changed"
    if code != 0:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("afpsim: error: --out "), err
        assert after == before, "a refused publish changed --out"
        assert snapshot(tmp_path) == around, "a refused publish changed the folder around --out"
        return
    assert err == "", err
    written = {n for n in WRITES[command] if (out / n).resolve() != config.resolve()}
    for name in written:
        assert (out / name).is_file() and not (out / name).is_symlink(), name
    ours = set(WRITES[command]) | set(AFPSIM_FILES) | {"future.csv", ".afpsim.lock"}  # the lock goes too
    for name, entry in before.items():  # all but afpsim's files of an earlier run stay as they were
        if name not in ours or entry[0] not in ("file", "link") or (out / name).resolve() == config.resolve():
            assert after.get(name) == entry, name
    if "link" in state or "-> " in state:
        precious = tmp_path / "precious.txt"
        assert not precious.exists() or precious.read_text() == "the user's"
    report = out / "report.json"
    if command == "plan" and report.resolve() != config.resolve():
        manifest = json.loads(report.read_text())["manifest"]
        assert sorted(manifest["files"]) == sorted(written)
        listed = set(manifest["files"]) | set(manifest.get("kept_inputs", []))
        files = {n for n in os.listdir(out) if (out / n).is_file() and not (out / n).is_symlink()}
        assert files & (set(WRITES["plan"]) | {"future.csv", "scene.xml"}) <= listed


def test_kept_inputs_lists_an_input_at_a_name_written_and_one_at_an_earlier_runs_name(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``afpsim plan --config out/scene.xml`` into ``out``: scene.xml, an earlier run's name, is kept and listed."""
    out = tmp_path / "out"
    _earlier(out)
    (out / "scene.xml").write_text(SHORT)
    assert main(["plan", "--config", str(out / "scene.xml"), "--out", str(out), "--quiet"]) == 0
    manifest = json.loads((out / "report.json").read_text())["manifest"]
    assert manifest["kept_inputs"] == ["scene.xml"] and (out / "scene.xml").read_text() == SHORT
    assert "scene.xml" not in manifest["removed"] and "mandrel.stl" in manifest["removed"]


def test_a_second_command_into_a_locked_out_is_refused_naming_the_holder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], watchdog: None
) -> None:
    _earlier(tmp_path / "out")
    holder = subprocess.Popen(
        [sys.executable, "-c", LOCK_HOLDER, str(tmp_path / "out")], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        before = snapshot(tmp_path / "out")
        start = time.monotonic()
        (tmp_path / "x").mkdir()
        code = main(["path", "--config", str(_prepare(tmp_path / "x", "empty")[1]), "--out", str(tmp_path / "out")])
        _, err = capsys.readouterr()
        assert code == 2 and time.monotonic() - start < 10
        line = err.strip()
        assert "\n" not in line and f"in use by another afpsim command (pid {holder.pid})" in line, err
        assert snapshot(tmp_path / "out") == before
    finally:
        holder.kill()
        holder.wait()
    # the kernel let go of the killed holder's lock: the next command runs
    assert main(["path", "--config", str(tmp_path / "x" / "c.toml"), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    assert not (tmp_path / "out" / ".afpsim.lock").exists()
