"""Machine-part clearance in the planner: a per-pose check of the head and a node mask for the arm.

Two checks (the geometry is in :mod:`afpsim.clearance` and :mod:`afpsim.proxies`):

1. :func:`check_head`: the bodies rigid to the tool frame (nose, head body,
   wrist2/wrist3 housings) have one clearance per course pose, so no route can
   help them; a pose below a body's minimum makes the course infeasible
   (:class:`InfeasiblePathError` naming the interval and the body). Only what
   that refusal and each body's course minimum need is measured
   (``tool_clearance(minimum=True)``).
2. :class:`ColumnGuard`: the wrist1 housing and the ram move with the mandrel
   angle psi. Their clearance is a function of (pose, psi), the same for every
   slot. The DP gets it lazily: the route is planned with the nodes not yet
   evaluated taken as clear (a lower bound of their cost), the route's own
   nodes are evaluated, and wherever one of them is below a body's soft
   threshold the whole psi row of the stages around it is evaluated (nodes
   below the minimum masked, a penalty ``weight * ((soft - c) / (soft - min))^2``
   added) and the DP runs again. A route whose nodes are all evaluated costs
   what it costs under the full mask and no other route costs less, so the
   loop ends with the full mask's optimum; it ends because every pass
   evaluates new stages.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from afpsim.clearance import ClearanceBody
from afpsim.config import Config
from afpsim.contracts import HEAD_BODY_GEOM, HOUSING_GEOMS, NOSE_GEOM
from afpsim.errors import InfeasiblePathError
from afpsim.intervals import true_runs
from afpsim.machine import Machine
from afpsim.mandrel import SDuct
from afpsim.paths import Course
from afpsim.proxies import (
    ClearanceModel,
    clearance_model,
    column_clearance,
    column_up,
    tool_clearance,
    wrist_centres,
)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

R = TypeVar("R")

PAD_STAGES = 8
"""Stages evaluated on either side of a route node that comes too close (lazy mode)."""


def clearance_cost(bodies: tuple[ClearanceBody, ...], clear: FloatArray, weight: float) -> FloatArray:
    """Node penalty from body clearances ``(B, ...)``: inf below a minimum, the soft ramp above it."""
    pen = np.zeros(clear.shape[1:])
    for b, body in enumerate(bodies):
        c = clear[b]
        width = max(body.soft_clearance - body.min_clearance, 1e-9)
        ramp = np.clip((body.soft_clearance - c) / width, 0.0, None)
        pen = pen + weight * ramp**2
        pen = np.where(c < body.min_clearance, np.inf, pen)
    return pen


def check_head(model: ClearanceModel, course: Course, T_mandrel_tcp: FloatArray) -> FloatArray:
    """Clearance of the tool-rigid bodies along the course ``(B, N)``; refuse a colliding pose.

    Raises:
        InfeasiblePathError: a body is below its minimum at some pose (no
            mandrel angle or slot changes that); names the interval and body.
    """
    clear = tool_clearance(model, T_mandrel_tcp, minimum=True)
    for b, body in enumerate(model.tool_bodies):
        bad = clear[b] < body.min_clearance
        if bad.any():
            i0, i1 = true_runs(bad)[0]
            worst = i0 + int(np.argmin(clear[b, i0 : i1 + 1]))
            s = course.arc_length
            raise InfeasiblePathError(
                "the head collides with the part for",
                interval_m=(float(s[i0]), float(s[i1])),
                samples=(i0, i1),
                blockers=(body.name,),
                cause=f"body {body.name!r} clearance {clear[b, worst] * 1e3:.1f} mm at s = {s[worst]:.3f} m; "
                f"allowed: >= {body.min_clearance * 1e3:g} mm (head.{_key(body.name)}_min_clearance_m); "
                "no mandrel angle changes it",
            )
    return clear


def _key(name: str) -> str:
    return {NOSE_GEOM: "nose", HEAD_BODY_GEOM: "body", HOUSING_GEOMS[3]: "ram"}.get(name, "wrist")


class ColumnGuard:
    """Lazily evaluated clearance of the column bodies on the DP's (stage x psi) grid.

    Args:
        model: The proxies.
        wc: Wrist centres of the DP stages in M, ``(n_stages, 3)``.
        up: Column direction of every grid angle in M, ``(M, 3)``.
        weight: Penalty weight at the minimum (``plan.clearance_weight``).
        lazy: Evaluate rows on demand (else every row up front).
    """

    def __init__(self, model: ClearanceModel, wc: FloatArray, up: FloatArray, weight: float, lazy: bool) -> None:
        self.model, self.wc, self.up, self.weight = model, wc, up, weight
        n, m = wc.shape[0], up.shape[0]
        # rows are written as they are evaluated (``done``); the rest is never read (no up-front fill)
        self.clear = np.empty((len(model.column_bodies), n, m))
        self.done = np.zeros(n, dtype=bool)
        self.passes = 0
        if not lazy:
            self._evaluate(np.arange(n))

    def _evaluate(self, rows: NDArray[np.int64]) -> None:
        rows = rows[~self.done[rows]]
        if rows.size:
            self.clear[:, rows] = column_clearance(self.model, self.wc[rows][:, None], self.up[None])
            self.done[rows] = True

    def penalty(self) -> FloatArray:
        """Node penalty of the evaluated rows (0 elsewhere), ``(n_stages, M)``."""
        out = np.zeros(self.clear.shape[1:])
        if self.done.any():
            out[self.done] = clearance_cost(self.model.column_bodies, self.clear[:, self.done], self.weight)
        return out

    def route(self, dp: Callable[[FloatArray], R | None], psi_index: Callable[[R], NDArray[np.int64]]) -> R | None:
        """Run ``dp(extra node penalty (n_stages, M))`` until its route's nodes are all known; the last route.

        ``psi_index(route)`` gives the route's grid angle index at every stage.
        """
        while True:
            self.passes += 1
            route = dp(self.penalty())
            if route is None:
                return None
            j = psi_index(route)
            fresh = np.flatnonzero(~self.done)
            c = column_clearance(self.model, self.wc[fresh], self.up[j[fresh]])
            close = np.zeros(j.size, dtype=bool)
            for b, body in enumerate(self.model.column_bodies):
                close[fresh[c[b] < body.soft_clearance]] = True
            if not close.any():
                return route
            grow = np.convolve(close.astype(float), np.ones(2 * PAD_STAGES + 1), mode="same") > 0
            self._evaluate(np.flatnonzero(grow))


@dataclass(frozen=True)
class RouteClearance:
    """Clearance along a plan and the collision-blocked nodes the DP saw.

    Attributes:
        bodies: The proxies, tool-rigid first, then the column.
        clear: Clearance of every body at every course sample [m], ``(B, N)`` (a tool-rigid body's:
            measured below its soft threshold and round its minimum, an upper bound elsewhere;
            :func:`check_head`).
        s: Arc length of the samples [m], ``(N,)``.
        mode: ``plan.clearance``.
        stages: The DP stages of the blocked map, ``(n_stages,)``.
        blocked: Nodes below a column body's minimum, ``(n_stages, M)`` (rows not evaluated: False).
        evaluated: Rows of ``blocked`` that were evaluated, ``(n_stages,)``.
        dp_passes: DP runs the lazy evaluation took.
    """

    bodies: tuple[ClearanceBody, ...]
    clear: FloatArray
    s: FloatArray
    mode: str
    stages: NDArray[np.int64]
    blocked: BoolArray
    evaluated: BoolArray
    dp_passes: int

    def report(self) -> dict[str, object]:
        """The ``plan.clearance`` section of report.json: the minimum, where, which body; per body.

        Clearances in mm; ``s_m`` the course arc length; ``below_minimum`` the
        bodies under their hard minimum (empty for a plan the planner made).
        """
        per_body = {}
        for b, body in enumerate(self.bodies):
            i = int(np.argmin(self.clear[b]))
            per_body[body.name] = {
                "min_mm": float(self.clear[b, i] * 1e3),
                "s_m": float(self.s[i]),
                "sample": i,
                "min_allowed_mm": body.min_clearance * 1e3,
                "soft_mm": body.soft_clearance * 1e3,
                # below the soft threshold the sampled minimum is measured; above it the arm's is a lower
                # bound and the head's course minimum is measured too (its values elsewhere are upper bounds)
                "exact": bool(self.clear[b, i] < body.soft_clearance),
            }
        worst = min(per_body, key=lambda k: per_body[k]["min_mm"])
        return {
            "min_clearance_mm": per_body[worst]["min_mm"],
            "body": worst,
            "s_m": per_body[worst]["s_m"],
            "sample": per_body[worst]["sample"],
            "below_minimum": [
                k for k, b in zip(per_body, self.bodies, strict=True) if per_body[k]["min_mm"] < b.min_clearance * 1e3
            ],
            "per_body": per_body,
            "mode": self.mode,
            "dp_passes": self.dp_passes,
            "rows_evaluated": int(self.evaluated.sum()),
            "blocked_nodes": int(self.blocked.sum()),
        }


class ClearancePlan:
    """The planner's clearance: the head check up front, the column guard in the DP, the report after.

    With ``plan.clearance = "off"`` it does nothing (a clearance-blind plan;
    :func:`plan_clearance` measures such a plan afterwards).

    Raises:
        InfeasiblePathError: (on construction) the head collides at some pose.
    """

    def __init__(self, cfg: Config, machine: Machine, course: Course, T_mandrel_tcp: FloatArray, grid: FloatArray):
        self.machine, self.course, self.mode = machine, course, cfg.plan.clearance
        self.weight = cfg.plan.clearance_weight
        self.stages = np.zeros(0, dtype=np.int64)
        self.guard: ColumnGuard | None = None
        self.n_psi = grid.size
        self._last: tuple[FloatArray, FloatArray] | None = None  # (mandrel angles, column clearance) last measured
        if self.mode == "off":
            return
        self.model = clearance_model(machine, SDuct.from_config(cfg.mandrel))
        self.tool = check_head(self.model, course, T_mandrel_tcp)
        self.wc = wrist_centres(machine, T_mandrel_tcp)
        self.up = column_up(machine, grid)

    def route(self, stages: NDArray[np.int64], dp: Callable[[FloatArray], R | None]) -> R | None:
        """The DP's route on these stages with the column's clearance in the node cost.

        ``dp(extra)`` runs the DP with ``extra`` ``(1, n_stages, M)`` added to every slot's node cost.
        """
        self.stages = stages
        if self.mode == "off":
            return dp(np.zeros((1, stages.size, self.n_psi)))
        self.guard = ColumnGuard(self.model, self.wc[stages], self.up, self.weight, lazy=self.mode == "lazy")
        return self.guard.route(lambda extra: dp(extra[None]), lambda r: np.asarray(r.j))  # type: ignore[attr-defined]

    def column_along(self, psi: FloatArray) -> FloatArray:
        """Clearance of the column bodies at mandrel angles ``psi (N,)`` of the course samples [m], ``(B, N)``.

        The last answer is kept: the pace refinement's check of its final path
        and :meth:`along` on the same path measure it once.
        """
        if self._last is not None and np.array_equal(self._last[0], psi):
            return self._last[1]
        column = column_clearance(self.model, self.wc, column_up(self.machine, psi))
        self._last = (np.array(psi, dtype=float), column)
        return column

    def along(self, q: FloatArray) -> RouteClearance | None:
        """Clearance of every body along a joint path ``(N, 7)`` on the course samples (None when off)."""
        if self.mode == "off":
            return None
        column = self.column_along(q[:, 0])
        g = self.guard
        n, m = self.stages.size, self.up.shape[0]
        blocked = np.zeros((n, m), dtype=bool)
        if g is not None:
            for b, body in enumerate(self.model.column_bodies):
                blocked[g.done] |= g.clear[b, g.done] < body.min_clearance
        return RouteClearance(
            bodies=self.model.tool_bodies + self.model.column_bodies,
            clear=np.concatenate([self.tool, column]),
            s=self.course.arc_length,
            mode=self.mode,
            stages=self.stages,
            blocked=blocked,
            evaluated=g.done.copy() if g is not None else np.zeros(n, dtype=bool),
            dp_passes=g.passes if g is not None else 1,
        )


def plan_clearance(cfg: Config, machine: Machine, course: Course, q: FloatArray) -> dict[str, object]:
    """Clearance report of any joint path ``(N, 7)`` on a course (a blind plan, a mink plan), without refusing."""
    model = clearance_model(machine, SDuct.from_config(cfg.mandrel))
    T = np.zeros((course.n_samples, 4, 4))
    T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = course.R_mandrel_tcp, course.p_mandrel_tcp, 1.0
    wc = wrist_centres(machine, T)
    clear = np.concatenate([tool_clearance(model, T), column_clearance(model, wc, column_up(machine, q[:, 0]))])
    n = np.zeros(0, dtype=np.int64)
    empty = np.zeros((0, 0), dtype=bool)
    bodies = model.tool_bodies + model.column_bodies
    return RouteClearance(bodies, clear, course.arc_length, cfg.plan.clearance, n, empty, n.astype(bool), 0).report()


@dataclass(frozen=True)
class BlockedMap:
    """Where the arm column is under a body's minimum, on a coarse (pose x psi) grid, for the manifold map.

    Attributes:
        s: Arc length of the rows [m], ``(n,)``.
        psi: Mandrel angle of the columns [rad], ``(m,)``.
        blocked: Some column body under its minimum, ``(n, m)``.
    """

    s: FloatArray
    psi: FloatArray
    blocked: BoolArray


def blocked_map(cfg: Config, machine: Machine, course: Course, rows: int = 48, cols: int = 360) -> BlockedMap:
    """The collision-blocked nodes of a course on ``rows`` poses x ``cols`` mandrel angles (every slot alike)."""
    model = clearance_model(machine, SDuct.from_config(cfg.mandrel))
    idx = np.unique(np.linspace(0, course.n_samples - 1, min(rows, course.n_samples)).round().astype(np.int64))
    T = np.zeros((idx.size, 4, 4))
    T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = course.R_mandrel_tcp[idx], course.p_mandrel_tcp[idx], 1.0
    psi = np.linspace(-math.pi, math.pi, cols, endpoint=False)
    clear = column_clearance(model, wrist_centres(machine, T)[:, None], column_up(machine, psi)[None])
    blocked = np.zeros(clear.shape[1:], dtype=bool)
    for b, body in enumerate(model.column_bodies):
        blocked |= clear[b] < body.min_clearance
    return BlockedMap(course.arc_length[idx], psi, blocked)
