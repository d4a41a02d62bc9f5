"""Files in and out: atomic writes, one published output folder per command, inputs read safely, signals.

Every file is written to a temporary name and renamed, so a crash never leaves
a half-written file under its final name. :class:`OutputDir` stages the files
of one command in a hidden folder and publishes them together with one commit
point; a failure, Ctrl-C or SIGTERM before it leaves ``--out`` as it was (no
staging folder, no new empty folder). A folder holds one run: files from an
earlier afpsim run that this command does not write are removed when it
publishes (never a file this process read as input, nothing under a folder it
read, never a name that is not afpsim's). Every destination is checked before
the first change, so a publish that cannot complete leaves ``--out`` as it was.
One command at a time writes into an ``--out`` (:func:`output_lock`). Signals
that arrive while a folder is staged, published or cleaned up are deferred
until that is done (:func:`signals_deferred`); a signal is also recorded, so one
that lands where Python swallows exceptions (a ``__del__``, a weakref or
garbage-collector callback) still stops the command at its next safe point
(:func:`check_interrupted`, and always before a publish).

This module imports only the standard library at load time: the command line
imports it to install its signal handlers before any heavy import.
"""

from __future__ import annotations

import dataclasses
import errno
import hashlib
import json
import math
import os
import shutil
import signal
import stat
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import ExitStack, contextmanager, suppress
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
"""Every file this process read (:func:`read_text_file`, :func:`register_input`); never removed or replaced."""
_INPUT_DIRS: set[Path] = set()
"""Every folder this process read (:func:`register_input`); nothing under one is removed by a publish."""
_RECEIVED: list[int] = []
"""Signals the command line's handler received since :func:`install_signal_handlers`."""
_PUBLISHED: list[Path] = []
"""Output folders this process published since :func:`install_signal_handlers`."""
_PREVIOUS_UNRAISABLE: list[Any] = []
MAX_MANIFEST_BYTES = 64 * 2**20
"""Largest earlier ``report.json`` a publish reads for its manifest; a larger one lists no files."""
LOCK_FILE = ".afpsim.lock"
"""The lock file inside an existing ``--out`` (:func:`output_lock`)."""
LOCK_PREFIX = ".afpsim.lock."
"""Prefix of the lock file beside a new ``--out``, in its nearest existing ancestor (not :data:`STAGE_PREFIX`:
what looks for a staging folder must not find a lock file)."""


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
    _RECEIVED.append(signum)
    raise Interrupted(signum)


def _unraisable(hook_args: Any) -> None:
    """``sys.unraisablehook`` while the handlers are in: an :class:`Interrupted` that Python swallowed
    (raised inside a ``__del__`` or a garbage-collector callback) prints nothing; the signal is recorded
    and :func:`check_interrupted` raises it again at the next safe point."""
    if isinstance(hook_args.exc_value, Interrupted):
        return
    (_PREVIOUS_UNRAISABLE[-1] if _PREVIOUS_UNRAISABLE else sys.__unraisablehook__)(hook_args)


def install_signal_handlers() -> dict[int, Any]:
    """Make SIGINT and SIGTERM record the signal and raise :class:`Interrupted`; returns the previous handlers.

    Also forgets the signals and publishes of an earlier command of this
    process. Only the main thread can install handlers; elsewhere this does
    nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        return {}
    _RECEIVED.clear()
    _PUBLISHED.clear()
    _PREVIOUS_UNRAISABLE.append(sys.unraisablehook)
    sys.unraisablehook = _unraisable
    return {s: signal.signal(s, _raise_interrupted) for s in _SIGNALS}


def restore_signal_handlers(previous: dict[int, Any]) -> None:
    """Put back handlers returned by :func:`install_signal_handlers`; forget the signals received."""
    for s, handler in previous.items():
        signal.signal(s, handler)
    if previous:
        _RECEIVED.clear()
        _PUBLISHED.clear()
        if _PREVIOUS_UNRAISABLE:
            sys.unraisablehook = _PREVIOUS_UNRAISABLE.pop()


def received_signal() -> int | None:
    """The first signal the command line's handler received since it was installed, or None."""
    return _RECEIVED[0] if _RECEIVED else None


