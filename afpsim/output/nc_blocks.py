"""Where the lay-up blocks go: as few plan waypoints as keep the motion within the chord tolerance.

1. :func:`place_adaptive`: from each block point, the farthest waypoint whose
   straight joint-space chord keeps the TCP within ``tol`` of the course and
   the tool axis within ``angle_tol`` (galloping search, then bisection), the
   chord checked every ``spacing`` of TCP travel.
2. :func:`place_blocks`: the controller blends every block end at the
   machine's acceleration limits (:mod:`afpsim.output.controller`), and a
   blend cannot be longer than the shorter of its two blocks, so neighbouring
   blocks must not differ much in length where the plan accelerates near the
   limits. The block durations therefore follow the adaptive ones through a
   cone envelope (they change by at most ``slope`` per second), the block
   times are taken anywhere on the plan (not only on its samples), and the
   written program (rounded to the profile's resolution, times as its feed
   words give them) is run through the controller model and checked densely;
   where the motion leaves the tolerance or a blend exceeds a joint's
   acceleration limit, the durations there shrink by 15 %, until none is
   left.
3. :func:`place_fixed`: the fixed-interval post it is compared with, every
   n-th waypoint with the largest n that meets the same chord tolerance.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from afpsim.kinematics import T_mandrel_tcp
from afpsim.machine import Machine
from afpsim.nc_profile import NCProfile
from afpsim.output.chord import CourseReference
from afpsim.output.controller import BlendedMotion
from afpsim.output.nc import inverse_time, round_joints
from afpsim.sim.plan_file import JointTrajectory

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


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
    for stop in must[1:]:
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
    fine: FloatArray, mids: FloatArray, durations: FloatArray, slope: float, forced: FloatArray | None = None
) -> FloatArray:
    """Block times whose durations follow the smallest of the cones ``durations_k + slope |t - mid_k|``.

    The block density ``1 / D(t)`` is integrated over the fine time grid and
    the block times are its equal-count quantiles, so the last block ends at
    the end and neighbouring blocks differ by about ``slope`` in ratio.
    ``forced`` times inside the span are breaks of the quantiles (each piece
    between them gets whole blocks), so they are block points exactly.
    """
    D = np.min(durations[None, :] + slope * np.abs(fine[:, None] - mids[None, :]), axis=1)
    u = np.concatenate([[0.0], np.cumsum(0.5 * (1.0 / D[1:] + 1.0 / D[:-1]) * np.diff(fine))])
    inside = np.sort(forced[(forced > fine[0]) & (forced < fine[-1])]) if forced is not None else np.zeros(0)
    if inside.size == 0:
        n = max(int(np.ceil(u[-1])), 1)
        out: FloatArray = np.interp(np.linspace(0.0, u[-1], n + 1), u, fine)
        return out
    # forced times are quantile breaks: each piece between them gets whole blocks of equal density share
    breaks = np.unique(np.concatenate([[0.0], np.interp(inside, fine, u), [u[-1]]]))
    pieces = [np.linspace(a, b, max(int(np.ceil(b - a)), 1) + 1) for a, b in zip(breaks[:-1], breaks[1:], strict=True)]
    out = np.interp(np.unique(np.concatenate(pieces)), u, fine)
    out[np.searchsorted(out, inside - 1e-12)] = inside
    return out


def place_blocks(
    ref: CourseReference,
    machine: Machine,
    profile: NCProfile,
    trajectory: JointTrajectory,
    t: FloatArray,
    q: FloatArray,
    tol: Tolerance,
    slope: float = 0.02,
    max_rounds: int = 30,
    forced: FloatArray | None = None,
) -> tuple[FloatArray, IntArray]:
    """Block times of the lay-up: chord-limited, with smoothly varying durations, checked through the controller.

    Args:
        trajectory: The plan, sampled at any block time.
        t, q: The plan on a fine grid (the control rate) for the chord search, ``(N,)`` and ``(N, 7)``.
        slope: How fast block durations may change (per second of program).
        forced: Times [s] that must be block points (tow events): breaks of
            the block-time quantiles (:func:`block_times`); the check covers them.

    Returns:
        The block times [s] and the chord-search block points on the grid
        (the unsmoothed adaptive placement).
    """
    linear = place_adaptive(ref, machine, q, tol)
    mids = 0.5 * (t[linear[:-1]] + t[linear[1:]])

    def failures(times: FloatArray) -> tuple[FloatArray, BlendedMotion]:
        motion = written_motion(profile, machine, times, trajectory.sample(times)[0])
        ts, dist, angle = motion_deviation(ref, machine, motion, tol.spacing)
        return ts[(dist > tol.distance) | (angle > tol.angle)] + motion.t0 + times[0], motion

    times = shrink_until_clear(t, mids, np.diff(t[linear]), machine, slope, max_rounds, failures, forced)
    return times, linear


def shrink_until_clear(
    t: FloatArray,
    mids: FloatArray,
    durations: FloatArray,
    machine: Machine,
    slope: float,
    max_rounds: int,
    failures: Callable[[FloatArray], tuple[FloatArray, BlendedMotion]],
    forced: FloatArray | None = None,
) -> FloatArray:
    """Shrink block durations by 15 % near every failure until the written program passes.

    Args:
        t: The fine time grid of the section [s], ``(N,)``.
        mids, durations: Centre and length of each block of the initial placement [s].
        slope: How fast block durations may change (per second of program), :func:`block_times`.
        failures: For block times, the times [s] where the written motion leaves its
            tolerance, and that motion (its blend accelerations are checked here too).
        forced: Times [s] that must be block points.

    Returns:
        The block times [s] of the last round.
    """
    fine = np.linspace(t[0], t[-1], max(20 * len(t), 2000))
    a_max = machine.acceleration_limits
    times = t[:1]
    for _ in range(max(1, max_rounds)):
        times = block_times(fine, mids, durations, slope, forced)
        bad, motion = failures(times)
        over = (np.abs(motion.blend_acceleration) > a_max * (1.0 + 1e-9)).any(axis=1)
        bad = np.concatenate([bad, times[over]])
        if bad.size == 0:
            break
        near = (np.abs(mids[:, None] - bad[None, :]) <= durations[:, None] * 1.5).any(axis=1)
        durations = np.where(near, 0.85 * durations, durations)
    return times
