"""Where the lay-up blocks go: as few plan waypoints as keep the motion within the chord tolerance.

1. :func:`place_adaptive`: from each block point, the farthest waypoint whose
   straight joint-space chord keeps the TCP within ``tol`` of the course and
   the tool axis within ``angle_tol`` (galloping search, then bisection), the
   chord checked every ``spacing`` of TCP travel; a short remainder before a
   stop is split with the block before it.
2. :func:`place_blocks`: the controller blends every block end at the
   machine's acceleration limits (:mod:`afpsim.output.controller`), and a
   blend cannot be longer than the shorter of its two blocks, so neighbouring
   blocks must not differ much in length where the plan accelerates near the
   limits. The block durations therefore follow the adaptive ones through a
   cone envelope (they change by at most ``slope`` per second), tow events
   laid within the chord tolerance of each other are one block point
   (:func:`merge_events`), each piece between events gets several blocks
   and a smooth warp (:func:`block_times`), the block times are taken
   anywhere on the plan, and the written program (rounded to the profile's
   resolution, times as its feed words give them) is run through the
   controller model and checked densely (:func:`shrink_until_clear`): where
   the motion leaves the tolerance the durations there shrink by 15 %, where
   a blend exceeds a joint's acceleration limit the longer of its blocks
   shrinks, never below the written resolution's floor
   (:func:`resolution_floor`).
3. :func:`place_fixed`: the fixed-interval post it is compared with, every
   n-th waypoint with the largest n that meets the same chord tolerance.

docs/post.md explains why a program always exists above the floor and what
the placement does where it would not.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicHermiteSpline

from afpsim.kinematics import T_mandrel_tcp
from afpsim.machine import Machine
from afpsim.nc_profile import NCProfile
from afpsim.output.chord import CourseReference
from afpsim.output.controller import BlendedMotion
from afpsim.output.nc import inverse_time, round_joints
from afpsim.sim.plan_file import JointTrajectory

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: What one more block weighs against smoother durations across tow events (:func:`piece_counts`): a
#: per-block jump of 1 % costs 1e-4.
BLOCK_COST = 1.0e-5

#: How much longer than the chord search's blocks a piece between tow events may make its blocks.
STRETCH = 1.15


@dataclass(frozen=True)
class Tolerance:
    """Chord tolerances: TCP distance [m], tool-axis angle [rad], check spacing along the TCP path [m]."""

    distance: float
    angle: float
    spacing: float


def chord_deviation(
    ref: CourseReference, machine: Machine, qa: FloatArray, qb: FloatArray, spacing: float
) -> tuple[float, float]:
    """Largest TCP distance [m] and tool-axis angle [rad] from the course along the joint chord qa -> qb."""
    T = T_mandrel_tcp(machine, np.vstack([qa, qb]))
    n = max(int(np.ceil(np.linalg.norm(T[1, :3, 3] - T[0, :3, 3]) / spacing)) + 1, 9)
    u = np.linspace(0.0, 1.0, n)[:, None]
    Tc = T_mandrel_tcp(machine, qa + u * (qb - qa))
    dev = ref.measure(Tc[:, :3, 3], Tc[:, :3, :3])
    return float(dev.distance.max()), float(dev.tool_axis.max())


def _fits(ref: CourseReference, machine: Machine, q: FloatArray, i: int, j: int, tol: Tolerance) -> bool:
    d, a = chord_deviation(ref, machine, q[i], q[j], tol.spacing)
    return d <= tol.distance and a <= tol.angle


def place_adaptive(
    ref: CourseReference, machine: Machine, q: FloatArray, tol: Tolerance, forced: Sequence[int] = ()
) -> IntArray:
    """Indices of the waypoints ``q`` ``(N, 7)`` that become block points (first and last included).

    ``forced``: waypoints that must be block points (tow events, section ends).
    """
    n = len(q)
    must = sorted({0, n - 1, *(int(k) for k in forced)})
    out = [0]
    step = 1
    for last_stop, stop in zip(must[:-1], must[1:], strict=True):
        i = out[-1]
        while i < stop:
            hi = min(i + max(step, 1), stop)
            good = i + 1
            if _fits(ref, machine, q, i, hi, tol):
                good = hi
                while hi < stop:
                    hi = min(i + 2 * (hi - i), stop)
                    if not _fits(ref, machine, q, i, hi, tol):
                        break
                    good = hi
                else:
                    hi = stop + 1
            lo = good
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if _fits(ref, machine, q, i, mid, tol):
                    lo = mid
                else:
                    hi = mid
            step = lo - i
            if lo == stop and i > last_stop and 2 * (stop - i) < i - out[-2]:
                # a short remainder before a stop: two blocks of half the span instead (no short block
                # next to a long one, which the controller's blend between them could not join)
                mid = (out[-2] + stop) // 2
                if _fits(ref, machine, q, out[-2], mid, tol) and _fits(ref, machine, q, mid, stop, tol):
                    out[-1] = mid
            i = lo
            out.append(i)
    return np.array(out, dtype=np.int64)


def place_fixed(ref: CourseReference, machine: Machine, q: FloatArray, tol: Tolerance, start: int) -> IntArray:
    """Every n-th waypoint (and the last), with the largest ``n <= start`` whose chords all meet ``tol``."""
    last = len(q) - 1
    for step in range(max(start, 1), 0, -1):
        index = np.unique(np.append(np.arange(0, last, step), last))
        if all(_fits(ref, machine, q, int(a), int(b), tol) for a, b in zip(index[:-1], index[1:], strict=True)):
            return index
    return np.arange(len(q))


def written_motion(profile: NCProfile, machine: Machine, T: FloatArray, Q: FloatArray) -> BlendedMotion:
    """The controller's motion through block points at times ``T`` ``(n,)`` [s] with joints ``Q`` ``(n, 7)``.

    As the program writes them: joints rounded to the profile's resolution,
    block times as the written feed words give them back.
    """
    durations = np.array([inverse_time(float(d), profile) for d in np.diff(T)])
    T_written = np.concatenate([[0.0], np.cumsum(durations)])
    Q_written = round_joints(profile, machine, Q)
    return BlendedMotion(T_written, Q_written, machine.acceleration_limits, profile.blend_fraction)


def motion_deviation(
    ref: CourseReference, machine: Machine, motion: BlendedMotion, spacing: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The motion sampled so the TCP moves at most ``spacing`` between samples.

    Returns:
        Times on the motion's clock [s], TCP distance from the course [m] and
        tool-axis angle [rad], each ``(K,)``.
    """
    T = T_mandrel_tcp(machine, motion.Q)
    speed = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1) / np.diff(motion.T)
    n = int(np.ceil(motion.duration * max(float(speed.max()), 1e-9) / spacing)) + 1
    t = np.union1d(np.linspace(0.0, motion.duration, max(n, 2)), motion.t_waypoints)
    Ts = T_mandrel_tcp(machine, motion.sample(t)[0])
    dev = ref.measure(Ts[:, :3, 3], Ts[:, :3, :3])
    return t, dev.distance, dev.tool_axis


