"""Transits between courses: retract, a synchronised joint move, approach, settle.

A transit starts where one course's lay-up ends and stops where the next one's
begins (DESIGN.md section 7):

1. retract: back off ``sim.approach_m`` along -z_T (linear axes only,
   minimum-jerk, ``sim.approach_time_s``);
2. transit: a straight joint-space move to the next course's approach pose,
   every joint on one normalised trapezoidal profile (synchronised) whose
   peak rate and acceleration are the largest that keep every joint inside
   ``plan.limit_fraction`` of its limits: the time-optimal synchronised move;
3. approach: the mirror of the retract onto the next course's first pose;
4. settle: hold in contact for ``sim.settle_time_s``.

Clearance (the collision issue's head-and-arm model, :mod:`afpsim.proxies`):
every sample of the joint move is checked for every body against what turns
with the mandrel (the analytic S-duct and its axle stubs):

- the roller, a sphere round its centre (radius ``hypot(r, w/2)``), against
  ``part.clearance_m``;
- the tool-rigid bodies (nose, head body, wrist3 housing, the wrist2
  housing's sphere), :func:`afpsim.proxies.tool_clearance`, each against its
  own ``head.*_min_clearance_m``;
- the column (wrist1 housing, ram) up world z from the wrist centre at the
  sample's mandrel angle, :func:`afpsim.proxies.column_clearance`, against
  ``head.wrist_min_clearance_m`` / ``head.ram_min_clearance_m``.

A sample is clear when every body is at or above its own minimum. A move with
a sample that is not goes by a safe retract instead: up along the tool axis
until the roller is outside the part's swept radius about the mandrel axis
plus the clearance, the ram raised until every leg is clear, across, and
down. The check is pure and vectorised over the samples of a move.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from afpsim.contracts import PART_PHASES
from afpsim.kinematics import T_mandrel_tcp
from afpsim.machine import Machine
from afpsim.mandrel import SDuct
from afpsim.proxies import ClearanceModel, clearance_model, column_clearance, column_up, tool_clearance, wrist_centres

FloatArray = NDArray[np.float64]

PHASES = PART_PHASES
"""Phase names of the part program (DESIGN.md section 7)."""
CHECK_SAMPLES = 48
"""Samples of a joint move checked for clearance."""
ROLLER = "roller"
"""Name of the roller in the transit clearance (the other bodies are named as in the MJCF)."""


def standoff_direction(machine: Machine, q: FloatArray) -> FloatArray:
    """Change of the linear axes (x, y, z) per metre of stand-off along -z_T at joint vector q, ``(7,)``.

    The three linear axes translate the wrist without turning it, so backing
    the head off along its tool axis is a fixed linear map of x, y, z.
    """
    T = T_mandrel_tcp(machine, np.vstack([q, q + np.eye(7)[1:4]]))
    A = (T[1:, :3, 3] - T[0, :3, 3]).T  # columns: TCP motion per unit of x, y, z (exact: prismatic)
    out = np.zeros(7)
    out[1:4] = np.linalg.solve(A, -T[0, :3, 2])
    return out


def reachable_standoff(machine: Machine, q: FloatArray, wanted: float) -> float:
    """The largest stand-off up to ``wanted`` [m] that backs off from joint vector q inside every range."""
    u = standoff_direction(machine, q)
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(u > 0.0, (machine.upper - q) / u, np.where(u < 0.0, (machine.lower - q) / u, np.inf))
    return float(min(wanted, np.min(room)))


def min_jerk(u: FloatArray) -> FloatArray:
    """The minimum-jerk blend 10u^3 - 15u^4 + 6u^5 on [0, 1] (clipped outside)."""
    u = np.clip(u, 0.0, 1.0)
    out: FloatArray = u**3 * (10.0 - 15.0 * u + 6.0 * u * u)
    return out


# ---------------------------------------------------------- synchronised move
def _profile(dq: FloatArray, v_max: FloatArray, a_max: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Peak normalised rate V [1/s], acceleration A [1/s^2] and duration [s] of moves ``dq (..., 7)``."""
    ad = np.abs(dq)
    with np.errstate(divide="ignore"):
        V = np.min(np.where(ad > 0.0, v_max / ad, np.inf), axis=-1)
        A = np.min(np.where(ad > 0.0, a_max / ad, np.inf), axis=-1)
    still = ~np.isfinite(V)
    V, A = np.where(still, 1.0, V), np.where(still, 1.0, A)
    triangle = V * V / A >= 1.0  # the peak rate is never reached over the unit distance
    T = np.where(triangle, 2.0 * np.sqrt(1.0 / A), 1.0 / V + V / A)
    V = np.where(triangle, np.sqrt(A), V)
    return V, A, np.where(still, 0.0, T)


