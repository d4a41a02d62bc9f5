"""Serial, process-pool and Ray (a local Ray started here) planning of a part give the same plans."""

from __future__ import annotations

import multiprocessing
import os
import signal
import time

import numpy as np
import pytest

from afpsim.app.executors import executor
from afpsim.app.part_plan import CourseJob, first_courses, plan_jobs
from afpsim.config import Config, CourseConfig, PartConfig
from afpsim.errors import ConfigError
from afpsim.layup import build_plies
from afpsim.planning.segments import CourseOptions

CFG = Config(
    course=CourseConfig(s0_m=0.5, trim_start_m=0.5, trim_end_m=0.6),
    part=PartConfig(plies_deg=(-45.0, 90.0), self_motion_offsets_deg=(0.0, 10.0)),
)


def _jobs() -> list:
    plies = [first_courses(p, 2) for p in build_plies(CFG)]
    return plan_jobs(CFG, plies)


def _same(a: list[CourseOptions], b: list[CourseOptions]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert (x.ply, x.course, x.reverse, x.error, x.seams) == (y.ply, y.course, y.reverse, y.error, y.seams)
        assert len(x.options) == len(y.options) > 0
        for ox, oy in zip(x.options, y.options, strict=True):
            assert ox.offset_rad == oy.offset_rad and len(ox.segments) == len(oy.segments)
            for sx, sy in zip(ox.segments, oy.segments, strict=True):
                tx, ty = sx.plan.trajectory, sy.plan.trajectory
                assert np.max(np.abs(tx.q - ty.q)) <= 1e-12
                assert np.max(np.abs(tx.t_waypoints - ty.t_waypoints)) <= 1e-12


@pytest.mark.slow
def test_serial_pool_and_ray_give_the_same_plans() -> None:
    jobs = _jobs()
    done: list[int] = []
    with executor("serial") as run:
        serial = run(CourseJob(CFG), jobs, lambda k, n: done.append(k))
    assert done == list(range(1, len(jobs) + 1))
    with executor("pool", workers=2) as run:
        pooled = run(CourseJob(CFG), jobs, None)
    _same(serial, pooled)
    pytest.importorskip("ray")
    with executor("ray", workers=2) as run:
        on_ray = run(CourseJob(CFG), jobs, None)
    _same(serial, on_ray)


def test_an_unknown_executor_is_refused() -> None:
    with pytest.raises(ConfigError, match="part.executor = 'dask'"):
        with executor("dask"):
            pass


def test_worker_counts_are_checked_against_memory() -> None:
    from afpsim.app.executors import WORKER_RSS_BYTES, check_workers, max_workers

    top = max_workers()
    physical = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    assert top == max(1, int(0.75 * physical // WORKER_RSS_BYTES))
    assert check_workers(0) == 0 and check_workers(top) == top
    for bad in (-1, top + 1, 1.5, True):
        with pytest.raises(
            ConfigError, match=rf"part.workers = .* is out of range; allowed: 0 \(one per CPU\) or 1..{top}"
        ):
            check_workers(bad)
    with pytest.raises(ConfigError, match="part.workers = -1"):
        with executor("pool", workers=-1):
            pass


def test_pool_workers_ignore_the_signals_of_a_ctrl_c() -> None:
    with executor("pool", workers=1) as run:
        handlers = run(signal.getsignal, [signal.SIGINT, signal.SIGTERM], None)
    assert handlers == [signal.SIG_IGN, signal.SIG_IGN]


def test_a_pool_that_stops_early_ends_its_workers_at_once() -> None:
    def stop(done: int, total: int) -> None:
        raise RuntimeError("stopped")

    before = set(multiprocessing.active_children())
    start = time.monotonic()
    with pytest.raises(RuntimeError, match="stopped"):
        with executor("pool", workers=2) as run:
            run(time.sleep, [0.0, 60.0, 60.0, 60.0], stop)
    elapsed = time.monotonic() - start
    assert elapsed < 30.0, elapsed  # not the 60 s the running jobs would take
    assert not [p.pid for p in multiprocessing.active_children() if p not in before and _running(p.pid)]


def _running(pid: int | None) -> bool:
    """Whether the process table holds ``pid`` as a live (not dead or zombie) process.

    multiprocessing's own ``is_alive`` can call a worker alive forever once the pool's
    manager thread reaped it first, so the test asks the kernel.
    """
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")