def block_times(
    fine: FloatArray,
    mids: FloatArray,
    durations: FloatArray,
    slope: float,
    forced: FloatArray | None = None,
    floor: float = 0.0,
    per_piece: FloatArray | None = None,
) -> FloatArray:
    """Block times whose durations follow the smallest of the cones ``durations_k + slope |t - mid_k|``.

    The block density ``1 / D(t)`` is integrated over the fine time grid and
    the block times are its equal-count quantiles, so the last block ends at
    the end and neighbouring blocks differ by about ``slope`` in ratio.
    ``forced`` times inside the span are block points exactly: each piece
    between them gets a whole number of blocks (:func:`piece_counts`: at
    least its density count, chosen so the scale that fits each piece to its
    count changes as little as possible from piece to piece, no block below
    ``floor`` [s] by that choice), and the map from the density count to the
    block index is a monotone cubic (:func:`_warp`) through those breaks, so the
    block durations change smoothly across a forced time. ``per_piece``
    ``(len(inside) + 1,)``: blocks each piece should have at least, as cones
    of ``gap / per_piece`` at the piece's middle (so the durations ramp to them).
    """
    inside = forced_inside(fine, forced)
    if inside.size and per_piece is not None and np.any(per_piece > 1.0):
        edges = np.concatenate([[fine[0]], inside, [fine[-1]]])
        more = per_piece > 1.0
        mids = np.concatenate([mids, 0.5 * (edges[1:] + edges[:-1])[more]])
        durations = np.concatenate([durations, (np.diff(edges) / per_piece)[more]])
    D = np.min(durations[None, :] + slope * np.abs(fine[:, None] - mids[None, :]), axis=1)
    u = np.concatenate([[0.0], np.cumsum(0.5 * (1.0 / D[1:] + 1.0 / D[:-1]) * np.diff(fine))])
    if inside.size == 0:
        n = max(int(np.ceil(u[-1])), 1)
        out: FloatArray = np.interp(np.linspace(0.0, u[-1], n + 1), u, fine)
        return out
    edges = np.concatenate([[fine[0]], inside, [fine[-1]]])
    U = np.concatenate([[0.0], np.interp(inside, fine, u), [u[-1]]])
    N = np.concatenate([[0.0], np.cumsum(piece_counts(np.diff(U), np.diff(edges), floor))])
    index = _warp(U, N)(u)
    out = np.interp(np.arange(int(N[-1]) + 1, dtype=float), index, fine)
    out[N[1:-1].astype(np.int64)] = inside
    out[0], out[-1] = fine[0], fine[-1]
    return smooth_near_forced(out, N[1:-1].astype(np.int64))