def move_time(q_from: FloatArray, q_to: FloatArray, v_max: FloatArray, a_max: FloatArray) -> FloatArray:
    """Time of the time-optimal synchronised straight joint move [s], ``(...)`` for ``(..., 7)`` ends."""
    return _profile(np.asarray(q_to) - np.asarray(q_from), v_max, a_max)[2]


def sample_move(
    q_from: FloatArray, q_to: FloatArray, v_max: FloatArray, a_max: FloatArray, t: FloatArray
) -> FloatArray:
    """Joint vectors ``(K, 7)`` of the synchronised move at times t in [0, duration] [s]."""
    dq = q_to - q_from
    V, A, T = (float(x) for x in _profile(dq, v_max, a_max))
    if T == 0.0:
        return np.tile(q_from, (len(t), 1))
    ta = V / A
    tt = np.clip(t, 0.0, T)
    u = np.where(
        tt < ta,
        0.5 * A * tt**2,
        np.where(tt > T - ta, 1.0 - 0.5 * A * (T - tt) ** 2, 0.5 * A * ta**2 + V * (tt - ta)),
    )
    out: FloatArray = q_from + u[:, None] * dq
    return out


# ---------------------------------------------------------------- clearance
@dataclass(frozen=True)
class PartEnvelope:
    """The analytic part for clearance checks: circles of the sections, the swept radius, the body proxies.

    Attributes:
        centre: Section centres in M [m], ``(K, 3)``.
        tangent: Unit centreline tangents (section normals), ``(K, 3)``.
        radius: Section radii [m], ``(K,)``.
        swept_radius: Largest distance of the surface from the rotation axis (x of M) [m].
        duct: The part.
        model: The head and arm proxies of the machine against it (built from
            the machine on each check when None: pass ``machine`` to :meth:`of`).
    """

    centre: FloatArray
    tangent: FloatArray
    radius: FloatArray
    swept_radius: float
    duct: SDuct
    model: ClearanceModel | None = None

    @classmethod
    def of(cls, duct: SDuct, sections: int = 400, machine: Machine | None = None) -> PartEnvelope:
        s = np.linspace(0.0, duct.length_m, sections)
        c = duct.centreline(s)
        dz = np.gradient(c[:, 2], s)
        t = np.stack([np.ones_like(s), np.zeros_like(s), dz], axis=1)
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        r = duct.radius(s)
        model = clearance_model(machine, duct) if machine is not None else None
        return cls(c, t, r, float(np.max(np.hypot(c[:, 1], c[:, 2]) + r)), duct, model)

    def proxies(self, machine: Machine) -> ClearanceModel:
        """The head and arm proxies (:func:`afpsim.proxies.clearance_model`)."""
        return self.model if self.model is not None else clearance_model(machine, self.duct)

    def distance(self, p_mandrel: FloatArray) -> FloatArray:
        """Distance of points ``(n, 3)`` in M from the part's surface [m], negative inside, ``(n,)``.

        The nearest section circle; beyond the ends, the distance to the end rim.
        """
        rel = p_mandrel[:, None, :] - self.centre[None]  # (n, K, 3)
        a = np.einsum("nki,ki->nk", rel, self.tangent)
        rho = np.linalg.norm(rel - a[..., None] * self.tangent[None], axis=-1)
        d = np.hypot(a, rho - self.radius[None])
        k = np.argmin(d, axis=1)
        n = np.arange(len(k))
        inside = (rho[n, k] < self.radius[k]) & (np.abs(a[n, k]) < 1e-2)
        out: FloatArray = np.where(inside, -d[n, k], d[n, k])
        return out


