"""Work budgets: every key that scales work is estimated before the work and refused beyond its budget.

One mechanism for every command. A check gives the key, its value and an
estimate ``cost(value) -> (bytes, seconds)`` (an upper estimate, measured
constants named below); :func:`check_scaling` refuses a value whose estimate
exceeds the :class:`Budget` with a :class:`afpsim.errors.BudgetError` (exit 2)
naming the key, the estimate, the budget and the largest value allowed
(found by bisection on the monotone estimate).

The budgets are ``plan.memory_budget_gb`` (peak memory of any command) and
``plan.time_budget_s`` (the planner's search, a self-motion trace). Memory is
never allowed beyond the machine's physical memory, whatever
``plan.memory_budget_gb`` says (:func:`physical_memory_bytes`).

The keys checked, and where:

- ``plan.psi_samples`` and the course's length (``course.turns``): the
  planner's search and its diagnosis grid (:func:`afpsim.planning.planner.check_budget`);
- ``part.raster_cell_m`` (:func:`check_raster`) and the number of plies
  (``part.plies_deg``, :func:`check_plies`): the coverage rasters of every
  command that builds plies (``ply``, ``part``, ``post --part``, ``part --program``);
- ``--seeds`` of ``afpsim selfmotion``: the numerical trace (:func:`check_seeds`);
- the duration of a plan file or an NC program that is simulated (or posted):
  the control-rate samples (:func:`check_duration`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from afpsim.errors import BudgetError

if TYPE_CHECKING:
    from afpsim.config import Config

RASTER_BYTES_PER_CELL = 32.0
"""Peak memory per estimated raster cell (:func:`raster_cells`) while a ply is built [bytes]
(measured 12.5 from 2 mm to 1 mm cells, numpy's allocations traced)."""

RASTER_KEPT_BYTES_PER_CELL = 16.0
"""Memory a built and analysed ply keeps per estimated raster cell until the command is done [bytes]
(measured 9: 30 MB per ply at 1 mm cells, its layout and coverage maps)."""

TRACE_SECONDS_PER_SEED = 0.5
"""Time of one random start of the numerical self-motion trace, both ways [s] (measured 0.23 on a shared 2-core
machine, 8 seeds)."""

SAMPLE_BYTES = 400.0
"""Memory per control-rate sample of a simulated run [bytes]: joints, poses, forces, errors and their copies."""


def physical_memory_bytes() -> float:
    """The machine's physical memory [bytes] (``os.sysconf``); infinite where the system does not say."""
    try:
        pages, size = os.sysconf("SC_PHYS_PAGES"), os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, OSError, ValueError):
        return math.inf
    return float(pages * size) if pages > 0 and size > 0 else math.inf


@dataclass(frozen=True)
class Budget:
    """What one command may spend.

    Attributes:
        memory_bytes: Peak memory [bytes]: ``plan.memory_budget_gb``, at most the physical memory.
        seconds: Time [s]: ``plan.time_budget_s``.
        configured_gb: ``plan.memory_budget_gb`` as configured [GB].
        physical_bytes: The machine's memory [bytes].
    """

    memory_bytes: float
    seconds: float
    configured_gb: float
    physical_bytes: float

    @classmethod
    def of(cls, cfg: Config) -> Budget:
        """The budget of a configuration."""
        physical = physical_memory_bytes()
        return cls(
            min(cfg.plan.memory_budget_gb * 1e9, physical), cfg.plan.time_budget_s, cfg.plan.memory_budget_gb, physical
        )

    def fits(self, need: tuple[float, float]) -> bool:
        """Whether ``(bytes, seconds)`` fit."""
        return need[0] <= self.memory_bytes and need[1] <= self.seconds

    def describe(self) -> str:
        """The budget in words, naming its keys."""
        memory = f"plan.memory_budget_gb = {self.configured_gb:g}"
        if self.memory_bytes < self.configured_gb * 1e9:
            memory = f"the machine's memory ({self.physical_bytes / 1e9:.3g} GB; {memory})"
        return f"{memory} / plan.time_budget_s = {self.seconds:g}"


def describe_need(need: tuple[float, float]) -> str:
    """An estimate in words: ``about 12.3 GB and 45 s`` (a part that is 0 left out)."""
    if not math.isfinite(need[0] + need[1]):
        return "more than any machine has"
    parts = ([f"{need[0] / 1e9:.3g} GB"] if need[0] > 0.0 else []) + ([f"{need[1]:.3g} s"] if need[1] > 0.0 else [])
    return "about " + " and ".join(parts or ["nothing"])


