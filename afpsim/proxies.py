"""The body proxies of a machine against one mandrel, and their clearance.

:func:`clearance_model` turns the machine file's ``[head]`` and ``[cell]``
sections into proxies (:class:`afpsim.clearance.ClearanceBody`):

- ``tool``: the bodies rigid to the tool frame T (nose, head body, wrist3
  housing, the wrist2 housing's bounding sphere round the wrist centre). A
  course pose fixes T in M, so they have one clearance per pose whatever the
  route (:func:`tool_clearance`).
- ``ram``: the wrist1 housing and the ram, a column along world z from the
  wrist centre (a capsule round the ram's box). The wrist centre is fixed in M
  per pose; the column's direction in M turns with the mandrel angle psi, so
  its clearance is a function of (pose, psi), the same for every slot
  (:func:`column_clearance`).

What they are measured against turns with the mandrel: the part and its axle
stubs (:func:`solid_distance`).
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from afpsim.cell import nose_rotation
from afpsim.clearance import (
    AxleStubs,
    ClearanceBody,
    box_surface_points,
    part_distance,
    part_distance_bound,
    segment_points,
)
from afpsim.contracts import HEAD_BODY_GEOM, HOUSING_GEOMS, NOSE_GEOM
from afpsim.kinematics import T_world_mandrel
from afpsim.machine import Machine, per_machine
from afpsim.mandrel import SDuct
from afpsim.patches import ToolPatches, frame_rows, place_rows, tool_patches

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class ClearanceModel:
    """The proxies of a machine against one mandrel.

    Attributes:
        duct: The part.
        tool_bodies: Bodies rigid to T (points in T).
        column_bodies: The wrist1 housing and the ram (points as (0, 0, t) up the column).
        r_bound: Largest distance of the part from the rotation axis [m].
        axle: The axle stubs on the rotation axis, from the part's ends to the stocks; their
            ``axis_z`` is where the rotation axis crosses M's z axis [m], Table 1's a0 (0 unless
            the part is mounted off-axis).
        patches: The tool bodies' patches (:func:`tool_patches`; built when None).
    """

    duct: SDuct
    tool_bodies: tuple[ClearanceBody, ...]
    column_bodies: tuple[ClearanceBody, ...]
    r_bound: float
    axle: AxleStubs
    patches: ToolPatches | None = None

    @property
    def axis_z(self) -> float:
        """Where the rotation axis crosses M's z axis [m] (Table 1's a0)."""
        return self.axle.axis_z


def solid_distance(model: ClearanceModel, p_mandrel: FloatArray) -> FloatArray:
    """Signed distance from what turns with the mandrel: the part and its axle stubs [m], ``(...)``."""
    return part_distance(model.duct, p_mandrel, model.axle)


def solid_distance_bound(model: ClearanceModel, p_mandrel: FloatArray) -> FloatArray:
    """A lower bound of :func:`solid_distance` for a third of its work [m], ``(...)`` (:func:`part_distance_bound`)."""
    return part_distance_bound(model.duct, p_mandrel, model.axle)


_MODELS: dict[Hashable, tuple[Machine, ClearanceModel]] = {}
"""The last few models built, by machine (identity) and mandrel: a batch plans many courses on one cell."""


def clearance_model(machine: Machine, duct: SDuct) -> ClearanceModel:
    """Proxies from the machine file's ``[head]`` and ``[cell]`` sections (built once per machine and mandrel)."""
    return per_machine(_MODELS, machine, duct, lambda: _build_model(machine, duct))