def roller_centres(machine: Machine, q: FloatArray) -> FloatArray:
    """Roller centres in M [m], ``(n, 3)``: the roller radius out from the nip along -z_T."""
    T = T_mandrel_tcp(machine, q)
    out: FloatArray = T[:, :3, 3] - machine.tool.roller_radius * T[:, :3, 2]
    return out


def roller_reach(machine: Machine) -> float:
    """Radius of the sphere round the roller centre that holds the roller [m]."""
    return math.hypot(machine.tool.roller_radius, 0.5 * machine.tool.roller_width)


@dataclass(frozen=True)
class MoveClearance:
    """Least clearance of every body over a joint move, and each body's minimum.

    Attributes:
        bodies: Body names: the roller, the tool-rigid bodies, the column.
        clearance_m: Least clearance of each body over the move's samples [m], ``(B,)``.
        minimum_m: Each body's minimum [m], ``(B,)``: ``part.clearance_m`` for
            the roller, ``head.*_min_clearance_m`` for the others.
    """

    bodies: tuple[str, ...]
    clearance_m: FloatArray
    minimum_m: FloatArray

    @property
    def margin_m(self) -> float:
        """Least excess of a body's clearance over its minimum [m]: clear when >= 0."""
        return float(np.min(self.clearance_m - self.minimum_m))

    @property
    def clear(self) -> bool:
        return self.margin_m >= 0.0

    @property
    def least(self) -> tuple[str, float]:
        """The body nearest the part and its clearance [m]."""
        b = int(np.argmin(self.clearance_m))
        return self.bodies[b], float(self.clearance_m[b])

    @property
    def critical(self) -> str:
        """The body with the least margin over its own minimum."""
        return self.bodies[int(np.argmin(self.clearance_m - self.minimum_m))]

    @staticmethod
    def worst(moves: list[MoveClearance]) -> MoveClearance:
        """Body by body, the least clearance over several legs."""
        return MoveClearance(moves[0].bodies, np.min([m.clearance_m for m in moves], axis=0), moves[0].minimum_m)


def pose_clearance(machine: Machine, envelope: PartEnvelope, q: FloatArray, roller_min: float) -> MoveClearance:
    """Clearance of every body at joint vectors ``(K, 7)``: ``clearance_m`` is ``(B, K)`` here [m].

    The roller sphere against the section circles; the tool-rigid bodies and
    the column (at each sample's mandrel angle) against the part and its axle
    stubs (:mod:`afpsim.proxies`). Vectorised over the samples.
    """
    model = envelope.proxies(machine)
    T = T_mandrel_tcp(machine, q)
    roller = envelope.distance(roller_centres(machine, q)) - roller_reach(machine)
    tool = tool_clearance(model, T, stride=1)
    column = column_clearance(model, wrist_centres(machine, T), column_up(machine, q[:, 0]))
    bodies = (ROLLER, *(b.name for b in model.tool_bodies), *(b.name for b in model.column_bodies))
    minimum = np.array([roller_min, *(b.min_clearance for b in model.tool_bodies + model.column_bodies)])
    return MoveClearance(bodies, np.vstack([roller[None], tool, column]), minimum)


def move_clearance(
    machine: Machine,
    envelope: PartEnvelope,
    q_from: FloatArray,
    q_to: FloatArray,
    v_max: FloatArray,
    a_max: FloatArray,
    roller_min: float = 0.0,
) -> MoveClearance:
    """Least clearance of every body (roller, head, arm) over a synchronised move, on ``CHECK_SAMPLES`` samples.

    ``roller_min``: the roller's minimum (``part.clearance_m``); the other
    bodies' are the machine file's ``[head]`` minima.
    """
    T = float(move_time(q_from, q_to, v_max, a_max))
    q = sample_move(q_from, q_to, v_max, a_max, np.linspace(0.0, T, CHECK_SAMPLES))
    c = pose_clearance(machine, envelope, q, roller_min)
    return MoveClearance(c.bodies, np.min(c.clearance_m, axis=1), c.minimum_m)