def smooth_near_forced(times: FloatArray, at: IntArray, reach: int = 4, rounds: int = 80) -> FloatArray:
    """Block times ``(n,)`` [s] with the durations near the forced block points ``at`` (indices) evened out.

    Each piece between forced points keeps its whole number of blocks and
    its length, so the durations must jump somewhere when neighbouring
    pieces need different ones. Diffusing the log-durations of the blocks
    within ``reach`` of a forced point (and scaling every piece back to its
    length) spreads that jump over them.
    """
    d = np.diff(times)
    if at.size == 0 or d.size < 3:
        return times
    piece = np.searchsorted(at, np.arange(d.size), side="right")
    length = np.bincount(piece, d)
    near = np.zeros(d.size, dtype=bool)
    for k in at:
        near[max(int(k) - reach, 0) : int(k) + reach] = True
    near[[0, -1]] = False
    x = np.log(d)
    for _ in range(rounds):
        x[1:-1] += 0.25 * (x[:-2] - 2.0 * x[1:-1] + x[2:]) * near[1:-1]
        e = np.exp(x)
        x = np.log(e * (length / np.bincount(piece, e))[piece])
    out: FloatArray = np.concatenate([[times[0]], times[0] + np.cumsum(np.exp(x))])
    out[at] = times[at]
    out[-1] = times[-1]
    return out


def _warp(U: FloatArray, N: FloatArray) -> CubicHermiteSpline:
    """A monotone C1 map through the knots ``(U, N)``: at an inner knot the slope is the harmonic mean of the
    secants beside it (Fritsch-Butland, as PCHIP), at the ends the end piece's secant (a long first or last
    piece keeps its blocks even, where PCHIP's one-sided end slope would stretch the first block)."""
    sec = np.diff(N) / np.diff(U)
    slope = np.concatenate([[sec[0]], 2.0 * sec[1:] * sec[:-1] / (sec[1:] + sec[:-1]), [sec[-1]]])
    return CubicHermiteSpline(U, N, slope)


def forced_inside(fine: FloatArray, forced: FloatArray | None) -> FloatArray:
    """The forced times strictly inside the span of ``fine``, sorted."""
    return np.sort(forced[(forced > fine[0]) & (forced < fine[-1])]) if forced is not None else np.zeros(0)