def _build_model(machine: Machine, duct: SDuct) -> ClearanceModel:
    head, cell, h = machine.head, machine.cell, machine.head.sample_spacing
    wc = np.array([0.0, 0.0, -machine.tool.length])  # wrist centre in T
    z7 = machine.tool.R_flange_tool[2, :]  # z7 in T
    tool = (
        ClearanceBody(
            NOSE_GEOM,
            "tool",
            box_surface_points(head.nose_lo, head.nose_hi, h, "underside") @ nose_rotation(head.nose_pitch).T,
            0.0,
            head.nose_min_clearance,
            head.nose_soft_clearance,
            h,
        ),
        ClearanceBody(
            HEAD_BODY_GEOM,
            "tool",
            box_surface_points(head.body_lo, head.body_hi, 2.0 * h, "lower"),
            0.0,
            head.body_min_clearance,
            head.body_soft_clearance,
            2.0 * h,
        ),
        ClearanceBody(
            HOUSING_GEOMS[2],
            "tool",
            segment_points(wc, wc + cell.wrist3_length * z7, h),
            cell.wrist3_radius,
            head.wrist_min_clearance,
            head.wrist_soft_clearance,
            h,
        ),
        ClearanceBody(
            HOUSING_GEOMS[1],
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
            HOUSING_GEOMS[0],
            "ram",
            segment_points([0, 0, cell.wrist1_gap], [0, 0, c], h),
            cell.wrist1_radius,
            head.wrist_min_clearance,
            head.wrist_soft_clearance,
            h,
        ),
        ClearanceBody(
            HOUSING_GEOMS[3],
            "ram",
            segment_points([0, 0, c], [0, 0, c + cell.ram_length], h),
            math.sqrt(2.0) * cell.ram_half_section,
            head.ram_min_clearance,
            head.ram_soft_clearance,
            h,
        ),
    )
    s = np.linspace(0.0, duct.length_m, 401)
    a0 = machine.joints[0].a_prev
    r_bound = float(np.max(np.hypot(duct.centreline(s)[:, 1], duct.centreline(s)[:, 2] - a0) + duct.radius(s)))
    half = 0.5 * duct.length_m
    axle = AxleStubs(half + cell.axle_gap, half + cell.stock_offset - cell.stock_half_size[0], cell.axle_radius, a0)
    return ClearanceModel(duct, tool, column, r_bound, axle, tool_patches(tool))


def tool_clearance(
    model: ClearanceModel, T_mandrel_tcp: FloatArray, stride: int = 5, exact: bool = False, minimum: bool = False
) -> FloatArray:
    """Clearance of every tool-rigid body at every pose [m], ``(n_bodies, N)``.

    Measured at every ``stride``-th pose (and the last), then, for each body,
    at every pose round its smallest, linear in between: the course's samples
    are 2 mm apart by default, and a clearance follows the part's curvature,
    which changes over tens of millimetres, not from one 10 mm step to the next.
    ``exact`` measures every body's sampled minimum exactly, also far above its
    soft threshold (see :func:`_tool_clearance_at`). ``minimum`` measures only
    what each body's smallest clearance along the course needs: exact below the
    soft threshold, the course minimum exactly (the sampled one, as ``exact``
    finds it), and elsewhere an upper bound (what
    :func:`afpsim.planning.clearance.check_head` reports).
    The poses round every body's smallest are measured in one call (each body
    only round its own).
    """
    T = np.asarray(T_mandrel_tcp, dtype=float)
    n, n_bodies = T.shape[0], len(model.tool_bodies)
    idx = np.unique(np.append(np.arange(0, n, stride), n - 1))
    coarse = _tool_clearance_at(model, T[idx], exact, over_poses=minimum)
    window = np.zeros((n_bodies, n), dtype=bool)
    for b, i in enumerate(idx[np.argmin(coarse, axis=1)]):
        window[b, max(i - stride, 0) : i + stride + 1] = True
    window[:, idx] = False
    rows = np.flatnonzero(window.any(axis=0))
    # only body b is measured round its own minimum; the others are interpolated there
    # with ``minimum`` only what is below the coarse poses' least is measured there (exact, or the coarse least stays)
    ceiling = coarse.min(axis=1) if minimum else None
    fine = (
        _tool_clearance_at(model, T[rows], exact, window[:, rows].T, minimum, ceiling) if rows.size else coarse[:, :0]
    )
    out = np.empty((n_bodies, n))
    grid = np.arange(n)
    for b in range(n_bodies):
        mine = window[b, rows]
        at = np.concatenate([idx, rows[mine]])
        order = np.argsort(at)
        out[b] = np.interp(grid, at[order], np.concatenate([coarse[b], fine[b, mine]])[order])
    return out