# ------------------------------------------------------------------ transits
@dataclass(frozen=True)
class TransitLimits:
    """What a transit is planned against.

    Attributes:
        v_max, a_max: Joint velocity and acceleration limits used [rad or m /s, /s^2], ``(7,)``.
        standoff_m: Retract and approach stand-off along the tool axis [m].
        approach_time_s: Duration of the retract and of the approach [s].
        settle_time_s: Hold in contact before lay-up [s].
        clearance_m: Least roller-part gap on a joint move [m] (the other
            bodies keep their ``head.*_min_clearance_m``).
        continuous: The mandrel turns without limits (transits take its shortest way round).
    """

    v_max: FloatArray
    a_max: FloatArray
    standoff_m: float
    approach_time_s: float
    settle_time_s: float
    clearance_m: float
    continuous: bool


@dataclass(frozen=True)
class Transit:
    """Everything between the end of one lay-up and the start of the next.

    Attributes:
        q_from: Joints where the lay-up ends, ``(7,)``.
        q_to: Joints where the next lay-up starts, the mandrel moved by ``turns`` whole turns, ``(7,)``.
        turns: Whole mandrel turns added to the next lay-up so that the transit takes the short way.
        standoffs: Retract and approach stand-off [m].
        waypoints: Corners of the joint move ``(k, 7)``: retract pose, (safe poses,) approach pose.
        safe: The move goes by the safe retract (the direct one took a body below its minimum).
        clearance_m: Least clearance of any body (roller, head, arm) over the joint move [m].
        clearance_body: The body that has it.
        margin_m: Least excess of a body's clearance over its own minimum [m] (>= 0: clear).
        body_clearances_m: Every body's least clearance over the joint move [m], by name.
        move_times_s: Duration of each leg of the joint move [s].
        approach_time_s, settle_time_s: As in :class:`TransitLimits`.
    """

    q_from: FloatArray
    q_to: FloatArray
    turns: int
    standoffs: tuple[float, float]
    waypoints: FloatArray
    safe: bool
    clearance_m: float
    clearance_body: str
    margin_m: float
    body_clearances_m: dict[str, float]
    move_times_s: tuple[float, ...]
    approach_time_s: float
    settle_time_s: float

    @property
    def move_time_s(self) -> float:
        return float(sum(self.move_times_s))

    @property
    def duration(self) -> float:
        """Retract + joint move + approach + settle [s]."""
        return 2.0 * self.approach_time_s + self.move_time_s + self.settle_time_s


def mandrel_turns(q_from: FloatArray, q_to: FloatArray, continuous: bool) -> int:
    """Whole turns to add to ``q_to``'s mandrel so the move takes the short way (0 for a limited mandrel)."""
    return int(np.rint((q_from[0] - q_to[0]) / (2.0 * math.pi))) if continuous else 0


def _safe_standoff(machine: Machine, q: FloatArray, envelope: PartEnvelope, clearance: float) -> float:
    """Stand-off along -z_T [m] that puts the roller outside the part's swept radius plus the clearance."""
    room = reachable_standoff(machine, q, 2.0)
    d = np.linspace(0.0, room, 101)
    u = standoff_direction(machine, q)
    c = roller_centres(machine, q[None] + d[:, None] * u[None])
    need = envelope.swept_radius + clearance + roller_reach(machine)
    ok = np.flatnonzero(np.hypot(c[:, 1], c[:, 2]) >= need)
    return float(d[ok[0]]) if ok.size else float(room)