def piece_counts(density: FloatArray, gap: FloatArray, floor: float, spare: int = 4) -> FloatArray:
    """Whole blocks for each piece between forced block points, ``(m,)``.

    Piece i has the density count ``density_i`` and lasts ``gap_i`` [s]; with
    ``n_i`` blocks its durations are the density's scaled by ``c_i = density_i
    / n_i``. A jump of ``c`` from one piece to the next is a jump of the
    block durations at the forced point between them, spread by the warp of
    :func:`block_times` over the fewer blocks of the two pieces; the blend
    there may not take much. The counts (from ``ceil(density_i / STRETCH)``
    (blocks up to :data:`STRETCH` longer than the density's; the check
    shrinks them where that strays) up to ``spare`` more, none making blocks
    shorter than ``floor``) minimise the
    sum of the squared per-block jumps ``(log c_i - log c_i+1) / min(n_i,
    n_i+1)``, plus :data:`BLOCK_COST` per block (dynamic programming).
    """
    lo = np.maximum(np.ceil(density / STRETCH - 1e-9), 1.0)
    if floor > 0.0:
        # no block below the floor by the count (the chord is kept far above it)
        lo = np.minimum(lo, np.maximum(np.floor(gap / floor), 1.0))
    hi = np.maximum(lo, np.minimum(lo + spare, np.floor(gap / floor) if floor > 0.0 else lo + spare))
    options = [np.arange(a, b + 1.0) for a, b in zip(lo, hi, strict=True)]
    cost = BLOCK_COST * options[0]
    back: list[IntArray] = []
    for i in range(1, len(options)):
        prev, here = options[i - 1], options[i]
        jump = np.log(density[i] / here)[:, None] - np.log(density[i - 1] / prev)[None, :]
        total = cost[None, :] + (jump / np.minimum(here[:, None], prev[None, :])) ** 2
        best = np.argmin(total, axis=1)
        cost = total[np.arange(here.size), best] + BLOCK_COST * here
        back.append(best)
    k = int(np.argmin(cost))
    out = np.zeros(len(options))
    for i in range(len(options) - 1, -1, -1):
        out[i] = options[i][k]
        if i:
            k = int(back[i - 1][k])
    return out


def merge_events(
    machine: Machine, t: FloatArray, q: FloatArray, forced: FloatArray, tol: Tolerance, min_gap: float = 0.0
) -> FloatArray:
    """Forced times ``(m,)`` [s] of the plan ``q`` ``(N, 7)`` on ``t`` ``(N,)``, those laid close together merged.

    Events whose nip positions lie within ``2 tol.distance`` of TCP travel
    of the first of their group, or less than ``min_gap`` [s] after it, are
    one block point, at the middle of the group's travel. Tows cut together
    are a few microseconds apart in ``events.csv``, and separate block points
    there would be microsecond blocks; ``min_gap`` is the shortest block the
    written resolution allows within the limits (:func:`resolution_floor`),
    so an event moves by at most half of it.
    """
    if forced.size == 0:
        return forced
    p = T_mandrel_tcp(machine, q)[:, :3, 3]
    travel = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    x = np.sort(forced)
    s = np.interp(x, t, travel)
    groups: list[list[int]] = [[0]]
    for k in range(1, x.size):
        if s[k] - s[groups[-1][0]] <= 2.0 * tol.distance or x[k] - x[groups[-1][0]] < min_gap:
            groups[-1].append(k)
        else:
            groups.append([k])
    out: FloatArray = np.array([
        x[g[0]] if s[g[-1]] == s[g[0]] else float(np.interp(0.5 * (s[g[0]] + s[g[-1]]), s[g], x[g])) for g in groups
    ])  # fmt: skip
    return out


def resolution_floor(profile: NCProfile, machine: Machine, t: FloatArray, q: FloatArray) -> float:
    """The shortest block [s] whose blends the written resolution cannot push past an acceleration limit.

    A blend's acceleration is a second difference of the block points over
    the block time squared; rounding every point to the written step moves
    that difference by up to two steps. Where the plan ``q`` ``(N, 7)`` on
    ``t`` ``(N,)`` uses a share ``rho_j`` of joint j's limit, that error must
    fit in the rest: ``d >= sqrt(2 step_j / ((1 - rho_j) a_j))`` (``1 - rho``
    at least 0.02).
    """
    a = machine.acceleration_limits
    step = 10.0 ** -np.array(profile.decimals(machine), dtype=float) / np.abs(profile.scale(machine))
    if len(t) < 3:
        return 0.0
    h = float(np.median(np.diff(t)))
    rho = np.abs(np.diff(q, 2, axis=0)).max(axis=0) / (h * h * a)
    return float(np.sqrt(2.0 * step / (np.maximum(1.0 - rho, 0.02) * a)).max())


