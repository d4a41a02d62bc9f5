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
every sample of the joint move is checked for every body (the roller, the
tool-rigid bodies, the column) against what turns with the mandrel (the
analytic S-duct and its axle stubs), each against its own minimum
(:mod:`afpsim.planning.transit_clearance`).

A sample is clear when every body is at or above its own minimum. A move with
a sample that is not goes by a safe retract instead: up along the tool axis
until the roller is outside the part's swept radius about the mandrel axis
plus the clearance, the ram raised until every leg is clear, across, and
down. The check is pure and vectorised over the samples of a move
(:mod:`afpsim.planning.transit_clearance`).

The roller's gap is one of the all-body figures, so a move the roller alone
blocks is refused without the rest (:func:`roller_blocked`, a fraction of
the cost): the direct move and every ram height of the safe retract are
screened by it, and only what it passes gets the all-body check; the transit
chosen is the one the all-body check alone would choose.
:func:`transit_bound` prices a transit from the screen alone, a lower bound
of its checked duration, for the sequencer to rank candidates by.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from afpsim.contracts import PART_PHASES
from afpsim.kinematics import T_mandrel_tcp
from afpsim.machine import Machine
from afpsim.planning.transit_clearance import (
    ROLLER,
    MoveClearance,
    PartEnvelope,
    pose_clearance,
    roller_centres,
    roller_reach,
)

FloatArray = NDArray[np.float64]

__all__ = [
    "CHECK_SAMPLES",
    "PHASES",
    "ROLLER",
    "SCREEN_SAMPLES",
    "Standoff",
    "MoveClearance",
    "PartEnvelope",
    "Transit",
    "TransitLimits",
    "direct_transit_time",
    "move_clearance",
    "move_time",
    "plan_transit",
    "pose_clearance",
    "reachable_standoff",
    "roller_blocked",
    "roller_centres",
    "roller_reach",
    "sample_move",
    "standoff_direction",
    "standoff_pose",
    "transit_bound",
]

PHASES = PART_PHASES
"""Phase names of the part program (DESIGN.md section 7)."""
CHECK_SAMPLES = 48
"""Samples of a joint move checked for clearance."""
RAISE_STEP_M = 0.05
"""Ram height added per step of the safe retract [m] (world up at its two middle corners)."""
RAISE_STEPS = 40
"""Steps of the safe retract's ram height tried beyond the first."""

SCREEN_SAMPLES = np.unique(np.r_[np.arange(0, CHECK_SAMPLES, 4), CHECK_SAMPLES - 1])
"""The samples of a move (of the ``CHECK_SAMPLES``) the sequencer's screen looks at: a move the roller
blocks at one of them is one the check refuses, and one it clears there is priced as if clear."""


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
    return _reach(machine, q, standoff_direction(machine, q), wanted)


def _reach(machine: Machine, q: FloatArray, u: FloatArray, wanted: float) -> float:
    """:func:`reachable_standoff` along a known stand-off direction u ``(7,)``."""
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
    u = _progress(np.clip(t, 0.0, T), V, A, T)
    out: FloatArray = q_from + u[:, None] * dq
    return out


def _progress(tt: FloatArray, V: FloatArray | float, A: FloatArray | float, T: FloatArray | float) -> FloatArray:
    """Share of the way [0, 1] at times tt in [0, T] of the trapezoid with peak V and acceleration A (broadcast)."""
    ta = V / A
    out: FloatArray = np.where(
        tt < ta,
        0.5 * A * tt**2,
        np.where(tt > T - ta, 1.0 - 0.5 * A * (T - tt) ** 2, 0.5 * A * ta**2 + V * (tt - ta)),
    )
    return out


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
    c = pose_clearance(machine, envelope, _move_samples(q_from, q_to, v_max, a_max), roller_min)
    return MoveClearance(c.bodies, np.min(c.clearance_m, axis=1), c.minimum_m)


