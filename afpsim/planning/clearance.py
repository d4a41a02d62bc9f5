"""Machine-part clearance in the planner: a per-pose check of the head and a node mask for the arm.

Two checks (see :mod:`afpsim.clearance` for the geometry):

1. :func:`check_head`: the bodies rigid to the tool frame (nose, head body,
   wrist2/wrist3 housings) have one clearance per course pose, so no route can
   help them; a pose below a body's minimum makes the course infeasible
   (:class:`InfeasiblePathError` naming the interval and the body).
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

from afpsim.cell import nose_rotation
from afpsim.clearance import ClearanceBody, box_surface_points, part_distance, segment_points
from afpsim.config import Config
from afpsim.errors import InfeasiblePathError
from afpsim.kinematics import T_world_mandrel
from afpsim.machine import Machine
from afpsim.mandrel import SDuct
from afpsim.paths import Course

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

R = TypeVar("R")

PATCH_CELLS = 2.0
"""Patch size of the head check in sample spacings."""
PAD_STAGES = 8
"""Stages evaluated on either side of a route node that comes too close (lazy mode)."""


@dataclass(frozen=True)
class ClearanceModel:
    """The proxies of a machine against one mandrel.

    Attributes:
        duct: The part.
        tool_bodies: Bodies rigid to T (points in T).
        column_bodies: The wrist1 housing and the ram (points as (0, 0, t) up the column).
        r_bound: Largest distance of the part from the rotation axis [m].
        axle_x: The axle stubs on the rotation axis (M's x axis) span
            ``|x|`` in ``axle_x`` [m], ``(2,)``: from the part's ends to the stocks.
        axle_radius: Their radius [m].
    """

    duct: SDuct
    tool_bodies: tuple[ClearanceBody, ...]
    column_bodies: tuple[ClearanceBody, ...]
    r_bound: float
    axle_x: tuple[float, float]
    axle_radius: float


def solid_distance(model: ClearanceModel, p_mandrel: FloatArray) -> FloatArray:
    """Signed distance from what turns with the mandrel: the part and its axle stubs [m], ``(...)``."""
    p = np.asarray(p_mandrel, dtype=float)
    lo, hi = model.axle_x
    ax = np.abs(p[..., 0])
    along = np.maximum(np.maximum(lo - ax, ax - hi), 0.0)
    axle = np.sqrt(along**2 + p[..., 1] ** 2 + p[..., 2] ** 2) - model.axle_radius
    out: FloatArray = np.minimum(part_distance(model.duct, p), axle)
    return out


def clearance_model(machine: Machine, duct: SDuct) -> ClearanceModel:
    """Proxies from the machine file's ``[head]`` and ``[cell]`` sections."""
    head, cell, h = machine.head, machine.cell, machine.head.sample_spacing
    wc = np.array([0.0, 0.0, -machine.tool.length])  # wrist centre in T
    z7 = machine.tool.R_flange_tool[2, :]  # z7 in T
    tool = (
        ClearanceBody(
            "nose",
            "tool",
            box_surface_points(head.nose_lo, head.nose_hi, h, "underside") @ nose_rotation(head.nose_pitch).T,
            0.0,
            head.nose_min_clearance,
            head.nose_soft_clearance,
            h,
        ),
        ClearanceBody(
            "head_body",
            "tool",
            box_surface_points(head.body_lo, head.body_hi, 2.0 * h, "lower"),
            0.0,
            head.body_min_clearance,
            head.body_soft_clearance,
            2.0 * h,
        ),
        ClearanceBody(
            "wrist3_housing",
            "tool",
            segment_points(wc, wc + cell.wrist3_length * z7, h),
            cell.wrist3_radius,
            head.wrist_min_clearance,
            head.wrist_soft_clearance,
            h,
        ),
        ClearanceBody(
            "wrist2_housing",
            "tool",
            wc[None, :],
            math.hypot(cell.wrist2_radius, cell.wrist2_half_length),
            head.wrist_min_clearance,
            head.wrist_soft_clearance,
            0.0,
        ),
    )
    c = machine.joints[4].d
    column = (
        ClearanceBody(
            "wrist1_housing",
            "ram",
            segment_points([0, 0, cell.wrist1_gap], [0, 0, c], h),
            cell.wrist1_radius,
            head.wrist_min_clearance,
            head.wrist_soft_clearance,
            h,
        ),
        ClearanceBody(
            "ram_housing",
            "ram",
            segment_points([0, 0, c], [0, 0, c + cell.ram_length], h),
            math.sqrt(2.0) * cell.ram_half_section,
            head.ram_min_clearance,
            head.ram_soft_clearance,
            h,
        ),
    )
    s = np.linspace(0.0, duct.length_m, 401)
    r_bound = float(np.max(np.linalg.norm(duct.centreline(s)[:, 1:], axis=1) + duct.radius(s)))
    half = 0.5 * duct.length_m
    axle_x = (half, half + cell.stock_offset - cell.stock_half_size[0])
    return ClearanceModel(duct, tool, column, r_bound, axle_x, cell.axle_radius)


def tool_clearance(model: ClearanceModel, T_mandrel_tcp: FloatArray, stride: int = 5) -> FloatArray:
    """Clearance of every tool-rigid body at every pose [m], ``(n_bodies, N)``.

    Measured at every ``stride``-th pose (and the last), then at every pose
    round each body's smallest, linear in between: the course's samples are
    2 mm apart by default, and a clearance follows the part's curvature,
    which changes over tens of millimetres, not from one 10 mm step to the next.
    """
    T = np.asarray(T_mandrel_tcp, dtype=float)
    n = T.shape[0]
    idx = np.unique(np.append(np.arange(0, n, stride), n - 1))
    coarse = _tool_clearance_at(model, T[idx])
    fine = np.zeros(n, dtype=bool)
    for i in idx[np.argmin(coarse, axis=1)]:
        fine[max(i - stride, 0) : i + stride + 1] = True
    fine[idx] = False
    rows = np.flatnonzero(fine)
    at = np.concatenate([idx, rows])
    order = np.argsort(at)
    values = np.concatenate([coarse, _tool_clearance_at(model, T[rows])], axis=1)[:, order]
    out: FloatArray = np.stack([np.interp(np.arange(n), at[order], v) for v in values])
    return out


def _patches(body: ClearanceBody) -> tuple[NDArray[np.int64], FloatArray, FloatArray]:
    """Patch of every sample, patch centres ``(P, 3)`` and radii ``(P,)`` of a body's samples."""
    cell = np.floor(body.points / (PATCH_CELLS * max(body.spacing, 1e-9))).astype(np.int64)
    _, patch = np.unique(cell, axis=0, return_inverse=True)
    patch = patch.reshape(-1)
    centres = np.array([body.points[patch == k].mean(axis=0) for k in range(patch.max() + 1)])
    radii = np.array([np.linalg.norm(body.points[patch == k] - centres[k], axis=1).max() for k in range(len(centres))])
    return patch, centres, radii


def _tool_clearance_at(model: ClearanceModel, T: FloatArray) -> FloatArray:
    """Sampled minimum clearance of every tool-rigid body at poses ``(n, 4, 4)`` [m], ``(n_bodies, n)``.

    Each body's samples are grouped in patches, and a patch's centre distance
    minus its radius bounds its samples' from below. A patch is measured point
    by point where that bound is under the soft threshold, or under the
    smallest minimum measured so far less a tolerance that grows with the
    distance above the soft threshold (0 at it, at most 10 mm): the minimum is
    exact near the thresholds and within that tolerance above them. One
    distance call per round for all bodies.
    """
    parts = [_patches(body) for body in model.tool_bodies]
    sizes = [len(c) for _, c, _ in parts]
    centres = np.concatenate([c for _, c, _ in parts])
    pc = np.einsum("nij,kj->nki", T[:, :3, :3], centres) + T[:, None, :3, 3]
    bound = solid_distance(model, pc) - np.concatenate([r for _, _, r in parts])
    owner = np.repeat(np.arange(len(sizes)), sizes)
    soft = np.array([b.soft_clearance + b.radius for b in model.tool_bodies])[owner]
    value = np.full_like(bound, np.inf)
    need = bound < soft
    for b in range(len(sizes)):
        cols = np.flatnonzero(owner == b)
        need[np.arange(T.shape[0]), cols[np.argmin(bound[:, cols], axis=1)]] = True
    first = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    while need.any():
        jobs, pts = [], []
        for col in np.flatnonzero(need.any(axis=0)):
            b = int(owner[col])
            patch = parts[b][0]
            rows = np.flatnonzero(need[:, col])
            local = model.tool_bodies[b].points[patch == col - first[b]]
            pts.append((np.einsum("nij,kj->nki", T[rows, :3, :3], local) + T[rows, None, :3, 3]).reshape(-1, 3))
            jobs.append((col, rows, local.shape[0]))
        d = solid_distance(model, np.concatenate(pts))
        at = 0
        for col, rows, k in jobs:
            value[rows, col] = d[at : at + rows.size * k].reshape(rows.size, k).min(axis=1)
            at += rows.size * k
        best = np.stack([value[:, owner == b].min(axis=1) for b in range(len(sizes))], axis=1)[:, owner]
        tol = np.clip(0.25 * (best - soft), 0.0, 0.01)
        need = np.isinf(value) & (bound < best - tol)
    out = np.empty((len(sizes), T.shape[0]))
    for b, body in enumerate(model.tool_bodies):
        out[b] = value[:, owner == b].min(axis=1) - body.radius
    return out


def wrist_centres(machine: Machine, T_mandrel_tcp: FloatArray) -> FloatArray:
    """Wrist centre of every pose in M [m], ``(N, 3)``: ``length`` behind the nip along z_T."""
    T = np.asarray(T_mandrel_tcp, dtype=float)
    out: FloatArray = T[:, :3, 3] - machine.tool.length * T[:, :3, 2]
    return out


def column_up(machine: Machine, psi: FloatArray) -> FloatArray:
    """World +z written in M at mandrel angles psi, ``(M, 3)``: the ram column's direction."""
    R = T_world_mandrel(machine, np.asarray(psi, dtype=float))[..., :3, :3]
    out: FloatArray = np.asarray(R)[..., 2, :]
    return out


def column_clearance(model: ClearanceModel, wc: FloatArray, up: FloatArray) -> FloatArray:
    """Clearance of the column bodies for wrist centres ``(..., 3)`` and directions ``(..., 3)`` [m], ``(B, ...)``.

    ``wc`` and ``up`` broadcast (``wc[:, None]`` with ``up[None]`` gives the
    whole grid). Only the samples within the part's bounding cylinder (plus
    the soft threshold and the body's radius) are measured; a column that
    stays outside gets its distance from that cylinder, a lower bound that is
    already above the soft threshold.
    """
    wc, up = np.broadcast_arrays(np.asarray(wc, float), np.asarray(up, float))
    out = np.empty((len(model.column_bodies), *wc.shape[:-1]))
    for b, body in enumerate(model.column_bodies):
        t = body.points[:, 2]
        p = wc[..., None, :] + t[:, None] * up[..., None, :]  # (..., K, 3)
        r_yz = np.linalg.norm(p[..., 1:], axis=-1)
        near = r_yz < model.r_bound + body.soft_clearance + body.radius + body.spacing
        d = r_yz - model.r_bound  # lower bound outside the cylinder
        if near.any():
            d[near] = solid_distance(model, p[near])
        out[b] = d.min(axis=-1) - body.radius
    return out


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


def _interval(course: Course, i0: int, i1: int) -> str:
    s = course.arc_length
    return f"s = {s[i0]:.3f}..{s[i1]:.3f} m (samples {i0}..{i1})"


def check_head(model: ClearanceModel, course: Course, T_mandrel_tcp: FloatArray) -> FloatArray:
    """Clearance of the tool-rigid bodies along the course ``(B, N)``; refuse a colliding pose.

    Raises:
        InfeasiblePathError: a body is below its minimum at some pose (no
            mandrel angle or slot changes that); names the interval and body.
    """
    clear = tool_clearance(model, T_mandrel_tcp)
    for b, body in enumerate(model.tool_bodies):
        bad = clear[b] < body.min_clearance
        if bad.any():
            i0 = int(np.argmax(bad))
            i1 = i0
            while i1 + 1 < bad.size and bad[i1 + 1]:
                i1 += 1
            worst = i0 + int(np.argmin(clear[b, i0 : i1 + 1]))
            raise InfeasiblePathError(
                f"the head collides with the part for {_interval(course, i0, i1)}: body {body.name!r} "
                f"clearance {clear[b, worst] * 1e3:.1f} mm at s = {course.arc_length[worst]:.3f} m; allowed: >= "
                f"{body.min_clearance * 1e3:g} mm (head.{_key(body.name)}_min_clearance_m); no mandrel angle changes it"
            )
    return clear


def _key(name: str) -> str:
    return {"nose": "nose", "head_body": "body", "ram_housing": "ram"}.get(name, "wrist")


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
        self.clear = np.full((len(model.column_bodies), n, m), np.inf)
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
        return clearance_cost(self.model.column_bodies, self.clear, self.weight)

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
        clear: Clearance of every body at every course sample [m], ``(B, N)``.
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
        """The ``plan.clearance`` section of report.json: the minimum, where, which body; per body."""
        per_body = {}
        for b, body in enumerate(self.bodies):
            i = int(np.argmin(self.clear[b]))
            per_body[body.name] = {
                "min_mm": float(self.clear[b, i] * 1e3),
                "s_m": float(self.s[i]),
                "sample": i,
                "min_allowed_mm": body.min_clearance * 1e3,
                "soft_mm": body.soft_clearance * 1e3,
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

    def along(self, q: FloatArray) -> RouteClearance | None:
        """Clearance of every body along a joint path ``(N, 7)`` on the course samples (None when off)."""
        if self.mode == "off":
            return None
        column = column_clearance(self.model, self.wc, column_up(self.machine, q[:, 0]))
        g = self.guard
        n, m = self.stages.size, self.up.shape[0]
        blocked = np.zeros((n, m), dtype=bool)
        if g is not None:
            for b, body in enumerate(self.model.column_bodies):
                blocked |= g.clear[b] < body.min_clearance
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
