"""Files in and out: atomic writes, one published output folder per command, inputs read safely, signals.

Every file is written to a temporary name and renamed, so a crash never leaves
a half-written file under its final name. :class:`OutputDir` stages the files
of one command in a hidden folder and publishes them together with one commit
point; a failure, Ctrl-C or SIGTERM before it leaves ``--out`` as it was (no
staging folder, no new empty folder). A folder holds one run: files from an
earlier afpsim run that this command does not write are removed when it
publishes (never a file this process read as input, never a name that is not
afpsim's). Signals that arrive while a folder is staged, published or cleaned
up are deferred until that is done (:func:`signals_deferred`).

This module imports only the standard library at load time: the command line
imports it to install its signal handlers before any heavy import.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import signal
import stat
import tempfile
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from afpsim.contracts import AFPSIM_FILES, REPORT_FILE
from afpsim.errors import InputPathError, OutputPathError

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

STAGE_PREFIX = ".afpsim-"
"""Prefix of the hidden staging folder of an :class:`OutputDir`."""

_SIGNALS = tuple(s for s in (getattr(signal, "SIGINT", None), getattr(signal, "SIGTERM", None)) if s is not None)
_INPUTS: set[Path] = set()
"""Every file this process read through :func:`read_text_file`; never deleted or replaced by a publish."""


# ------------------------------------------------------------------ signals
class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived; raised by the command line's handler (:func:`install_signal_handlers`).

    Attributes:
        signum: The signal number.
        published: The signal was deferred through a publish that completed,
            so ``--out`` holds the finished command's files.
    """

    def __init__(self, signum: int, published: bool = False) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.published = published

    @property
    def exit_code(self) -> int:
        """128 + the signal number: 130 for SIGINT, 143 for SIGTERM."""
        return 128 + self.signum


def _raise_interrupted(signum: int, _frame: object) -> None:
    raise Interrupted(signum)


def install_signal_handlers() -> dict[int, Any]:
    """Make SIGINT and SIGTERM raise :class:`Interrupted`; returns the previous handlers.

    Only the main thread can install handlers; elsewhere this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {s: signal.signal(s, _raise_interrupted) for s in _SIGNALS}


def restore_signal_handlers(previous: dict[int, Any]) -> None:
    """Put back handlers returned by :func:`install_signal_handlers`."""
    for s, handler in previous.items():
        signal.signal(s, handler)


@contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back for the block; deliver the first one that came when it ends.

    The signal is delivered to whatever handler was in place before (the
    command line's raises :class:`Interrupted`, Python's default raises
    KeyboardInterrupt or ends the process), so a block that must not be cut
    (a publish, a cleanup, a third-party import that swallows exceptions)
    runs whole. Nested blocks defer to the outermost. Off the main thread
    this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    previous = {s: signal.signal(s, lambda signum, _frame: pending.append(signum)) for s in _SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if pending:
            signal.raise_signal(pending[0])


# ------------------------------------------------------------------- inputs
def read_text_file(path: str | Path, what: str, max_bytes: int) -> str:
    """Read a UTF-8 text input file; remember it as an input so no publish deletes it.

    Args:
        path: The file.
        what: How the message names it (``--config``, ``machine file``, ``plan file``).
        max_bytes: Largest size accepted, so a device or a huge file cannot exhaust memory.

    Raises:
        InputPathError: one line with the path and the reason (an OS error, a
            folder or device, larger than ``max_bytes``, not UTF-8).
    """
    p = Path(path)
    try:
        info = p.stat()
        if stat.S_ISDIR(info.st_mode):
            raise InputPathError(what, str(p), "it is a folder, not a file")
        if not stat.S_ISREG(info.st_mode):
            raise InputPathError(what, str(p), "not a regular file")
        if info.st_size > max_bytes:
            raise InputPathError(what, str(p), f"{info.st_size} bytes; allowed: at most {max_bytes} bytes")
        data = p.read_bytes()
    except OSError as exc:
        raise InputPathError(what, str(p), exc.strerror or type(exc).__name__) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputPathError(what, str(p), f"not UTF-8 text, byte {exc.start}") from None
    _INPUTS.add(p.resolve())
    return text


def _is_input(path: Path) -> bool:
    try:
        return path.resolve() in _INPUTS
    except OSError:
        return False


# ------------------------------------------------------------ atomic writes
@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success."""
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".part", dir=final.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    # mkstemp creates 0600; published files get the usual umask-based mode
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        yield tmp
        os.replace(tmp, final)
    finally:
        with signals_deferred():
            tmp.unlink(missing_ok=True)