def check_scaling(
    key: str,
    value: float,
    cost: Callable[[float], tuple[float, float]],
    budget: Budget,
    cheapest: float,
    *,
    integer: bool = True,
    detail: str = "",
) -> None:
    """Refuse ``key = value`` when ``cost(value)`` exceeds ``budget``.

    Args:
        key: The key (or option) that scales the work.
        value: Its value.
        cost: Estimated peak memory [bytes] and time [s] at a value of the key;
            monotone between ``cheapest`` and ``value``.
        budget: What may be spent.
        cheapest: The key's cheapest allowed value (its lower bound, or its
            upper bound for a cell size).
        integer: The key takes integers (the largest value allowed is an integer).
        detail: What the estimate is of, for the message (``on 957 course samples``).

    Raises:
        BudgetError: naming the key, the estimate, the budget and the largest
            (``<=``) or smallest (``>=``) value allowed.
    """

    def cost_of(v: float) -> tuple[float, float]:
        try:
            return cost(v)
        except OverflowError:  # an integer beyond any float (a 400-digit --seeds): beyond any budget
            return math.inf, math.inf

    need = cost_of(value)
    if budget.fits(need):
        return
    op = "<=" if value >= cheapest else ">="
    good, bad = cheapest, value
    if not budget.fits(cost_of(good)):
        allowed = f"none within the budget (even {key} = {cheapest:g} needs {describe_need(cost_of(good))})"
    else:
        for _ in range(4096):  # halving from a 400-digit value down to the boundary takes ~1330 steps
            if (integer and abs(bad - good) <= 1) or (not integer and abs(bad - good) <= 1e-3 * abs(good)):
                break
            mid = (good + bad) // 2 if integer else 0.5 * (good + bad)
            good, bad = (mid, bad) if budget.fits(cost_of(mid)) else (good, mid)
        shown = f"{int(good)}" if integer else f"{good:.4g}"
        allowed = f"{op} {shown} (or raise the budgets)"
    estimate = describe_need(need) + (f" {detail}" if detail else "")
    shown_value: object = int(value) if integer else value
    if integer and len(str(abs(int(value)))) > 19:
        shown_value = _Digits(len(str(abs(int(value)))))
    raise BudgetError(key, shown_value, estimate, budget.describe(), allowed)


class _Digits:
    """How a message shows an integer too long to print: ``<an integer of 401 digits>``."""

    def __init__(self, digits: int) -> None:
        self.digits = digits

    def __str__(self) -> str:
        return f"<an integer of {self.digits} digits>"


def raster_cells(cfg: Config, cell_m: float) -> float:
    """Upper estimate of a ply's raster cells at cell size ``cell_m`` [m]: the duct's whole surface, ghosts included."""
    from afpsim.mandrel import SDuct

    duct = SDuct.from_config(cfg.mandrel)
    r_max = max(duct.throat_radius_m, duct.face_radius_m)
    return (duct.length_m + 1.0) * 2.0 * math.pi * r_max / (cell_m * cell_m)


def check_raster(cfg: Config) -> None:
    """``part.raster_cell_m``: one ply's coverage raster at its peak, before the ply is built.

    Raises:
        BudgetError: naming the key, the estimate and the smallest cell allowed.
    """
    check_scaling(
        "part.raster_cell_m",
        cfg.part.raster_cell_m,
        lambda c: (raster_cells(cfg, c) * RASTER_BYTES_PER_CELL, 0.0),
        Budget.of(cfg),
        0.01,
        integer=False,
        detail="for one ply's coverage raster",
    )


def check_plies(cfg: Config, count: int | None = None) -> None:
    """The number of plies built (``count``, default all of ``part.plies_deg``): what the built plies keep
    (layouts and coverage), plus one ply's peak, before any ply.

    Raises:
        BudgetError: naming ``part.raster_cell_m`` or the plies, the estimate and the largest count allowed.
    """
    check_raster(cfg)
    cells = raster_cells(cfg, cfg.part.raster_cell_m)
    check_scaling(
        "part.plies_deg (plies)",
        len(cfg.part.plies_deg) if count is None else count,
        lambda n: (cells * (n * RASTER_KEPT_BYTES_PER_CELL + RASTER_BYTES_PER_CELL), 0.0),
        Budget.of(cfg),
        1,
        detail=f"for the rasters at part.raster_cell_m = {cfg.part.raster_cell_m:g}",
    )


def check_seeds(cfg: Config, seeds: int) -> None:
    """``afpsim selfmotion --seeds``: the numerical trace's time against ``plan.time_budget_s``."""
    check_scaling(
        "--seeds",
        seeds,
        lambda n: (0.0, n * TRACE_SECONDS_PER_SEED),
        Budget.of(cfg),
        1,
        detail=f"at {TRACE_SECONDS_PER_SEED:g} s per seed",
    )


def check_duration(cfg: Config, what: str, seconds: float) -> None:
    """A plan or program to be simulated (or posted) at ``plan.control_rate_hz``: its samples' memory.

    Args:
        what: How the message names it (``plan file PATH: duration [s]``).
        seconds: Its duration [s].
    """
    rate = cfg.plan.control_rate_hz
    check_scaling(
        what,
        seconds,
        lambda d: (d * rate * SAMPLE_BYTES, 0.0),
        Budget.of(cfg),
        0.0,
        integer=False,
        detail=f"at plan.control_rate_hz = {rate:g}",
    )