def place_blocks(
    ref: CourseReference,
    machine: Machine,
    profile: NCProfile,
    trajectory: JointTrajectory,
    t: FloatArray,
    q: FloatArray,
    tol: Tolerance,
    slope: float = 0.02,
    max_rounds: int = 40,
    forced: FloatArray | None = None,
    end_caps: tuple[float, float] = (math.inf, math.inf),
) -> tuple[FloatArray, IntArray]:
    """Block times of the lay-up: chord-limited, with smoothly varying durations, checked through the controller.

    Args:
        trajectory: The plan, sampled at any block time.
        t, q: The plan on a fine grid (the control rate) for the chord search, ``(N,)`` and ``(N, 7)``.
        slope: How fast block durations may change (per second of program).
        forced: Times [s] that must be block points (tow events): breaks of
            the block-time quantiles (:func:`block_times`); the check covers them.
            Forced times laid within the chord tolerance of each other, or
            closer in time than the resolution floor, are one block point
            (:func:`merge_events`).
        end_caps: The longest first and last block [s] (where the section meets
            its neighbours, whose blocks the blends there join).

    Returns:
        The block times [s] and the chord-search block points on the grid
        (the unsmoothed adaptive placement).

    Where no placement with every forced time a block point passes, the
    blocks around each forced time go to the floor (equal neighbours, whose
    blends fit by the floor's construction) and each forced time is at its
    nearest block point, at most half a floor (about 2 ms) away: the caller
    measures the shift.

    Raises:
        BlockPlacementError: no placement passes, even with blocks at the
            written resolution's floor (:func:`resolution_floor`).
    """
    linear = place_adaptive(ref, machine, q, tol)
    mids = 0.5 * (t[linear[:-1]] + t[linear[1:]])
    floor = resolution_floor(profile, machine, t, q)
    if forced is not None and forced.size:
        forced = merge_events(machine, t, q, forced, tol, floor)

    def failures(times: FloatArray) -> tuple[FloatArray, BlendedMotion, float]:
        motion = written_motion(profile, machine, times, trajectory.sample(times)[0])
        ts, dist, angle = motion_deviation(ref, machine, motion, 0.5 * tol.spacing)
        share = float(np.maximum(dist / tol.distance, angle / tol.angle).max())
        return ts[(dist > tol.distance) | (angle > tol.angle)] + motion.t0 + times[0], motion, share

    try:
        times = shrink_until_clear(
            t, mids, np.diff(t[linear]), machine, slope, max_rounds, failures, forced, floor, end_caps
        )
    except BlockPlacementError as exc:
        if forced is None or not forced.size or (exc.at_floor and exc.share > 1.0):
            raise
        # the pieces between tow events admit no whole numbers of blocks that the blends can join (events a
        # few ms apart while the plan accelerates near a limit): blocks at the floor around every event,
        # ramping away from them, and each event at its nearest block point (half a floor away at most)
        at = np.clip(forced, t[0], t[-1])
        mids = np.concatenate([mids, at])
        durations = np.concatenate([np.diff(t[linear]), np.full(at.size, floor)])
        times = shrink_until_clear(t, mids, durations, machine, slope, max_rounds, failures, None, floor, end_caps)
    return times, linear


class BlockPlacementError(Exception):
    """No block times pass the checks.

    Attributes:
        share: The last attempt's worst deviation as a share of its tolerance (1 = at the tolerance).
        acceleration: The last attempt's worst blend acceleration as a share of the joint's limit.
        at_floor: Every failing block was already at the resolution floor.
    """

    def __init__(self, share: float, acceleration: float, at_floor: bool) -> None:
        self.share, self.acceleration, self.at_floor = share, acceleration, at_floor
        super().__init__(f"no block placement (deviation {share:.3f} x, acceleration {acceleration:.3f} x)")


