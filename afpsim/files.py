"""Atomic file output: every file is written to a temporary name and renamed.

A crash or Ctrl-C therefore never leaves a half-written file under its final
name. :class:`OutputDir` groups the files of one command: they are staged in a
hidden temporary folder inside the target and renamed into place only when the
whole command succeeded, so a failed run adds nothing to the output folder.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from afpsim.contracts import REPORT_FILE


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
        if tmp.exists():
            tmp.unlink()


def write_text(path: str | Path, text: str) -> None:
    """Write a text file atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def jsonable(value: Any) -> Any:
    """``value`` as JSON data: dataclasses as objects (field order), numpy scalars and arrays
    as numbers and lists, tuples as lists, non-finite floats as null.

    The one place afpsim turns its typed results into JSON.
    """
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
    data = np.asarray(columns, dtype=float)
    if data.ndim != 2 or data.shape[1] != len(header):
        raise ValueError(f"CSV {path}: data shape {data.shape} does not match {len(header)} columns")
    with atomic_path(path) as tmp:
        np.savetxt(tmp, data, delimiter=",", header=",".join(header), comments="", fmt="%.12g")


class OutputDir:
    """Stage a command's output files and publish them together.

    Use as a context manager; ``path(name)`` gives where to write a file. On a
    clean exit every staged file is renamed into the target folder; on an
    exception (including KeyboardInterrupt) the staging folder is removed and
    the target folder is left as it was.
    """

    def __init__(self, target: str | Path) -> None:
        self.target = Path(target)
        self._stage: Path | None = None

    def __enter__(self) -> OutputDir:
        self.target.mkdir(parents=True, exist_ok=True)
        self._stage = Path(tempfile.mkdtemp(prefix=".afpsim-", dir=self.target))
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
            if exc_type is None:
                with _sigint_deferred():
                    # report.json goes last: where it is present, so is every file it describes
                    for item in sorted(stage.iterdir(), key=lambda p: (p.name == REPORT_FILE, p.name)):
                        os.replace(item, self.target / item.name)
        finally:
            shutil.rmtree(stage, ignore_errors=True)


@contextmanager
def _sigint_deferred() -> Iterator[None]:
    """Hold Ctrl-C back while the renames run, so a set of outputs is published whole.

    Only the main thread can block signals; elsewhere this does nothing.
    """
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