def roller_blocked(
    machine: Machine,
    envelope: PartEnvelope,
    q_from: FloatArray,
    q_to: FloatArray,
    v_max: FloatArray,
    a_max: FloatArray,
    roller_min: float,
) -> bool:
    """Whether the roller alone comes below ``roller_min`` [m] on the move's ``CHECK_SAMPLES`` samples.

    The cheap screen before :func:`move_clearance`: the roller's gap is one
    of the bodies' figures there, computed the same way, so a move it blocks
    is one the all-body check refuses too (it is never taken on this alone
    being clear).
    """
    q = _move_samples(q_from, q_to, v_max, a_max)
    gap = envelope.distance(roller_centres(machine, q)) - roller_reach(machine)
    return bool(np.min(gap) < roller_min)


def _move_samples(q_from: FloatArray, q_to: FloatArray, v_max: FloatArray, a_max: FloatArray) -> FloatArray:
    """The ``CHECK_SAMPLES`` joint vectors ``(K, 7)`` of a synchronised move, evenly in time."""
    T = float(move_time(q_from, q_to, v_max, a_max))
    return sample_move(q_from, q_to, v_max, a_max, np.linspace(0.0, T, CHECK_SAMPLES))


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


def _safe_standoff(machine: Machine, q: FloatArray, u: FloatArray, envelope: PartEnvelope, clearance: float) -> float:
    """Stand-off along -z_T [m] (direction ``u``, :func:`standoff_direction`) that puts the roller outside the
    part's swept radius plus the clearance."""
    room = _reach(machine, q, u, 2.0)
    d = np.linspace(0.0, room, 101)
    c = roller_centres(machine, q[None] + d[:, None] * u[None])
    need = envelope.swept_radius + clearance + roller_reach(machine)
    ok = np.flatnonzero(np.hypot(c[:, 1], c[:, 2]) >= need)
    return float(d[ok[0]]) if ok.size else float(room)


@dataclass(frozen=True)
class _Ends:
    """Where a transit's joint move starts and ends: the mandrel's short way, the stand-offs and their poses."""

    q_from: FloatArray
    q_to: FloatArray
    turns: int
    d_from: float
    d_to: float
    u_from: FloatArray
    u_to: FloatArray

    @property
    def q_ret(self) -> FloatArray:
        out: FloatArray = self.q_from + self.d_from * self.u_from  # as standoff_pose
        return out

    @property
    def q_app(self) -> FloatArray:
        out: FloatArray = self.q_to + self.d_to * self.u_to
        return out


def _ends(machine: Machine, q_from: FloatArray, q_to: FloatArray, limits: TransitLimits) -> _Ends:
    turns = mandrel_turns(q_from, q_to, limits.continuous)
    q_to = q_to.copy()
    q_to[0] += 2.0 * math.pi * turns
    u_from, u_to = standoff_direction(machine, q_from), standoff_direction(machine, q_to)
    d_from, d_to = _reach(machine, q_from, u_from, limits.standoff_m), _reach(machine, q_to, u_to, limits.standoff_m)
    return _Ends(q_from, q_to, turns, d_from, d_to, u_from, u_to)


def _heights(machine: Machine, envelope: PartEnvelope, e: _Ends, clearance: float) -> list[list[FloatArray]]:
    """The safe retract's corners at every ram height tried, lowest first: retract, up, across, down.

    Up along the tool axis until the roller is outside the swept radius, then
    the ram raised (world up) by :data:`RAISE_STEP_M` a step at the two middle corners, up
    to :data:`RAISE_STEPS` steps or until both reach the ram's range.
    """
    lift_from = _safe_standoff(machine, e.q_from, e.u_from, envelope, clearance)
    lift_to = _safe_standoff(machine, e.q_to, e.u_to, envelope, clearance)
    up = [e.q_from + max(lift_from, e.d_from) * e.u_from, e.q_to + max(lift_to, e.d_to) * e.u_to]
    lo = machine.lower[3]
    trials: list[list[FloatArray]] = []
    for k in range(RAISE_STEPS + 1):
        mid = [c.copy() for c in up]
        for c in mid:
            c[3] = max(c[3] - RAISE_STEP_M * k, lo)
        trials.append([e.q_ret, *mid, e.q_app])
        if all(c[3] <= lo for c in mid):
            break
    return trials


def _legs(corners: list[FloatArray]) -> list[tuple[FloatArray, FloatArray]]:
    return list(zip(corners[:-1], corners[1:], strict=True))


