"""Planning a whole part: every course of every ply on an executor, then the sequencer per ply.

The jobs are (ply, course, direction) triples, each a pure
:func:`afpsim.planning.segments.plan_options` call on its own configuration,
so the serial, pool and Ray runs return the same plans. A course that no
direction can lay makes the part infeasible: :class:`PartInfeasibleError`
names every such course (ply, course, interval and blocker).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from afpsim.config import Config
from afpsim.errors import InfeasiblePathError
from afpsim.layup import PlyLayout
from afpsim.machine import Machine, machine_for
from afpsim.mandrel import SDuct
from afpsim.paths import Course
from afpsim.planning.segments import CourseOptions, Option, plan_options
from afpsim.planning.sequencing import PlySequence, sequence_ply
from afpsim.planning.transit import PartEnvelope, TransitLimits


class PartInfeasibleError(InfeasiblePathError):
    """Courses of a part that cannot be laid in any direction.

    Attributes:
        failures: ``(ply, course, reason)`` per course; the reason names the
            arc-length interval and the blocking joint.
    """

    def __init__(self, failures: Sequence[tuple[int, int, str]]) -> None:
        self.failures = tuple(failures)
        listed = "; ".join(f"ply {p} course {c}: {why}" for p, c, why in self.failures)
        super().__init__(f"{len(self.failures)} course(s) of the part cannot be laid: {listed}")


def part_machine(cfg: Config) -> Machine:
    """The cell for a part: the configured machine, with the continuous mandrel where ``part`` asks for it."""
    return machine_for(with_part_machine(cfg))


_MACHINES: dict[Config, Machine] = {}


def _job_machine(cfg: Config) -> Machine:
    """:func:`part_machine`, built once per process (a pool or Ray worker runs many jobs on one configuration)."""
    if cfg not in _MACHINES:
        _MACHINES.clear()
        _MACHINES[cfg] = part_machine(cfg)
    return _MACHINES[cfg]


def transit_limits(cfg: Config, machine: Machine) -> TransitLimits:
    """Transit limits of a configuration: the plan's share of the joint limits, the sim's approach."""
    f = cfg.plan.limit_fraction
    return TransitLimits(
        f * machine.velocity_limits,
        f * machine.acceleration_limits,
        cfg.sim.approach_m,
        cfg.sim.approach_time_s,
        cfg.sim.settle_time_s,
        cfg.part.clearance_m,
        not machine.joints[0].limited,
    )


@dataclass(frozen=True)
class CourseJob:
    """A picklable planning job: one course in one direction."""

    cfg: Config

    def __call__(self, item: tuple[int, int, Course, bool]) -> CourseOptions:
        ply, index, course, reverse = item
        offsets = tuple(math.radians(d) for d in self.cfg.part.self_motion_offsets_deg)
        return plan_options(
            self.cfg, _job_machine(self.cfg), course, ply=ply, index=index, reverse=reverse, offsets_rad=offsets
        )


@dataclass(frozen=True)
class PartPlan:
    """A planned part.

    Attributes:
        plies: The plies as built.
        results: Every planning job's result, in job order.
        sequences: The sequencer's choice per ply.
        naive: The naive order per ply (for comparison).
        timings: Wall times [s] of planning and sequencing.
    """

    plies: tuple[PlyLayout, ...]
    results: tuple[CourseOptions, ...]
    sequences: tuple[PlySequence, ...]
    naive: tuple[PlySequence, ...]
    timings: dict[str, float]


def plan_jobs(cfg: Config, plies: Sequence[PlyLayout]) -> list[tuple[int, int, Course, bool]]:
    """Every (ply, course, course object, reverse) to plan."""
    dirs = (False, True) if cfg.part.bidirectional else (False,)
    return [(p.index, i, c, r) for p in plies for i, c in enumerate(p.courses) for r in dirs]


def plan_part(
    cfg: Config,
    plies: Sequence[PlyLayout],
    run: Callable[..., list[Any]],
    progress: Callable[[int, int], None] | None = None,
) -> PartPlan:
    """Plan and sequence every ply.

    Args:
        cfg: Configuration.
        plies: The plies, in lay-up order.
        run: An executor's runner (:func:`afpsim.app.executors.executor`).
        progress: Called with (jobs done, jobs) as courses finish.

    Raises:
        PartInfeasibleError: naming every course no direction can lay.
    """
    t0 = time.perf_counter()
    results: list[CourseOptions] = run(CourseJob(cfg), plan_jobs(cfg, plies), progress)
    t_plan = time.perf_counter() - t0
    by_course: dict[tuple[int, int], list[Option]] = {}
    errors: dict[tuple[int, int], str] = {}
    for r in results:
        by_course.setdefault((r.ply, r.course), []).extend(r.options)
        if r.error is not None:
            errors.setdefault((r.ply, r.course), r.error)
    failed = [(p, c, errors[(p, c)]) for (p, c), opts in by_course.items() if not opts]
    if failed:
        raise PartInfeasibleError(failed)
    machine = part_machine(cfg)
    envelope = PartEnvelope.of(SDuct.from_config(cfg.mandrel), machine=machine)
    limits = transit_limits(cfg, machine)
    t0 = time.perf_counter()
    sequences: list[PlySequence] = []
    naive: list[PlySequence] = []
    for ply in plies:
        options = [by_course[(ply.index, i)] for i in range(len(ply.courses))]
        before = sequences[-1].picks[-1] if sequences else None
        sequences.append(sequence_ply(machine, envelope, limits, ply.index, options, before))
        naive_before = naive[-1].picks[-1] if naive else None
        naive.append(sequence_ply(machine, envelope, limits, ply.index, options, naive_before, method="naive"))
    timings = {"plan_s": t_plan, "sequence_s": time.perf_counter() - t0}
    return PartPlan(tuple(plies), tuple(results), tuple(sequences), tuple(naive), timings)


def first_courses(ply: PlyLayout, n: int) -> PlyLayout:
    """The ply cut down to its first n courses and their tows (a quick look at a part, and the tests)."""
    keep = ply.tows.course < n
    tows = dataclasses.replace(
        ply.tows, **{f.name: getattr(ply.tows, f.name)[keep] for f in dataclasses.fields(ply.tows)}
    )
    return dataclasses.replace(ply, courses=ply.courses[:n], tows=tows)


def with_part_machine(cfg: Config) -> Config:
    """The configuration with the machine option the part uses (for the scene and the simulation)."""
    if not cfg.part.continuous_mandrel or cfg.machine.continuous_mandrel:
        return cfg
    return dataclasses.replace(cfg, machine=dataclasses.replace(cfg.machine, continuous_mandrel=True))
