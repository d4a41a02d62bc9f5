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

T = TypeVar("T")
R = TypeVar("R")
Progress = Callable[[int, int], None]
Runner = Callable[[Callable[[T], R], Sequence[T], Progress | None], list[R]]
KINDS = ("serial", "pool", "ray")


def _serial(fn: Callable[[T], R], items: Sequence[T], progress: Progress | None) -> list[R]:
    out = []
    for i, item in enumerate(items):
        out.append(fn(item))
        if progress is not None:
            progress(i + 1, len(items))
    return out


def _pool_runner(pool: ProcessPoolExecutor) -> Runner[Any, Any]:
    def run(fn: Callable[[T], R], items: Sequence[T], progress: Progress | None) -> list[R]:
        futures = {pool.submit(fn, item): i for i, item in enumerate(items)}
        out: list[Any] = [None] * len(items)
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                out[futures[f]] = f.result()
            if progress is not None:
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
            done, pending = ray.wait(pending, num_returns=1)
            for r in done:
                out[index[r.hex()]] = ray.get(r)
            if progress is not None:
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
        ConfigError: an unknown kind, or Ray asked for but not installed.
    """
    if kind not in KINDS:
        raise ConfigError(
            key="part.executor", value=kind, problem="is not allowed", allowed=", ".join(map(repr, KINDS))
        )
    if kind == "serial":
        yield _serial
        return
    n = workers or os.cpu_count() or 1
    if kind == "pool":
        with ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn")) as pool:
            yield _pool_runner(pool)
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
    if started:
        if target:
            ray.init(address=target, logging_level=logging.ERROR, log_to_driver=False)
        else:
            ray.init(num_cpus=n, include_dashboard=False, logging_level=logging.ERROR, log_to_driver=False)
    try:
        yield _ray_runner(ray)
    finally:
        if started:
            ray.shutdown()
