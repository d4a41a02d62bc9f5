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


@pytest.mark.parametrize("kind", ["fifo", "link to a fifo", "link to /dev/zero", "link to a folder"])
def test_read_text_file_refuses_special_files_without_opening_them(tmp_path: Path, kind: str) -> None:
    path = tmp_path / "input"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "link to a fifo":
        os.mkfifo(tmp_path / "f")
        os.symlink(tmp_path / "f", path)
    else:
        os.symlink("/dev/zero" if "zero" in kind else tmp_path, path)
    with pytest.raises(InputPathError) as info:  # a FIFO opened for reading would block here
        read_text_file(path, "plan file", 1000)
    expected = {"fifo": "a FIFO", "link to a fifo": "a FIFO", "link to /dev/zero": "a device"}.get(kind, "folder")
    assert expected in info.value.reason and "\n" not in str(info.value)
    assert not files._is_input(path)


def test_a_file_that_grows_past_the_limit_while_read_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "input"
    path.write_bytes(b"x" * 10)
    real_stat = os.stat

    def shrunk(p: object, *args: object, **kwargs: object) -> os.stat_result:  # stat saw it small
        st = real_stat(p, *args, **kwargs)  # type: ignore[arg-type]
        return os.stat_result((st.st_mode, *st[1:6], 5, *st[7:]))

    monkeypatch.setattr(files.os, "stat", shrunk)
    with pytest.raises(InputPathError, match="more than 8 bytes"):
        read_text_file(path, "plan file", 8)


def test_a_folder_input_protects_everything_under_it_from_removal(tmp_path: Path) -> None:
    """``post --part DIR --out DIR``: the part's files stay, the command's own names are replaced."""
    part = tmp_path / "part"
    part.mkdir()
    for name in ("part_program.csv", "events.csv", "scene.xml", "recording.rrd"):
        (part / name).write_text("the part's")
    (part / "part.nc").write_text("an earlier post")
    (part / "report.json").write_text(json.dumps({"manifest": {"files": ["part_program.csv", "events.csv"]}}))
    files.register_input(part)
    with OutputDir(part) as out:
        write_text(out.path("part.nc"), "new")
        write_text(out.path("post.json"), "{}")
    assert (part / "part.nc").read_text() == "new" and (part / "post.json").read_text() == "{}"
    for name in ("part_program.csv", "events.csv", "scene.xml", "recording.rrd"):
        assert (part / name).read_text() == "the part's"
    assert json.loads((part / "report.json").read_text())["manifest"]["files"] == ["part_program.csv", "events.csv"]


def test_a_publish_that_fails_part_way_puts_everything_back(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "out"
    target.mkdir()
    for name in ("desired_path.csv", "joint_trajectory.csv", "scene.xml"):
        (target / name).write_text(f"old {name}")
    (target / "report.json").write_text(json.dumps({"manifest": {"files": ["report.json"]}}))
    before = {p.name: p.read_bytes() for p in target.iterdir()}
    real_replace = os.replace

    failed: list[bool] = []

    def fail_second(src: str | Path, dst: str | Path) -> None:  # the second rename into --out fails, once
        if Path(dst).parent == target and Path(dst).name == "joint_trajectory.csv" and not failed:
            failed.append(True)
            raise OSError(5, "Input/output error")
        real_replace(src, dst)

    monkeypatch.setattr(files.os, "replace", fail_second)
    with pytest.raises(OutputPathError, match=r"cannot publish \(Input/output error\); --out is as it was"):
        with OutputDir(target) as out:
            for name in ("desired_path.csv", "joint_trajectory.csv"):
                write_text(out.path(name), "new")
            write_json(out.path("report.json"), {"new": True})
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in target.iterdir()} == before


def test_the_lock_is_reentrant_in_a_process_and_leaves_nothing(tmp_path: Path) -> None:
    target = tmp_path / "new" / "out"
    with files.output_lock(target):
        assert [p.name for p in tmp_path.iterdir()] == [".afpsim.lock.new%out"]
        assert (tmp_path / ".afpsim.lock.new%out").read_text() == f"{os.getpid()}\n"
        with OutputDir(target) as out:  # the same process: not refused
            write_text(out.path("a.csv"), "x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new"]
    assert [p.name for p in target.iterdir()] == ["a.csv"]
    with files.output_lock(target):
        assert sorted(p.name for p in target.iterdir()) == [".afpsim.lock", "a.csv"]
    assert [p.name for p in target.iterdir()] == ["a.csv"]


def test_a_symlink_at_the_lock_file_is_refused(tmp_path: Path) -> None:
    target = tmp_path / "out"
    target.mkdir()
    os.symlink(tmp_path / "elsewhere", target / ".afpsim.lock")
    with pytest.raises(OutputPathError, match="it is a symlink"):
        with files.output_lock(target):
            pass
    assert not (tmp_path / "elsewhere").exists()


def test_an_earlier_report_too_large_or_special_is_not_read(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "out"
    target.mkdir()
    (target / "future.csv").write_text("listed")
    (target / "report.json").write_text(json.dumps({"manifest": {"files": ["future.csv"]}}))
    assert files._earlier_manifest(target) == {"future.csv"}
    monkeypatch.setattr(files, "MAX_MANIFEST_BYTES", 10)
    assert files._earlier_manifest(target) == set()
    (target / "report.json").unlink()
    os.mkfifo(target / "report.json")
    assert files._earlier_manifest(target) == set()  # returns: a FIFO is never opened