def _tool_clearance_at(
    model: ClearanceModel,
    T: FloatArray,
    exact: bool = False,
    active: NDArray[np.bool_] | None = None,
    over_poses: bool = False,
    ceiling: FloatArray | None = None,
) -> FloatArray:
    """Sampled minimum clearance of every tool-rigid body at poses ``(n, 4, 4)`` [m], ``(n_bodies, n)``.

    ``active`` ``(n, n_bodies)``: measure body b at pose i only where it is
    True (inf elsewhere; default every body everywhere). Each body's samples
    are grouped in patches (:class:`ToolPatches`): a sample is no nearer than
    its patch centre's distance less its offset from the centre (the distance
    is 1-Lipschitz), one call for all patch centres. A sample is measured where
    that bound is under the soft threshold, or under the smallest minimum
    measured so far less a tolerance that grows with the distance above the
    soft threshold (0 at it, at most 10 mm; 0 everywhere with ``exact`` or
    ``over_poses``): the minimum is exact near the thresholds and within that
    tolerance above them (the first round also measures every body's
    least-bounded sample at every pose). One distance call per round for all
    bodies. ``over_poses`` takes "the smallest minimum so far" over all the
    poses instead of per pose: a pose whose samples' bounds stay above the
    body's smallest clearance at any pose keeps an upper bound, measured on
    its samples under the soft threshold and its least-bounded one; the
    minimum over the poses is exact. There the patch centres get the cheap
    :func:`solid_distance_bound` (a third of the work, within about a
    millimetre), and so does every sample before it is measured.
    ``ceiling`` ``(n_bodies,)``: clearances known elsewhere (the coarse poses'
    least): only samples that may be below them are measured beyond the
    least-bounded one and those under the soft threshold.
    """
    tp = model.patches if model.patches is not None else tool_patches(model.tool_bodies)
    n, n_bodies, K = T.shape[0], len(model.tool_bodies), tp.points.shape[0]
    rows = frame_rows(T)
    on = np.ones((n, n_bodies), dtype=bool) if active is None else active
    r, c = np.nonzero(on[:, tp.owner])
    centre = np.full((n, tp.owner.size), np.inf)
    # the course minimum (``over_poses``) bounds first, cheaply; per pose the centres' own distances prune best
    centre[r, c] = (solid_distance_bound if over_poses else solid_distance)(model, place_rows(rows, r, tp.centres[c]))
    owner = tp.owner[tp.patch]  # body of every sample
    bound = np.ascontiguousarray(centre[:, tp.patch] - tp.offset)  # lower bound of every sample's distance, (n, K)
    flat_bound = bound.reshape(-1)  # (pose, sample) pairs below are flat indices pose * K + sample
    radius = np.array([b.radius for b in model.tool_bodies])
    soft = np.array([b.soft_clearance for b in model.tool_bodies]) + radius
    value = np.full(n * K, np.inf)
    least = np.full((n, n_bodies), np.inf)
    refined = np.zeros(n * K, dtype=bool)
    threshold = np.broadcast_to(soft[owner], bound.shape)
    need = np.flatnonzero(bound < threshold)
    forced = []  # every body's least-bounded sample at every pose it is measured at
    for b in range(n_bodies):
        i = np.flatnonzero(on[:, b])
        lo = tp.body_start[b]
        forced.append(i * K + lo + np.argmin(bound[i, lo : lo + np.count_nonzero(owner == b)], axis=1))
    while True:
        fresh = need[~refined[need]] if over_poses else need[:0]  # the sample's own bound first
        if fresh.size:
            r = fresh // K
            lb = solid_distance_bound(model, place_rows(rows, r, tp.points[fresh - r * K]))
            np.maximum(flat_bound[fresh], lb, out=lb)
            flat_bound[fresh] = lb
            refined[fresh] = True
            need = need[flat_bound[need] < np.broadcast_to(threshold, bound.shape).reshape(-1)[need]]
        if forced:
            need = np.union1d(need, np.concatenate(forced))
            forced = []
        if not need.size:
            break
        r = need // K
        value[need] = solid_distance(model, place_rows(rows, r, tp.points[need - r * K]))
        least = np.minimum.reduceat(value.reshape(n, K), tp.body_start, axis=1)  # (n, n_bodies)
        best = least.min(axis=0, keepdims=True) if over_poses else least
        if ceiling is not None:  # a minimum known from elsewhere: only what is below it is measured
            best = np.minimum(best, ceiling + radius)
        tol = 0.0 if exact or over_poses else np.clip(0.25 * (best - soft), 0.0, 0.01)
        threshold = (best - tol)[:, owner]
        need = np.flatnonzero(np.isinf(value).reshape(n, K) & (bound < threshold))
    out: FloatArray = least.T - radius[:, None]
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


COLUMN_STRIDE = 4
"""The first round of :func:`column_clearance` measures every this many samples of a column."""