def _raised(
    machine: Machine,
    envelope: PartEnvelope,
    trials: list[list[FloatArray]],
    v: FloatArray,
    a: FloatArray,
    clearance: float,
) -> tuple[MoveClearance, list[FloatArray]]:
    """The lowest ram height (:func:`_heights`) whose every leg keeps every body clear; the best margin when none is.

    A straight joint move between two poses outside the swept radius is a
    chord and may dip inside it; going over the top clears it. Each height is
    screened by the roller alone first; only one the roller clears on every
    leg gets the all-body check, so the height taken is the first the
    all-body check clears. When none is clear, every height gets the all-body
    check and the best margin (the lowest of equals) wins.
    """
    checked: dict[int, MoveClearance] = {}

    def check(k: int) -> MoveClearance:
        if k not in checked:
            legs = _legs(trials[k])
            checked[k] = MoveClearance.worst(
                [move_clearance(machine, envelope, p, n, v, a, clearance) for p, n in legs]
            )
        return checked[k]

    for k, trial in enumerate(trials):
        if any(roller_blocked(machine, envelope, p, n, v, a, clearance) for p, n in _legs(trial)):
            continue
        if check(k).clear:
            return checked[k], trial
    best = max(range(len(trials)), key=lambda k: (check(k).margin_m, -k))
    return checked[best], trials[best]


def _duration(limits: TransitLimits, times: tuple[float, ...]) -> float:
    """Retract + joint move legs + approach + settle [s], as :attr:`Transit.duration` sums them."""
    return 2.0 * limits.approach_time_s + float(sum(times)) + limits.settle_time_s


def _leg_times(corners: list[FloatArray], limits: TransitLimits) -> tuple[float, ...]:
    return tuple(float(move_time(p, n, limits.v_max, limits.a_max)) for p, n in _legs(corners))


def plan_transit(
    machine: Machine, envelope: PartEnvelope, q_from: FloatArray, q_to: FloatArray, limits: TransitLimits
) -> Transit:
    """Retract from ``q_from``, move, approach and settle onto ``q_to`` (both lay-up poses ``(7,)``).

    Every body is checked on the joint move taken (the roller screen only
    refuses moves early); its figures are in the transit.
    """
    e = _ends(machine, q_from, q_to, limits)
    v, a, c_min = limits.v_max, limits.a_max, limits.clearance_m
    blocked = roller_blocked(machine, envelope, e.q_ret, e.q_app, v, a, c_min)
    gap = None if blocked else move_clearance(machine, envelope, e.q_ret, e.q_app, v, a, c_min)
    corners = [e.q_ret, e.q_app]
    if gap is None or not gap.clear:
        gap, corners = _raised(machine, envelope, _heights(machine, envelope, e, c_min), v, a, c_min)
    body, least = gap.least
    return Transit(
        q_from,
        e.q_to,
        e.turns,
        (e.d_from, e.d_to),
        np.array(corners),
        len(corners) > 2,
        least,
        body,
        gap.margin_m,
        {n: float(c) for n, c in zip(gap.bodies, gap.clearance_m, strict=True)},
        _leg_times(corners, limits),
        limits.approach_time_s,
        limits.settle_time_s,
    )


@dataclass(frozen=True)
class Standoff:
    """A lay-up pose seen from a transit: its stand-off direction and poses (what a transit needs of either end).

    Attributes:
        q: The lay-up pose ``(7,)``.
        u: Change of the joints per metre of stand-off along -z_T, ``(7,)``.
        d: The stand-off the ranges allow, up to ``sim.approach_m`` [m].
        lift: The safe retract's stand-off [m] (outside the swept radius, at least ``d``).
    """

    q: FloatArray
    u: FloatArray
    d: float
    lift: float

    @classmethod
    def of(cls, machine: Machine, envelope: PartEnvelope, q: FloatArray, limits: TransitLimits) -> Standoff:
        u = standoff_direction(machine, q)
        d = _reach(machine, q, u, limits.standoff_m)
        return cls(q, u, d, max(_safe_standoff(machine, q, u, envelope, limits.clearance_m), d))