def write_text(path: str | Path, text: str) -> None:
    """Write a text file atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def jsonable(value: Any) -> Any:
    """``value`` as JSON data: dataclasses as objects (field order), numpy scalars and arrays
    as numbers and lists, tuples as lists, non-finite floats as null.

    The one place afpsim turns its typed results into JSON.
    """
    import numpy as np  # here, not at the top: the command line imports this module before any heavy import

    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path: str | Path, data: Any) -> None:
    """Write JSON atomically (indented, keys in insertion order); dataclasses through :func:`jsonable`."""
    write_text(path, json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n")


def write_csv(path: str | Path, header: Sequence[str], columns: ArrayLike) -> None:
    """Write a numeric CSV with a header line atomically.

    Args:
        path: Target file.
        header: Column names.
        columns: Array of shape ``(n_rows, len(header))``.
    """
    import numpy as np  # here, not at the top: the command line imports this module before any heavy import

    data = np.asarray(columns, dtype=float)
    if data.ndim != 2 or data.shape[1] != len(header):
        raise ValueError(f"CSV {path}: data shape {data.shape} does not match {len(header)} columns")
    with atomic_path(path) as tmp:
        np.savetxt(tmp, data, delimiter=",", header=",".join(header), comments="", fmt="%.12g")


# ----------------------------------------------------------- output folders
def _nearest_existing(path: Path) -> Path:
    """``path`` or its nearest ancestor that exists (as a file or a folder)."""
    probe = path
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    return probe


def _make_stage(target: Path) -> tuple[Path, bool]:
    """Create the staging folder for ``target``; returns it and whether ``target`` is new.

    An existing target is staged inside (the renames stay in one folder); a
    new one beside its nearest existing ancestor, so nothing appears at the
    target until the publish renames the whole stage there.
    """
    if target.exists() and not target.is_dir():
        raise OutputPathError(str(target), "exists and is not a folder; allowed: a folder or a new path")
    fresh = not target.exists()
    home = target if not fresh else _nearest_existing(target.parent)
    if not home.is_dir():
        raise OutputPathError(str(target), f"{home} is a file, not a folder; allowed: a path under a folder")
    try:
        return Path(tempfile.mkdtemp(prefix=STAGE_PREFIX, dir=home)), fresh
    except OSError as exc:
        raise OutputPathError(str(target), f"cannot write in {home} ({exc.strerror or type(exc).__name__})") from None


def _earlier_manifest(target: Path) -> set[str]:
    """File names the report.json of an earlier run in ``target`` lists (empty if none or unreadable)."""
    try:
        files = json.loads((target / REPORT_FILE).read_text(encoding="utf-8")).get("manifest", {}).get("files", [])
        return {str(n) for n in files if isinstance(n, str) and Path(n).name == n}
    except (OSError, ValueError, AttributeError):
        return set()


class OutputDir:
    """Stage a command's output files and publish them together with one commit point.

    Use as a context manager; ``path(name)`` gives where to write a file. On a
    clean exit the staged files are published:

    - a new target: the staging folder is renamed to it (the commit point);
    - an existing folder: its old ``report.json`` is removed, the new files
      are renamed in, files of an earlier afpsim run that this command does
      not write are removed (afpsim's own names, :data:`AFPSIM_FILES`, or
      those the old report's manifest lists), and the new ``report.json`` is
      renamed in last (the commit point): where a ``report.json`` is present,
      its manifest lists exactly the files of its run.

    A file this process read as input (:func:`read_text_file`) is never
    removed or replaced. A staged ``report.json`` gets a ``manifest``:
    ``files`` (what the command wrote), ``removed`` (earlier files it removed)
    and ``kept_inputs`` (inputs it left in place of a file it would write).
    On an exception (including :class:`Interrupted`) the staging folder is
    removed and the target is left as it was. Signals are deferred while the
    stage is made, published and cleaned up.
    """

    def __init__(self, target: str | Path) -> None:
        self.target = Path(target)
        self._stage: Path | None = None
        self._fresh = False

    def __enter__(self) -> OutputDir:
        with signals_deferred():
            self._stage, self._fresh = _make_stage(self.target)
        return self

    def path(self, name: str) -> Path:
        """Where to write output file ``name`` while the command runs."""
        if self._stage is None:
            raise RuntimeError("OutputDir used outside its with-block")
        return self._stage / name

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        stage = self._stage
        self._stage = None
        if stage is None:
            return
        try:
            with signals_deferred():
                try:
                    if exc_type is None:
                        self._publish(stage)
                finally:
                    shutil.rmtree(stage, ignore_errors=True)
        except Interrupted as interrupt:
            interrupt.published = exc_type is None
            raise

    def _plan(self, stage: Path) -> tuple[list[str], list[str], list[str]]:
        """(names to publish, earlier files to remove, inputs kept in place of a staged file)."""
        staged = sorted(p.name for p in stage.iterdir())
        if self._fresh:
            return staged, [], []
        kept = [n for n in staged if _is_input(self.target / n)]
        ours = set(AFPSIM_FILES) | _earlier_manifest(self.target)
        stale = [
            n
            for n in sorted(ours - set(staged))
            if (self.target / n).is_file() and not (self.target / n).is_symlink() and not _is_input(self.target / n)
        ]
        return [n for n in staged if n not in kept], stale, kept

    def _publish(self, stage: Path) -> None:
        names, stale, kept = self._plan(stage)
        report = stage / REPORT_FILE
        if report.is_file():
            data = json.loads(report.read_text(encoding="utf-8"))
            if isinstance(data, dict):
                data["manifest"] = {"files": sorted(n for n in names if n != REPORT_FILE), "removed": stale}
                data["manifest"]["files"].append(REPORT_FILE)
                if kept:
                    data["manifest"]["kept_inputs"] = kept
                write_json(report, data)
        for name in kept:
            (stage / name).unlink()
        try:
            if self._fresh:
                # mkdtemp makes the stage 0700; the published folder gets the usual umask-based mode
                umask = os.umask(0)
                os.umask(umask)
                os.chmod(stage, 0o777 & ~umask)
                self.target.parent.mkdir(parents=True, exist_ok=True)
                os.rename(stage, self.target)
                return
            old_report = self.target / REPORT_FILE
            if REPORT_FILE in names and old_report.is_file() and not _is_input(old_report):
                old_report.unlink()
            for name in names:
                if name != REPORT_FILE:
                    os.replace(stage / name, self.target / name)
            for name in stale:
                (self.target / name).unlink(missing_ok=True)
            if REPORT_FILE in names:
                os.replace(stage / REPORT_FILE, self.target / REPORT_FILE)
        except OSError as exc:
            raise OutputPathError(str(self.target), f"cannot publish ({exc.strerror or type(exc).__name__})") from None