def _raised(
    machine: Machine, envelope: PartEnvelope, corners: list[FloatArray], v: FloatArray, a: FloatArray, clearance: float
) -> tuple[MoveClearance, list[FloatArray]]:
    """Raise the ram at the two middle corners (world up) until every leg keeps every body clear, or the range ends.

    A straight joint move between two poses outside the swept radius is a
    chord and may dip inside it; going over the top clears it. The best try
    (largest margin) when none is clear.
    """
    best: tuple[MoveClearance, list[FloatArray]] | None = None
    lo = machine.lower[3]
    for k in range(41):
        mid = [c.copy() for c in corners[1:3]]
        for c in mid:
            c[3] = max(c[3] - 0.05 * k, lo)
        trial = [corners[0], *mid, corners[3]]
        gap = MoveClearance.worst(
            [
                move_clearance(machine, envelope, p, n, v, a, clearance)
                for p, n in zip(trial[:-1], trial[1:], strict=True)
            ]
        )
        if best is None or gap.margin_m > best[0].margin_m:
            best = (gap, trial)
        if gap.clear or all(c[3] <= lo for c in mid):
            break
    assert best is not None
    return best


def plan_transit(
    machine: Machine, envelope: PartEnvelope, q_from: FloatArray, q_to: FloatArray, limits: TransitLimits
) -> Transit:
    """Retract from ``q_from``, move, approach and settle onto ``q_to`` (both lay-up poses ``(7,)``)."""
    turns = mandrel_turns(q_from, q_to, limits.continuous)
    q_to = q_to.copy()
    q_to[0] += 2.0 * math.pi * turns
    d_from = reachable_standoff(machine, q_from, limits.standoff_m)
    d_to = reachable_standoff(machine, q_to, limits.standoff_m)
    u_from, u_to = standoff_direction(machine, q_from), standoff_direction(machine, q_to)
    q_ret, q_app = q_from + d_from * u_from, q_to + d_to * u_to  # as standoff_pose
    v, a = limits.v_max, limits.a_max
    gap = move_clearance(machine, envelope, q_ret, q_app, v, a, limits.clearance_m)
    corners = [q_ret, q_app]
    safe = not gap.clear
    if safe:
        lift_from = _safe_standoff(machine, q_from, envelope, limits.clearance_m)
        lift_to = _safe_standoff(machine, q_to, envelope, limits.clearance_m)
        up_from, up_to = q_from + max(lift_from, d_from) * u_from, q_to + max(lift_to, d_to) * u_to
        gap, corners = _raised(machine, envelope, [q_ret, up_from, up_to, q_app], v, a, limits.clearance_m)
    times = tuple(float(move_time(p, n, v, a)) for p, n in zip(corners[:-1], corners[1:], strict=True))
    body, least = gap.least
    return Transit(
        q_from,
        q_to,
        turns,
        (d_from, d_to),
        np.array(corners),
        safe,
        least,
        body,
        gap.margin_m,
        {n: float(c) for n, c in zip(gap.bodies, gap.clearance_m, strict=True)},
        times,
        limits.approach_time_s,
        limits.settle_time_s,
    )


def standoff_pose(machine: Machine, q: FloatArray, standoff_m: float) -> FloatArray:
    """The joints ``(7,)`` backed off from lay-up pose q along -z_T by ``standoff_m`` (or what the ranges allow)."""
    out: FloatArray = q + reachable_standoff(machine, q, standoff_m) * standoff_direction(machine, q)
    return out


def direct_transit_time(q_ret: FloatArray, q_app: FloatArray, limits: TransitLimits) -> FloatArray:
    """Transit time [s] of direct moves between retract and approach poses ``(..., 7)`` (broadcast).

    The mandrel takes its short way round when it is continuous; whether the
    move keeps clear of the part is :func:`plan_transit`'s to check.
    """
    dq = np.asarray(q_app, dtype=float) - np.asarray(q_ret, dtype=float)
    if limits.continuous:
        dq[..., 0] -= 2.0 * math.pi * np.rint(dq[..., 0] / (2.0 * math.pi))
    T = _profile(dq, limits.v_max, limits.a_max)[2]
    out: FloatArray = T + 2.0 * limits.approach_time_s + limits.settle_time_s
    return out