def check_interrupted() -> None:
    """A safe point: raise :class:`Interrupted` if a signal came, also one whose exception Python swallowed.

    Raises:
        Interrupted: a signal was received since :func:`install_signal_handlers`.
    """
    if _RECEIVED:
        raise Interrupted(_RECEIVED[0], published=bool(_PUBLISHED))


def published_outputs() -> list[Path]:
    """The output folders this process published since :func:`install_signal_handlers`."""
    return list(_PUBLISHED)


def worker_ignores_signals() -> None:
    """Initializer of a worker process: SIGINT and SIGTERM are the parent's, which ends its workers.

    A Ctrl-C reaches the whole process group; a worker that died of it would
    break the pool before the parent's handler ran.
    """
    for s in _SIGNALS:
        signal.signal(s, signal.SIG_IGN)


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
def _kind(mode: int) -> str:
    """What a file of this mode is, in words (``a FIFO``, ``a device``)."""
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _read_regular(path: Path, max_bytes: int) -> tuple[bytes | None, str]:
    """The bytes of a regular file of at most ``max_bytes``, or None and the reason.

    Never blocks or reads without bound: the path is stat'ed (through
    symlinks) before it is opened, opened non-blocking, checked again on the
    open file and read to at most ``max_bytes + 1`` bytes. OSError passes through.
    """
    info = os.stat(path)
    if stat.S_ISDIR(info.st_mode):
        return None, "it is a folder, not a file"
    if not stat.S_ISREG(info.st_mode):
        return None, f"{_kind(info.st_mode)}, not a file"
    if info.st_size > max_bytes:
        return None, f"{info.st_size} bytes; allowed: at most {max_bytes} bytes"
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return None, "not a regular file"
        chunks, size = [], 0
        while size <= max_bytes:
            chunk = os.read(fd, min(1 << 20, max_bytes + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    finally:
        os.close(fd)
    if size > max_bytes:
        return None, f"more than {max_bytes} bytes; allowed: at most {max_bytes} bytes"
    return b"".join(chunks), ""


def read_text_file(path: str | Path, what: str, max_bytes: int) -> str:
    """Read a UTF-8 text input file; remember it as an input so no publish removes or replaces it.

    A FIFO, device or socket (also behind a symlink) is refused without being
    opened for reading, so it can neither block nor stream without end.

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
        data, reason = _read_regular(p, max_bytes)
    except OSError as exc:
        raise InputPathError(what, str(p), exc.strerror or type(exc).__name__) from None
    if data is None:
        raise InputPathError(what, str(p), reason)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputPathError(what, str(p), f"not UTF-8 text, byte {exc.start}") from None
    register_input(p)
    return text


def register_input(path: str | Path) -> None:
    """Remember ``path`` as an input of this process: no publish removes or replaces it.

    A file is never removed or replaced; a folder (``afpsim post --part DIR``)
    protects everything under it from removal (a publish into it replaces only
    the names the command writes, and never a file registered on its own).
    A path that does not exist is ignored (its reader reports it).
    """
    try:
        p = Path(path).resolve()
        is_dir = p.is_dir()
    except OSError:
        return
    (_INPUT_DIRS if is_dir else _INPUTS).add(p)


def _is_input(path: Path) -> bool:
    """Whether ``path`` is a file this process read (never removed or replaced)."""
    try:
        return path.resolve() in _INPUTS
    except OSError:
        return False


def _under_input_dir(path: Path) -> bool:
    """Whether ``path`` lies in a folder this process read (never removed)."""
    try:
        resolved = path.parent.resolve() / path.name
    except OSError:
        return False
    return any(d == resolved or d in resolved.parents for d in _INPUT_DIRS)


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


def _check_target(target: Path) -> tuple[bool, Path]:
    """Whether ``target`` is new, and the folder its stage goes in; :class:`OutputPathError` if it cannot be one."""
    if target.exists() and not target.is_dir():
        raise OutputPathError(str(target), "exists and is not a folder; allowed: a folder or a new path")
    fresh = not target.exists()
    home = target if not fresh else _nearest_existing(target.parent)
    if not home.is_dir():
        raise OutputPathError(str(target), f"{home} is a file, not a folder; allowed: a path under a folder")
    return fresh, home


def check_output_dir(target: str | Path) -> None:
    """Refuse at once an ``--out`` no publish could use, before any work.

    A file, a path under a file, or a FIFO, device or socket at one of
    afpsim's names in it; what only the publish can know (a folder at the
    name of a file the command writes) is checked there.

    Raises:
        OutputPathError: one line naming ``--out`` and the reason.
    """
    t = Path(target)
    fresh, _home = _check_target(t)
    if not fresh:
        _check_destinations(t, [], set(AFPSIM_FILES) | _earlier_manifest(t))


def _make_stage(target: Path) -> tuple[Path, bool]:
    """Create the staging folder for ``target``; returns it and whether ``target`` is new.

    An existing target is staged inside (the renames stay in one folder); a
    new one beside its nearest existing ancestor, so nothing appears at the
    target until the publish renames the whole stage there.
    """
    fresh, home = _check_target(target)
    try:
        return Path(tempfile.mkdtemp(prefix=STAGE_PREFIX, dir=home)), fresh
    except OSError as exc:
        raise OutputPathError(str(target), f"cannot write in {home} ({exc.strerror or type(exc).__name__})") from None


def _earlier_manifest(target: Path) -> set[str]:
    """File names the report.json of an earlier run in ``target`` lists (empty if none or unreadable).

    Read only when it is a regular file of at most :data:`MAX_MANIFEST_BYTES`
    (a FIFO or a link to a device is refused by the publish's checks instead).
    """
    try:
        data, _reason = _read_regular(target / REPORT_FILE, MAX_MANIFEST_BYTES)
        if data is None:
            return set()
        files = json.loads(data.decode("utf-8")).get("manifest", {}).get("files", [])
        return {str(n) for n in files if isinstance(n, str) and Path(n).name == n and not n.startswith(".")}
    except (OSError, ValueError, AttributeError, TypeError):
        return set()


# ----------------------------------------------------------------- locking
@dataclasses.dataclass
class _Lock:
    fd: int
    path: Path


_HELD: dict[str, _Lock | None] = {}
"""The output folders whose lock this process holds, by real path (:func:`output_lock`)."""


def _lock_path(real: Path) -> Path | None:
    """The lock file of the output folder ``real`` (a real path): inside it when it is a folder,
    else beside it in its nearest existing ancestor (None when that is not a folder)."""
    if real.is_dir():
        return real / LOCK_FILE
    home = _nearest_existing(real.parent)
    if not home.is_dir():
        return None
    name = os.path.relpath(real, home).replace(os.sep, "%")
    if len(name) > 160:
        name = hashlib.sha256(name.encode()).hexdigest()[:32]
    return home / (LOCK_PREFIX + name)


_HOLDER_WAIT_S = 1.0
"""How long a refused command waits for the lock holder's pid to appear in the lock file."""


def _holder(fd: int) -> str:
    """The pid the holder of a lock file wrote into it, as the message names it.

    The holder writes its pid just after it takes the lock, so an empty file is
    read again for up to :data:`_HOLDER_WAIT_S` before the pid is called unknown.
    """
    deadline = time.monotonic() + _HOLDER_WAIT_S
    while True:
        try:
            text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
        except OSError:
            text = ""
        if text.isdigit():
            return f"pid {text}"
        if time.monotonic() >= deadline:
            return "pid unknown"
        time.sleep(0.01)


def _acquire(target: Path) -> _Lock | None:
    """Take the lock of ``target`` without waiting; None where there is no folder to hold one.

    Raises:
        OutputPathError: another process holds it (naming its pid), or it cannot be made.
    """
    try:
        import fcntl
    except ImportError:  # no flock on this platform: no lock
        return None
    real = Path(os.path.realpath(target))
    for _attempt in range(16):
        lock = _lock_path(real)
        if lock is None:
            return None
        flags = os.O_RDWR | os.O_CREAT | os.O_NONBLOCK | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
        try:
            fd = os.open(lock, flags, 0o644)
        except OSError as exc:
            reason = "it is a symlink" if exc.errno == errno.ELOOP else exc.strerror or type(exc).__name__
            raise OutputPathError(str(target), f"cannot make the lock file {lock} ({reason})") from None
        try:
            mode = os.fstat(fd).st_mode
            if not stat.S_ISREG(mode):
                raise OutputPathError(str(target), f"the lock file {lock} is {_kind(mode)}; allowed: a regular file")
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                if exc.errno not in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EACCES):
                    raise OutputPathError(str(target), f"cannot lock {lock} ({exc.strerror})") from None
                raise OutputPathError(
                    str(target),
                    f"in use by another afpsim command ({_holder(fd)}); "
                    "allowed: one command at a time per --out (wait for it, or choose another --out)",
                ) from None
            try:
                same = os.stat(lock, follow_symlinks=False).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False  # its holder removed it between our open and our lock
            if same and _lock_path(real) == lock:
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
                return _Lock(fd, lock)
            if same:  # the folder appeared meanwhile: its lock lives inside it now
                lock.unlink(missing_ok=True)
        except BaseException:
            os.close(fd)
            raise
        os.close(fd)
    raise OutputPathError(str(target), "its lock keeps changing; allowed: one command at a time per --out")


@contextmanager
def output_lock(target: str | Path) -> Iterator[None]:
    """Hold the lock of output folder ``target`` for the block: one command at a time per ``--out``.

    A second command is refused at once (:class:`OutputPathError` naming the
    holder's pid); it does not wait. The lock is a ``flock`` on
    ``target/.afpsim.lock`` when ``target`` is a folder, else on
    ``.afpsim.lock.<name>`` in its nearest existing ancestor; the file is
    removed when the lock is let go (the kernel lets go of a killed process's
    lock). Re-entrant within a process (the command line holds it for the
    whole command, :class:`OutputDir` again for its publish).
    """
    key = os.path.realpath(target)
    if key in _HELD:
        yield
        return
    with signals_deferred():
        lock = _acquire(Path(target))
        _HELD[key] = lock
    try:
        yield
    finally:
        with signals_deferred():
            _HELD.pop(key, None)
            if lock is not None:
                try:
                    os.unlink(lock.path)  # before the unlock: a waiting opener then sees a new file
                except OSError:
                    pass
                os.close(lock.fd)


# ----------------------------------------------------------------- publish
def _check_destinations(target: Path, written: Sequence[str], ours: set[str]) -> None:
    """Refuse, before the first change, a publish that cannot complete.

    Raises:
        OutputPathError: a folder where an output file goes, or a FIFO,
            device or socket (also behind a symlink) at a name afpsim writes or removes.
    """
    for name in sorted(set(written) | ours):
        p = target / name
        try:
            mode = os.lstat(p).st_mode
            if stat.S_ISLNK(mode):
                mode = os.stat(p).st_mode
        except FileNotFoundError:
            continue  # nothing there, or a dangling symlink (replaced or left as it is)
        except OSError as exc:
            raise OutputPathError(str(target), f"cannot check {name} ({exc.strerror or type(exc).__name__})") from None
        if stat.S_ISREG(mode):
            continue
        if stat.S_ISDIR(mode):
            if name in written:
                raise OutputPathError(
                    str(target),
                    f"{name} is a folder where the output file {name} goes; allowed: a file or nothing there",
                )
            continue
        raise OutputPathError(str(target), f"{name} is {_kind(mode)}; allowed: a regular file or nothing there")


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

    Every destination is checked before the first change: a folder where an
    output file goes, or a FIFO, device or socket at one of afpsim's names,
    refuses the publish with ``--out`` untouched; an OS error during the
    renames puts back what was there (hard links made before the first change).

    A file this process read as input (:func:`read_text_file`,
    :func:`register_input`) is never removed or replaced, nothing under a
    folder it read is removed: an input at a name the command writes is kept
    and the command's file is not published (an input at ``report.json``, the
    commit point, refuses the publish instead). A staged ``report.json`` gets a
    ``manifest``: ``files`` (what the command wrote), ``removed`` (earlier
    files it removed) and ``kept_inputs`` (inputs left in place of a file it
    would write or remove). On an exception (including :class:`Interrupted`),
    or when a signal was received whose exception was swallowed, the staging
    folder is removed and the target is left as it was. The lock of the
    target (:func:`output_lock`) is held from entry to exit; signals are
    deferred while the stage is made, published and cleaned up.
    """

    def __init__(self, target: str | Path) -> None:
        self.target = Path(target)
        self._stage: Path | None = None
        self._fresh = False
        self._lock = ExitStack()

    def __enter__(self) -> OutputDir:
        with signals_deferred():
            self._lock.enter_context(output_lock(self.target))
            try:
                self._stage, self._fresh = _make_stage(self.target)
            except BaseException:
                self._lock.close()
                raise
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
        done = False
        try:
            with signals_deferred():
                try:
                    if exc_type is None:
                        check_interrupted()  # a signal whose exception Python swallowed: no publish
                        self._publish(stage)
                        done = True
                        _PUBLISHED.append(self.target)
                finally:
                    shutil.rmtree(stage, ignore_errors=True)
                    self._lock.close()
        except Interrupted as interrupt:
            interrupt.published = interrupt.published or done
            raise

    def _plan(self, stage: Path) -> tuple[list[str], list[str], list[str]]:
        """(names to publish, earlier files to remove, inputs kept in place of a file written or removed)."""
        staged = sorted(p.name for p in stage.iterdir())
        if self._fresh:
            return staged, [], []
        kept = [n for n in staged if _is_input(self.target / n)]
        if REPORT_FILE in kept:  # the commit point and its manifest cannot be an input kept in place
            raise OutputPathError(
                str(self.target),
                f"{REPORT_FILE} there is an input of this command and the name of its report; "
                "allowed: the input elsewhere, or another --out",
            )
        ours = set(AFPSIM_FILES) | _earlier_manifest(self.target)
        _check_destinations(self.target, staged, ours)
        stale: list[str] = []
        for n in sorted(ours - set(staged)):
            p = self.target / n
            if p.is_file() and not p.is_symlink():
                (kept if _is_input(p) or _under_input_dir(p) else stale).append(n)
        return [n for n in staged if n not in kept], stale, sorted(kept)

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
            (stage / name).unlink(missing_ok=True)
        if self._fresh:
            self._publish_new(stage)
            return
        backup = Path(tempfile.mkdtemp(prefix=STAGE_PREFIX, dir=stage))
        saved = _hard_link_backups(self.target, backup, [*names, *stale])
        changed: list[str] = []
        try:
            old_report = self.target / REPORT_FILE
            if REPORT_FILE in names and old_report.is_file() and not _is_input(old_report):
                changed.append(REPORT_FILE)
                old_report.unlink()
            for name in names:
                if name != REPORT_FILE:
                    changed.append(name)
                    os.replace(stage / name, self.target / name)
            for name in stale:
                changed.append(name)
                (self.target / name).unlink(missing_ok=True)
            if REPORT_FILE in names:
                changed.append(REPORT_FILE)
                os.replace(stage / REPORT_FILE, self.target / REPORT_FILE)
        except OSError as exc:
            whole = _roll_back(self.target, backup, saved, changed)
            raise OutputPathError(
                str(self.target),
                f"cannot publish ({exc.strerror or type(exc).__name__}); "
                + ("--out is as it was" if whole else "--out may hold part of the new files"),
            ) from None

    def _publish_new(self, stage: Path) -> None:
        """The commit point of a new target: one rename of the stage (and the parents it needs)."""
        # mkdtemp makes the stage 0700; the published folder gets the usual umask-based mode
        umask = os.umask(0)
        os.umask(umask)
        made: list[Path] = []
        try:
            os.chmod(stage, 0o777 & ~umask)
            for parent in reversed(self.target.parents):
                if not parent.exists():
                    parent.mkdir()
                    made.append(parent)
            os.rename(stage, self.target)
        except OSError as exc:
            for parent in reversed(made):
                with suppress(OSError):
                    parent.rmdir()
            raise OutputPathError(str(self.target), f"cannot publish ({exc.strerror or type(exc).__name__})") from None


def _hard_link_backups(target: Path, backup: Path, names: Sequence[str]) -> set[str]:
    """Hard-link every existing ``target/name`` into ``backup`` (no change to ``target``); the names linked."""
    saved = set()
    for name in {*names, REPORT_FILE}:
        if os.path.lexists(target / name):
            try:
                os.link(target / name, backup / name, follow_symlinks=False)
                saved.add(name)
            except OSError:
                pass  # a file system without hard links: that name cannot be put back
    return saved


def _roll_back(target: Path, backup: Path, saved: set[str], changed: Sequence[str]) -> bool:
    """Undo a publish that failed part-way; whether ``target`` is as it was."""
    whole = True
    for name in reversed(list(dict.fromkeys(changed))):
        try:
            if name in saved:
                os.replace(backup / name, target / name)
            else:
                (target / name).unlink(missing_ok=True)  # it was not there before: the new file goes
        except OSError:
            whole = False
    return whole