def transit_bound(
    machine: Machine, envelope: PartEnvelope, q_from: FloatArray, q_to: FloatArray, limits: TransitLimits
) -> float:
    """A lower bound [s] of ``plan_transit(...).duration`` from the roller screen alone: :func:`transit_bounds`."""
    ends = [Standoff.of(machine, envelope, q, limits) for q in (q_from, q_to)]
    return float(transit_bounds(machine, envelope, ends[:1], ends[1:], limits)[0, 0])


def transit_bounds(
    machine: Machine,
    envelope: PartEnvelope,
    ends: Sequence[Standoff],
    starts: Sequence[Standoff],
    limits: TransitLimits,
) -> FloatArray:
    """Lower bounds [s] of the checked transits from every lay-up end (A) to every start (B), ``(A, B)``.
    The roller alone screens each direct move (no all-body check). Where it
    clears it, the direct move's time (the all-body check may still refuse
    it, and a detour is never faster: it adds legs); where it blocks it, the
    transit goes by the safe retract at one of the heights of :func:`_heights`,
    so the fastest of them bounds it. The roller is looked at on
    :data:`SCREEN_SAMPLES` of the check's samples only (blocked there is
    blocked; clear there is priced as the direct move, still a lower bound).
    Vectorised over the pairs; the figures are :func:`plan_transit`'s up to
    rounding (its stand-offs are taken at the mandrel angle moved by whole turns).
    """
    v, a = limits.v_max, limits.a_max
    q_ret = np.array([e.q + e.d * e.u for e in ends])  # (A, 7), as standoff_pose
    turns = np.zeros((len(ends), len(starts)))
    if limits.continuous:
        turns = np.rint(
            (np.array([e.q[0] for e in ends])[:, None] - np.array([e.q[0] for e in starts])) / (2.0 * math.pi)
        )
    shift = 2.0 * math.pi * turns[..., None] * np.eye(7)[0]  # (A, B, 7)
    q_app = np.array([e.q + e.d * e.u for e in starts])[None] + shift
    dq = q_app - q_ret[:, None]
    V, acc, T = _profile(dq, v, a)
    fixed = 2.0 * limits.approach_time_s
    out: FloatArray = fixed + T + limits.settle_time_s
    # the direct moves' samples as sample_move takes them, the roller's gap on each
    tt = np.linspace(0.0, 1.0, CHECK_SAMPLES)[SCREEN_SAMPLES] * T[..., None]  # (A, B, K)
    Tk = T[..., None]
    u = _progress(tt, V[..., None], acc[..., None], Tk)
    u = np.where(Tk == 0.0, 0.0, u)
    q = q_ret[:, None, None, :] + u[..., None] * dq[:, :, None, :]  # (A, B, K, 7)
    centres = roller_centres(machine, q.reshape(-1, 7))
    gap = np.concatenate([envelope.distance_screen(c) for c in np.array_split(centres, max(1, len(centres) // 4096))])
    gap = gap.reshape(T.shape + (len(SCREEN_SAMPLES),))
    blocked = np.argwhere(gap.min(axis=-1) - roller_reach(machine) < limits.clearance_m)
    if not len(blocked):
        return out
    i, j = blocked[:, 0], blocked[:, 1]
    up_from = np.array([ends[k].q + ends[k].lift * ends[k].u for k in i])  # (P, 7)
    up_to = np.array([starts[k].q + starts[k].lift * starts[k].u for k in j]) + shift[i, j]
    raise_by = RAISE_STEP_M * np.arange(RAISE_STEPS + 1)[:, None]  # (H, 1): every height, past the range the last
    mids = [np.broadcast_to(c, (RAISE_STEPS + 1,) + c.shape).copy() for c in (up_from, up_to)]
    for c in mids:
        c[..., 3] = np.maximum(c[..., 3] - raise_by, machine.lower[3])
    legs = [mids[0] - q_ret[i], mids[1] - mids[0], q_app[i, j] - mids[1]]
    t1, t2, t3 = (_profile(d, v, a)[2] for d in legs)
    out[i, j] = np.min(fixed + (t1 + t2 + t3) + limits.settle_time_s, axis=0)
    return out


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
