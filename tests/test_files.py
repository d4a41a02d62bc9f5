"""afpsim.files: one commit point per output folder, stale files, manifest, inputs, signals."""

from __future__ import annotations

import json
import os
import signal
import tempfile
from pathlib import Path

import pytest

from afpsim import files
from afpsim.errors import InputPathError, OutputPathError
from afpsim.files import (
    Interrupted,
    OutputDir,
    install_signal_handlers,
    read_text_file,
    restore_signal_handlers,
    signals_deferred,
    write_json,
    write_text,
)


def test_a_new_folder_appears_only_when_published(tmp_path: Path) -> None:
    target = tmp_path / "a" / "b" / "out"
    with OutputDir(target) as out:
        write_text(out.path("desired_path.csv"), "s\n")
        assert not target.exists() and not (tmp_path / "a").exists()
    assert sorted(p.name for p in target.iterdir()) == ["desired_path.csv"]
    assert not list(tmp_path.glob(".afpsim-*"))
    assert oct(target.stat().st_mode & 0o777) == oct(0o777 & ~_umask())


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_a_failure_leaves_the_folder_as_it_was(tmp_path: Path) -> None:
    target = tmp_path / "out"
    with pytest.raises(RuntimeError), OutputDir(target) as out:
        write_text(out.path("scene.xml"), "<mujoco/>")
        raise RuntimeError("stage failed")
    assert list(tmp_path.iterdir()) == []
    target.mkdir()
    (target / "scene.xml").write_text("old")
    with pytest.raises(RuntimeError), OutputDir(target) as out:
        write_text(out.path("scene.xml"), "<mujoco/>")
        raise RuntimeError("stage failed")
    assert [p.name for p in target.iterdir()] == ["scene.xml"] and (target / "scene.xml").read_text() == "old"


def test_publish_removes_earlier_afpsim_files_and_writes_a_manifest(tmp_path: Path) -> None:
    target = tmp_path / "out"
    target.mkdir()
    for name in ("scene.xml", "recording.rrd", "simulated_path.csv", "report.json"):
        (target / name).write_text("earlier")
    (target / "future_output.csv").write_text("listed by the earlier manifest")
    (target / "report.json").write_text(json.dumps({"manifest": {"files": ["future_output.csv", "report.json"]}}))
    (target / "notes.txt").write_text("mine")
    (target / "sub").mkdir()
    with OutputDir(target) as out:
        write_text(out.path("desired_path.csv"), "s\n")
        write_json(out.path("report.json"), {"plan": {}})
    assert sorted(p.name for p in target.iterdir()) == ["desired_path.csv", "notes.txt", "report.json", "sub"]
    manifest = json.loads((target / "report.json").read_text())["manifest"]
    assert manifest == {
        "files": ["desired_path.csv", "report.json"],
        "removed": ["future_output.csv", "recording.rrd", "scene.xml", "simulated_path.csv"],
    }


def test_an_input_is_never_removed_or_replaced(tmp_path: Path) -> None:
    target = tmp_path / "out"
    target.mkdir()
    (target / "joint_trajectory.csv").write_text("the user's plan")
    (target / "scene.xml").write_text("read as input")
    read_text_file(target / "joint_trajectory.csv", "plan file", 1000)
    read_text_file(target / "scene.xml", "plan file", 1000)
    with OutputDir(target) as out:
        write_text(out.path("joint_trajectory.csv"), "ours")
        write_json(out.path("report.json"), {})
    assert (target / "joint_trajectory.csv").read_text() == "the user's plan"
    assert (target / "scene.xml").read_text() == "read as input"
    manifest = json.loads((target / "report.json").read_text())["manifest"]
    # kept: the input at a name the command writes, and the one at an earlier run's name it would remove
    assert manifest["kept_inputs"] == ["joint_trajectory.csv", "scene.xml"] and manifest["files"] == ["report.json"]
    assert manifest["removed"] == []


@pytest.mark.parametrize("case", ["file", "under a file", "cannot write"])
def test_unusable_output_folders_raise_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, case: str) -> None:
    (tmp_path / "afile").write_text("x")
    target = tmp_path / "afile" if case == "file" else tmp_path / "afile" / "o"
    if case == "cannot write":
        target = tmp_path / "o"

        def denied(*args: object, **kwargs: object) -> str:
            raise PermissionError(13, "Permission denied")

        monkeypatch.setattr(tempfile, "mkdtemp", denied)
    with pytest.raises(OutputPathError) as info:
        OutputDir(target).__enter__()
    assert str(target) in str(info.value) and "\n" not in str(info.value)
    assert info.value.path == str(target)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


@pytest.mark.parametrize(
    ("content", "reason"),
    [(b"\xff", "not UTF-8"), (None, "folder"), (b"x" * 11, "at most 10 bytes"), (b"", "No such file")],
)
def test_read_text_file_refuses_with_path_and_reason(tmp_path: Path, content: bytes | None, reason: str) -> None:
    path = tmp_path / "input"
    if content is None:
        path.mkdir()
    elif content:
        path.write_bytes(content)
    with pytest.raises(InputPathError) as info:
        read_text_file(path, "--config", 10)
    assert info.value.path == str(path) and reason in info.value.reason
    assert str(info.value).startswith(f"--config {path}: cannot read (")


def test_a_signal_during_the_publish_is_deferred_until_it_is_done(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "out"
    target.mkdir()
    (target / "report.json").write_text("{}")
    real_replace = os.replace
    calls: list[str] = []
    armed: list[bool] = []

    def replace_then_signal(src: str | Path, dst: str | Path) -> None:
        if armed and not calls:
            os.kill(os.getpid(), signal.SIGTERM)  # the first rename of the publish
        if armed:
            calls.append(Path(dst).name)
        real_replace(src, dst)

    monkeypatch.setattr(files.os, "replace", replace_then_signal)
    previous = install_signal_handlers()
    try:
        with pytest.raises(Interrupted) as info, OutputDir(target) as out:
            for name in ("desired_path.csv", "joint_trajectory.csv"):
                write_text(out.path(name), name)
            write_json(out.path("report.json"), {"new": True})
            armed.append(True)
    finally:
        restore_signal_handlers(previous)
    assert info.value.signum == signal.SIGTERM and info.value.exit_code == 143 and info.value.published
    # the manifest is added to the staged report, then the files go in, report.json last
    assert calls == ["report.json", "desired_path.csv", "joint_trajectory.csv", "report.json"]
    assert json.loads((target / "report.json").read_text())["new"] is True
    assert not list(target.glob(".afpsim-*"))


def test_signals_deferred_delivers_the_first_signal_at_the_end() -> None:
    previous = install_signal_handlers()
    reached = False
    try:
        with pytest.raises(Interrupted) as info:
            with signals_deferred():
                os.kill(os.getpid(), signal.SIGINT)
                reached = True
    finally:
        restore_signal_handlers(previous)
    assert reached and info.value.exit_code == 130 and not info.value.published
