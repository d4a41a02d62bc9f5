"""Planning many courses at once on a process pool.

A part is many plies of many courses, each planned independently. The
planners are pure functions of their configuration (no global state), so a
batch is a map over configurations; here on a local process pool, and on Ray
or any other executor by passing its ``map``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from afpsim.app.executors import executor
from afpsim.config import Config
from afpsim.errors import AfpsimError, InfeasiblePathError
from afpsim.planning.registry import get_planner, plan_with


@dataclass(frozen=True)
class BatchResult:
    """The outcome of one course of a batch.

    Attributes:
        ok: Whether the course was planned.
        report: The plan's report (``Plan.report``) when ok.
        error: The one-line reason when not ok (bad input or infeasible plan).
        blockers: The joints that block an infeasible plan (its error's field).
        interval_m: Where an infeasible plan fails, ``(s_start, s_end)`` [m].
    """

    ok: bool
    report: dict[str, Any] | None
    error: str | None
    blockers: tuple[str, ...] = ()
    interval_m: tuple[float, float] | None = None


def plan_one(cfg: Config, method: str = "manifold") -> BatchResult:
    """Plan one course; errors a user can cause become a result, not an exception."""
    try:
        plan = plan_with(method, cfg)
    except InfeasiblePathError as exc:
        return BatchResult(False, None, exc.summary, exc.blockers, exc.interval_m)
    except AfpsimError as exc:
        return BatchResult(False, None, str(exc))
    return BatchResult(True, plan.report, None)


def plan_batch(
    configs: Sequence[Config],
    *,
    method: str = "manifold",
    workers: int | None = None,
    map_fn: Callable[[Callable[[Config], BatchResult], Iterable[Config]], Iterable[BatchResult]] | None = None,
) -> list[BatchResult]:
    """Plan every configuration, in order, on a process pool (or the given ``map``).

    Args:
        configs: One configuration per course.
        method: A planner name of :data:`afpsim.planning.registry.METHODS`.
        workers: Pool size (default: the CPU count, at most what memory holds;
            :func:`afpsim.app.executors.check_workers`).
        map_fn: Another executor's map, e.g. a Ray pool's; the function it
            receives is picklable.

    The pool is :func:`afpsim.app.executors.executor`'s: its workers ignore
    SIGINT and SIGTERM, and it ends them when the batch stops early.
    """
    get_planner(method)  # an unknown name fails here, once, not once per course
    job = _Job(method)
    if map_fn is not None:
        return list(map_fn(job, configs))
    with executor("pool", workers or 0) as run:
        return run(job, configs, None)


@dataclass(frozen=True)
class _Job:
    """A picklable ``plan_one`` bound to a method."""

    method: str

    def __call__(self, cfg: Config) -> BatchResult:
        return plan_one(cfg, self.method)
