"""SIGINT and SIGTERM at every moment of a command: exit 130 / 143 with one line, ``--out`` as the line says.

In-process cases use ``afpsim path`` (its figure stubbed) and send the signal
from inside the command at a chosen moment: during the work, inside a
``__del__``, a ``weakref.finalize`` and a garbage-collector callback (where
Python swallows the exception the handler raises: the recorded signal must
still stop the command before it publishes), during the publish, and after
it. The pool cases run ``afpsim part --executor pool --workers 2`` and signal
the process group (a Ctrl-C) or the parent alone while the workers plan.
"""

from __future__ import annotations

import gc
import os
import signal
import subprocess
import sys
import time
import weakref
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from test_part_nc import TINY as TINY_PART  # its part.executor = "serial" gives way to --executor pool

from afpsim import files
from afpsim.app import commands
from afpsim.app.cli import main

SHORT = "[course]\nalpha_deg = 45.0\ns0_m = 0.6\nphi0_deg = -30.0\ntrim_end_m = 0.6216\n"


def _kill_self(signum: int) -> None:
    """Send ``signum`` to this process and let its handler run here (a few bytecodes later)."""
    os.kill(os.getpid(), signum)
    for _ in range(10_000):
        pass


class _Dies:
    def __init__(self, signum: int) -> None:
        self.signum = signum

    def __del__(self) -> None:
        _kill_self(self.signum)


def _in_del(signum: int) -> None:
    obj = _Dies(signum)
    del obj


def _in_finalizer(signum: int) -> None:
    class Thing:
        pass

    thing = Thing()
    weakref.finalize(thing, _kill_self, signum)
    del thing


def _in_gc_callback(signum: int) -> None:
    def callback(phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            gc.callbacks.remove(callback)
            _kill_self(signum)

    gc.callbacks.append(callback)
    gc.collect()


def _plain(signum: int) -> None:
    _kill_self(signum)


MOMENTS: dict[str, Callable[[int], None]] = {
    "during the work": _plain,
    "inside __del__": _in_del,
    "inside a weakref finalizer": _in_finalizer,
    "inside a gc callback": _in_gc_callback,
}


@pytest.fixture
def short(tmp_path: Path) -> Path:
    (tmp_path / "c.toml").write_text(SHORT)
    return tmp_path / "c.toml"


def _stub_figure(monkeypatch: pytest.MonkeyPatch, then: Callable[[], None] | None = None) -> None:
    def figure(*args: Any, **kwargs: Any) -> None:
        path = next(a for a in (*args, *kwargs.values()) if isinstance(a, Path))
        path.write_bytes(b"\x89PNG stub")
        if then is not None:
            then()

    monkeypatch.setattr(commands, "plot_course", figure)


def _one_line(err: str) -> str:
    """The one line afpsim wrote; a dependency's notice that the running Python is past its
    end of life (rerun-sdk says so on import under Python 3.10) is the interpreter's, not the signal's."""
    lines = [
        line
        for line in err.strip().splitlines()
        if not (line.startswith("afpsim: warning: Python ") and "end-of-life" in line)
    ]
    assert len(lines) == 1 and "Traceback" not in err and "Exception ignored" not in err, err
    return lines[0]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("moment", sorted(MOMENTS))
def test_a_signal_while_the_command_works_stops_it_and_changes_nothing(
    tmp_path: Path,
    short: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    moment: str,
    signum: int,
) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "desired_path.csv").write_text("earlier")
    _stub_figure(monkeypatch, lambda: MOMENTS[moment](signum))
    code = main(["path", "--config", str(short), "--out", str(out)])
    _, err = capsys.readouterr()
    assert code == 128 + signum, err
    name = signal.Signals(signum).name
    assert _one_line(err) == f"afpsim: interrupted by {name}; no output was changed"
    assert sorted(p.name for p in out.iterdir()) == ["desired_path.csv"]
    assert (out / "desired_path.csv").read_text() == "earlier"


def test_a_signal_during_the_publish_is_deferred_and_the_line_says_it_was_published(
    tmp_path: Path, short: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    out.mkdir()
    real_replace = os.replace

    def replace(src: Any, dst: Any) -> None:
        if Path(dst).parent == out:  # a rename into --out: the publish has begun
            os.kill(os.getpid(), signal.SIGTERM)
        real_replace(src, dst)

    _stub_figure(monkeypatch)
    monkeypatch.setattr(files.os, "replace", replace)
    code = main(["path", "--config", str(short), "--out", str(out)])
    _, err = capsys.readouterr()
    assert code == 143
    assert _one_line(err) == "afpsim: interrupted by SIGTERM; --out holds the finished output"
    assert sorted(p.name for p in out.iterdir()) == ["course.png", "desired_path.csv"]


@pytest.mark.parametrize("moment", ["during the work", "inside a gc callback"])
def test_a_signal_after_the_publish_says_out_holds_the_finished_output(
    tmp_path: Path, short: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], moment: str
) -> None:
    out = tmp_path / "out"
    real = commands.write_path_outputs

    def then_signal(*args: Any, **kwargs: Any) -> Any:
        summary = real(*args, **kwargs)
        MOMENTS[moment](signal.SIGINT)
        return summary

    _stub_figure(monkeypatch)
    monkeypatch.setattr(commands, "write_path_outputs", then_signal)
    code = main(["path", "--config", str(short), "--out", str(out), "--quiet"])
    _, err = capsys.readouterr()
    assert code == 130
    assert _one_line(err) == "afpsim: interrupted by SIGINT; --out holds the finished output"
    assert sorted(p.name for p in out.iterdir()) == ["course.png", "desired_path.csv"]


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(c) for c in text.split()]


def _workers(pid: int) -> list[int]:
    found = []
    for child in _children(pid):
        try:
            cmd = Path(f"/proc/{child}/cmdline").read_bytes()
        except OSError:
            continue
        if b"spawn_main" in cmd and b"resource_tracker" not in cmd:
            found.append(child)
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split()[2]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads the process tree from /proc")
@pytest.mark.parametrize(("signum", "group"), [(signal.SIGINT, True), (signal.SIGTERM, False)])
def test_a_signal_while_pool_workers_plan_ends_them_and_publishes_nothing(
    tmp_path: Path, signum: int, group: bool
) -> None:
    (tmp_path / "tiny.toml").write_text(TINY_PART)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "afpsim", "part", "--config", str(tmp_path / "tiny.toml"), "--executor", "pool",
         "--workers", "2", "--no-sim", "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 120.0
        workers: list[int] = []
        while time.monotonic() < deadline and proc.poll() is None and len(workers) < 2:
            workers = _workers(proc.pid)
            time.sleep(0.05)
        assert proc.poll() is None and len(workers) == 2, "the pool did not start"
        time.sleep(1.0)  # the workers import and plan
        if group:
            os.killpg(proc.pid, signum)  # a Ctrl-C: every process of the group gets it
        else:
            proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 128 + signum, err
    assert _one_line(err) == f"afpsim: interrupted by {signal.Signals(signum).name}; no output was changed"
    assert not out.exists() and not list(tmp_path.glob(".afpsim*"))
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.05)
    assert not any(_alive(w) for w in workers), "a worker outlived its parent"