def column_clearance(model: ClearanceModel, wc: FloatArray, up: FloatArray) -> FloatArray:
    """Clearance of the column bodies for wrist centres ``(..., 3)`` and directions ``(..., 3)`` [m], ``(B, ...)``.

    ``wc`` and ``up`` broadcast (``wc[:, None]`` with ``up[None]`` gives the
    whole grid). Only the samples within the part's bounding cylinder (plus
    the soft threshold and the body's radius) are measured; a column that
    stays outside gets its distance from that cylinder, a lower bound that is
    already above the soft threshold. Of the samples within, every
    :data:`COLUMN_STRIDE`-th first, then the others that those do not already
    bound above the column's smallest so far (the distance is 1-Lipschitz
    along the column): the same minimum, fewer distances. One distance call
    per round for both bodies.
    """
    wc, up = np.broadcast_arrays(np.asarray(wc, float), np.asarray(up, float))
    shape = wc.shape[:-1]
    wc, up = wc.reshape(-1, 3), up.reshape(-1, 3)
    bodies = model.column_bodies
    out = np.empty((len(bodies), wc.shape[0]))
    enter = np.zeros(wc.shape[0], dtype=bool)
    for b, body in enumerate(bodies):
        enter |= _column_outside(model, body, wc, up, out[b])
    rows = np.flatnonzero(enter)
    wc, up = wc[rows], up[rows]
    wy, wz = wc[:, 1, None], wc[:, 2, None] - model.axis_z
    uy, uz = up[:, 1, None], up[:, 2, None]
    d, first, rest = [], [], []
    for body in bodies:
        t = body.points[:, 2]
        y, z = wy + t * uy, wz + t * uz  # (m, K): the samples' offsets from the rotation axis
        db = np.sqrt(y * y + z * z)
        db -= model.r_bound  # lower bound outside the cylinder
        r, k = np.nonzero(db < body.soft_clearance + body.radius + body.spacing)
        on = k % COLUMN_STRIDE == 0
        first.append((r[on], k[on]))
        rest.append((r[~on], k[~on]))
        db[r[~on], k[~on]] = np.inf  # measured below, or bounded above the minimum by the first round
        d.append(db)
    _column_round(model, wc, up, d, first)
    todo = []
    for b, body in enumerate(bodies):
        t, (r, k) = body.points[:, 2], rest[b]
        lo = k - k % COLUMN_STRIDE  # the neighbours on either side: measured, or outside the cylinder
        hi = np.minimum(lo + COLUMN_STRIDE, t.size - 1)
        bound = d[b][r, lo] - (t[k] - t[lo])
        past = lo + COLUMN_STRIDE < t.size
        np.maximum(bound, d[b][r, hi] - (t[hi] - t[k]), out=bound, where=past)
        need = bound < d[b].min(axis=1)[r]
        todo.append((r[need], k[need]))
    _column_round(model, wc, up, d, todo)
    for b, body in enumerate(bodies):
        out[b, rows] = d[b].min(axis=1) - body.radius
    return out.reshape(len(bodies), *shape)


def _column_outside(
    model: ClearanceModel, body: ClearanceBody, wc: FloatArray, up: FloatArray, out: FloatArray
) -> BoolArray:
    """Which columns ``(m,)`` may bring a sample of ``body`` into the cylinder where :func:`column_clearance` measures.

    A sample's distance from the rotation axis is convex along the column, so
    its least is at the samples next to the vertex of that parabola: for the
    other columns, ``out`` ``(m,)`` gets their clearance (the cylinder bound
    of those samples, as :func:`column_clearance` writes it).
    """
    t = body.points[:, 2]
    wy, wz = wc[:, 1], wc[:, 2] - model.axis_z
    uy, uz = up[:, 1], up[:, 2]
    u2 = uy * uy + uz * uz
    vertex = -(wy * uy + wz * uz) / np.maximum(u2, 1e-300)
    step = (t[-1] - t[0]) / max(t.size - 1, 1)
    k0 = np.clip(np.floor((vertex - t[0]) / max(step, 1e-300)), 0, t.size - 1).astype(np.int64)
    k = np.clip(k0[:, None] + np.arange(-1, 3), 0, t.size - 1)  # (m, 4) round the vertex
    tk = t[k]
    y, z = wy[:, None] + tk * uy[:, None], wz[:, None] + tk * uz[:, None]
    r_yz = np.sqrt(y * y + z * z)
    least = r_yz.min(axis=1) - model.r_bound
    out[:] = least - body.radius
    return least < body.soft_clearance + body.radius + body.spacing + 1e-9


def _column_round(
    model: ClearanceModel,
    wc: FloatArray,
    up: FloatArray,
    d: list[FloatArray],
    at: list[tuple[NDArray[np.int64], NDArray[np.int64]]],
) -> None:
    """Measure the column samples ``at[b]`` (rows, samples) of every body into ``d[b]`` ``(m, K)``: one call."""
    pts = [wc[r] + body.points[k, 2, None] * up[r] for body, (r, k) in zip(model.column_bodies, at, strict=True)]
    sizes = [p.shape[0] for p in pts]
    if not sum(sizes):
        return
    measured = solid_distance(model, np.concatenate(pts))
    for b, part in enumerate(np.split(measured, np.cumsum(sizes)[:-1])):
        d[b][at[b]] = part