def shrink_until_clear(
    t: FloatArray,
    mids: FloatArray,
    durations: FloatArray,
    machine: Machine,
    slope: float,
    max_rounds: int,
    failures: Callable[[FloatArray], tuple[FloatArray, BlendedMotion, float]],
    forced: FloatArray | None = None,
    floor: float = 0.0,
    end_caps: tuple[float, float] = (math.inf, math.inf),
) -> FloatArray:
    """Shrink block durations near every failure until the written program passes.

    A deviation failure shrinks the blocks around it by 15 %. A blend that
    exceeds an acceleration limit is capped by the shorter of its two blocks,
    and shrinking both keeps the cap short: there only the longer block
    shrinks, towards the shorter. No duration goes below ``floor``.

    Args:
        t: The fine time grid of the section [s], ``(N,)``.
        mids, durations: Centre and length of each block of the initial placement [s].
        slope: How fast block durations may change (per second of program), :func:`block_times`.
        failures: For block times, the times [s] where the written motion leaves its
            tolerance, that motion (its blend accelerations are checked here too) and
            its worst deviation as a share of the tolerance.
        forced: Times [s] that must be block points.
        floor: The shortest block [s] (:func:`resolution_floor`).
        end_caps: The longest first and last block [s]: cones at the section's ends.

    Returns:
        Block times [s] that pass.

    Raises:
        BlockPlacementError: failures are left after ``max_rounds`` or every failing block is at ``floor``.
    """
    fine = np.linspace(t[0], t[-1], max(20 * len(t), 2000))
    a_max = machine.acceleration_limits
    durations = np.maximum(durations, min(floor, float(durations.min())))
    for at, cap in zip((t[0], t[-1]), end_caps, strict=True):
        if math.isfinite(cap):
            mids, durations = np.append(mids, at), np.append(durations, max(cap, floor))
    inside = forced_inside(fine, forced)
    gaps = np.diff(np.concatenate([[t[0]], inside, [t[-1]]]))
    per_piece = np.ones(gaps.size)
    for _ in range(max(1, max_rounds)):
        times = block_times(fine, mids, durations, slope, forced, floor, per_piece)
        bad, motion, share = failures(times)
        ratio = (np.abs(motion.blend_acceleration) / a_max).max(axis=1)
        over = np.flatnonzero(ratio > 1.0 + 1e-9)
        if bad.size == 0 and over.size == 0:
            return times
        d = np.diff(times)
        # the longer block beside each over-limit blend (rest outside the section: its only block)
        after = np.minimum(over, d.size - 1)
        before = np.maximum(over - 1, 0)
        use_after = (over == 0) | ((over < d.size) & (d[after] > d[before]))
        longer = np.where(use_after, 0.5 * (times[after] + times[after + 1]), 0.5 * (times[before] + times[before + 1]))
        shorter = np.where(use_after, d[before], d[after])
        hit = np.abs(mids[:, None] - longer[None, :]) <= 0.75 * durations[:, None]
        near = (np.abs(mids[:, None] - bad[None, :]) <= durations[:, None] * 1.5).any(axis=1)
        # the longer block's cone goes to the shorter block at once (at most halved a round)
        to_short = np.where(hit, np.maximum(shorter[None, :], 0.5 * durations[:, None]), np.inf)
        to_short = to_short.min(axis=1, initial=np.inf)
        # next to forced points the blocks are what the pieces between them allow: more blocks there
        piece = np.searchsorted(inside, times[over])
        grown = per_piece.copy()
        for i in piece:
            lo, hi = max(int(i) - 1, 0), min(int(i) + 2, gaps.size)
            grown[lo:hi] = np.minimum(grown[lo:hi] + 1.0, np.maximum(gaps[lo:hi] // floor, 1.0))
        target = np.maximum(np.minimum(np.where(near, 0.85 * durations, durations), to_short), floor)
        if np.all(target >= durations) and np.all(grown <= per_piece):
            raise BlockPlacementError(share, float(ratio.max()), True)
        durations = np.minimum(target, durations)
        per_piece = grown
    raise BlockPlacementError(share, float(ratio.max()), False)
