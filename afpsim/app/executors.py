"""Where a batch of pure jobs runs: in this process, on a local process pool, or on Ray.

One interface for all three (the toppra ``solverwrapper`` idea): ``executor(kind,
...)`` is a context manager that yields ``run(fn, items, progress)``, which
returns ``[fn(item) for item in items]`` in order, calling ``progress(done,
total)`` as jobs finish. ``fn`` must be picklable (a module-level function or
a frozen dataclass with ``__call__``) and pure, so the three give the same
results.

Ray is an optional extra (``pip install -e ".[ray]"``): it connects to
``address`` (``part.ray_address``), else to ``RAY_ADDRESS``, else starts a
local Ray for the run and shuts it down afterwards.

Signals are the parent's: pool workers ignore SIGINT and SIGTERM (a Ctrl-C
reaches the whole process group), the parent checks for a signal after every
finished job (:func:`afpsim.files.check_interrupted`, also one whose exception
Python swallowed) and, when it stops for any reason, ends its workers at once
instead of waiting for their jobs. The pool is at most :func:`max_workers`
processes: each holds about :data:`WORKER_RSS_BYTES`.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from typing import Any, TypeVar

from afpsim.errors import ConfigError
from afpsim.files import check_interrupted, signals_deferred, worker_ignores_signals

T = TypeVar("T")
R = TypeVar("R")
Progress = Callable[[int, int], None]
Runner = Callable[[Callable[[T], R], Sequence[T], Progress | None], list[R]]
KINDS = ("serial", "pool", "ray")
WORKER_RSS_BYTES = 320 * 2**20
"""Memory one pool worker holds [bytes]: measured 286 MiB peak RSS (a spawned worker planning six
courses of the default part, Python 3.11), rounded up."""
MEMORY_SHARE = 0.75
"""The share of the machine's physical memory the workers may hold together."""
POLL_S = 0.5
"""How often a runner waiting for its jobs looks for a signal [s] (:func:`afpsim.files.check_interrupted`)."""


def max_workers() -> int:
    """The most worker processes this machine's memory holds: ``MEMORY_SHARE`` of its physical
    memory over :data:`WORKER_RSS_BYTES` (at least 1)."""
    try:
        physical = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 1024
    return max(1, int(MEMORY_SHARE * physical // WORKER_RSS_BYTES))


def check_workers(workers: object, key: str = "part.workers") -> int:
    """``workers`` if it is a worker count this machine can run, else :class:`ConfigError` naming ``key``.

    Allowed: 0 (one per CPU, at most :func:`max_workers`) or 1 to :func:`max_workers`.
    """
    top = max_workers()
    if isinstance(workers, bool) or not isinstance(workers, int) or not 0 <= workers <= top:
        raise ConfigError(
            key=key,
            value=workers,
            allowed=f"0 (one per CPU) or 1..{top} (this machine's memory at {WORKER_RSS_BYTES >> 20} MiB a worker)",
        )
    return workers


def _serial(fn: Callable[[T], R], items: Sequence[T], progress: Progress | None) -> list[R]:
    out = []
    for i, item in enumerate(items):
        out.append(fn(item))
        check_interrupted()
        if progress is not None:
            progress(i + 1, len(items))
    return out


def _pool_runner(pool: ProcessPoolExecutor) -> Runner[Any, Any]:
    def run(fn: Callable[[T], R], items: Sequence[T], progress: Progress | None) -> list[R]:
        futures = {pool.submit(fn, item): i for i, item in enumerate(items)}
        out: list[Any] = [None] * len(items)
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
            check_interrupted()
            for f in done:
                out[futures[f]] = f.result()
            if progress is not None and done:
                progress(len(items) - len(pending), len(items))
        return out

    return run


def _ray_runner(ray: Any) -> Runner[Any, Any]:
    def run(fn: Callable[[T], R], items: Sequence[T], progress: Progress | None) -> list[R]:
        remote = ray.remote(lambda f, x: f(x))
        fn_ref = ray.put(fn)
        refs = [remote.remote(fn_ref, item) for item in items]
        index = {r.hex(): i for i, r in enumerate(refs)}
        out: list[Any] = [None] * len(items)
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1, timeout=POLL_S)
            check_interrupted()
            for r in done:
                out[index[r.hex()]] = ray.get(r)
            if progress is not None and done:
                progress(len(items) - len(pending), len(items))
        return out

    return run


@contextmanager
def executor(kind: str, workers: int = 0, address: str = "") -> Iterator[Runner[Any, Any]]:
    """A runner of pure jobs.

    Args:
        kind: ``"serial"``, ``"pool"`` (local processes, spawned) or ``"ray"``.
        workers: Processes for the pool (0: one per CPU); Ray's local
            instance gets as many CPUs (0: all).
        address: Ray cluster address; empty: ``RAY_ADDRESS``, else a local Ray.

    Raises:
        ConfigError: an unknown kind, a worker count outside :func:`check_workers`,
            or Ray asked for but not installed.
    """
    if kind not in KINDS:
        raise ConfigError(
            key="part.executor", value=kind, problem="is not allowed", allowed=", ".join(map(repr, KINDS))
        )
    check_workers(workers)
    if kind == "serial":
        yield _serial
        return
    n = workers or min(os.cpu_count() or 1, max_workers())
    if kind == "pool":
        pool = ProcessPoolExecutor(
            n, mp_context=multiprocessing.get_context("spawn"), initializer=worker_ignores_signals
        )
        try:
            yield _pool_runner(pool)
            pool.shutdown(wait=True)
        except BaseException:
            with signals_deferred():
                _end_workers(pool)
            raise
        return
    try:
        import ray
    except ImportError:
        raise ConfigError(
            key="part.executor",
            value=kind,
            problem="needs Ray",
            allowed='the extra installed (pip install -e ".[ray]")',
        ) from None
    target = address or os.environ.get("RAY_ADDRESS", "")
    started = not ray.is_initialized()
    try:
        if started:
            if target:
                ray.init(address=target, logging_level=logging.ERROR, log_to_driver=False)
            else:
                ray.init(num_cpus=n, include_dashboard=False, logging_level=logging.ERROR, log_to_driver=False)
        yield _ray_runner(ray)
    finally:
        if started and ray.is_initialized():
            with signals_deferred():  # a second Ctrl-C does not leave Ray's workers behind
                ray.shutdown()


def _end_workers(pool: ProcessPoolExecutor) -> None:
    """Stop a pool now: cancel what has not started, terminate the running workers (kill the stubborn)."""
    workers = list((getattr(pool, "_processes", None) or {}).values())  # concurrent.futures has no public list
    pool.shutdown(wait=False, cancel_futures=True)
    for w in workers:
        w.terminate()
    for w in workers:
        w.join(timeout=5.0)
        if w.is_alive():
            w.kill()
            w.join(timeout=5.0)
