"""The self-motion of one pose traced numerically, against the closed form (the paper's Fig. 4 comparison).

The numerical competitor knows nothing of the closed form: only afpsim's D-H
forward kinematics. At every mandrel angle psi of the grid the mandrel is
locked and the other six joints solve the pose by the box-constrained
Levenberg-Marquardt iteration of :mod:`afpsim.planning.numerical_ik`. A
trace starts from a random seed (random psi sample, random joints inside the
limits), converges cold, then walks the grid in both
directions, every solve warm-started from the previous psi's solution. It
stops where the local method must stop:

- ``limit``: no solution inside the limits (a joint sits on its bound with a
  residual left);
- ``singularity``: no convergence near the wrist singularity (|sin theta6|
  small), or convergence onto the singular continuum of (wrist1, wrist3) of
  which the closed form holds one point;
- ``branch switch``: the solve converged, but onto another closed-form curve
  than the one the trace was on (it jumped a wrist flip or a 2 pi wrap);
- ``no convergence``: none of the above;
- ``mandrel range``: the end of the grid, the mandrel's own stop;
- ``unmatched``: converged on a configuration no closed-form slot holds (a
  closed-form miss; never seen).

Every converged numerical point is matched to the nearest closed-form slot at
the same psi; the comparison reports the deviation per joint and how much of
each closed-form slot's feasible set the traces found.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from afpsim.contracts import JOINT_NAMES
from afpsim.machine import Machine
from afpsim.planning.manifold import N_SLOTS, WRAPS, ClosedFormIK, IKSolutions
from afpsim.planning.numerical_ik import LockedMandrelIK, TraceSettings

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

REASONS = ("limit", "singularity", "branch switch", "no convergence", "mandrel range", "unmatched")


@dataclass(frozen=True)
class TraceFailure:
    """Where and why one trace stopped.

    Attributes:
        seed: The seed's number.
        direction: +1 (psi increasing), -1, or 0 for a seed that never converged.
        index: Grid index of the psi the trace could not reach (the seed's for direction 0).
        psi_deg: That mandrel angle [deg].
        reason: One of :data:`REASONS`.
        joint: The joint on its bound for ``limit``, else None.
        sin_theta6: |sin theta6| where the trace stopped.
        points: How many grid points the trace had found in this direction.
    """

    seed: int
    direction: int
    index: int
    psi_deg: float
    reason: str
    joint: str | None
    sin_theta6: float
    points: int

    @property
    def psi_rad(self) -> float:
        return math.radians(self.psi_deg)


@dataclass(frozen=True)
class SlotShare:
    """How much of one closed-form slot's feasible set the numerical traces found."""

    slot: int
    branch: str
    wrap: int
    feasible_samples: int
    found_samples: int
    share: float | None


@dataclass(frozen=True)
class TimePerPoint:
    """Time per grid point of each method, measured in the same process [s]."""

    closed_form_s: float
    numerical_s: float
    numerical_cold_start_s: float
    ratio_numerical_to_closed_form: float | None


@dataclass(frozen=True)
class SelfMotionSummary:
    """``selfmotion.json``: the comparison's figures for one course pose."""

    pose: int
    s_m: float
    psi_samples: int
    seeds: int
    tolerance: float
    numerical_points: int
    max_deviation: dict[str, float | None]
    max_deviation_units: dict[str, str]
    branch_share: list[SlotShare]
    time_per_point: TimePerPoint
    iterations_per_point: float
    stops_by_reason: dict[str, int]
    stops: list[TraceFailure]


@dataclass(frozen=True)
class SelfMotionComparison:
    """Numerical and closed-form self-motion of one pose on one psi grid.

    Attributes:
        psi: The grid [rad], ``(M,)``.
        closed_form: The closed form at every psi (one pose).
        feasible: Closed-form slot feasibility as the planner sees it, ``(N_SLOTS, 1, M)``.
        points_q: Every converged numerical point, ``(P, 7)`` [rad or m].
        points_index: Its grid index, ``(P,)``.
        points_slot: The closed-form slot it matched, ``(P,)``.
        points_seed: The seed whose trace found it, ``(P,)``.
        deviation: |numerical - closed form| per joint, ``(P, 7)``.
        failures: Every trace's stop.
        time: Time per grid point of each method.
        iterations_per_point: Mean LM iterations of a warm-started point.
        settings: The trace settings.
    """

    psi: FloatArray
    closed_form: IKSolutions
    feasible: NDArray[np.bool_]
    points_q: FloatArray
    points_index: IntArray
    points_slot: IntArray
    points_seed: IntArray
    deviation: FloatArray
    failures: tuple[TraceFailure, ...]
    time: TimePerPoint
    iterations_per_point: float
    settings: TraceSettings = field(default_factory=TraceSettings)

    def max_deviation(self) -> dict[str, float | None]:
        """Largest |numerical - closed form| per joint over every matched point [m or rad]."""
        if not len(self.points_q):
            return dict.fromkeys(JOINT_NAMES[1:])
        worst = self.deviation.max(axis=0)
        return {name: float(worst[j]) for j, name in enumerate(JOINT_NAMES) if j > 0}

    def slot_share(self) -> list[SlotShare]:
        """Per closed-form slot: feasible grid samples, those the numerical traces found, the share."""
        found = np.zeros((N_SLOTS, self.psi.size), dtype=bool)
        found[self.points_slot, self.points_index] = True
        out = []
        for s in range(N_SLOTS):
            ok = self.feasible[s, 0]
            n_ok, n_found = int(ok.sum()), int((found[s] & ok).sum())
            branch = "b=+1" if s < len(WRAPS) else "b=-1"
            out.append(SlotShare(s, branch, WRAPS[s % len(WRAPS)], n_ok, n_found, n_found / n_ok if n_ok else None))
        return out

    def summary(self, pose: int, s_m: float) -> SelfMotionSummary:
        """The body of ``selfmotion.json`` for course sample ``pose`` at arc length ``s_m`` [m]."""
        return SelfMotionSummary(
            pose=pose,
            s_m=s_m,
            psi_samples=int(self.psi.size),
            seeds=self.settings.seeds,
            tolerance=self.settings.tol,
            numerical_points=int(len(self.points_q)),
            max_deviation=self.max_deviation(),
            max_deviation_units={name: "m" if 1 <= j <= 3 else "rad" for j, name in enumerate(JOINT_NAMES) if j},
            branch_share=self.slot_share(),
            time_per_point=self.time,
            iterations_per_point=self.iterations_per_point,
            stops_by_reason={r: sum(1 for f in self.failures if f.reason == r) for r in REASONS},
            stops=list(self.failures),
        )


def _match(Q: FloatArray, index: IntArray, q: FloatArray) -> tuple[IntArray, FloatArray]:
    """Nearest closed-form slot to each numerical point: slot ``(B,)`` and |difference| per joint ``(B, 7)``."""
    diff = np.abs(Q[index] - q[:, None, :])  # (B, N_SLOTS, 7)
    slot = np.argmin(diff[..., 1:].max(axis=-1), axis=1)
    return slot, diff[np.arange(len(q)), slot]


def _why(q: FloatArray, q_prev: FloatArray | None, machine: Machine, settings: TraceSettings) -> tuple[str, str | None]:
    """The reason a solve did not converge: a joint on its bound, the singularity, or neither."""
    lo, hi = machine.lower, machine.upper
    bound = (np.abs(q - lo) < 1e-12) | (np.abs(hi - q) < 1e-12)
    bound[0] = False
    if bound.any():
        return "limit", JOINT_NAMES[int(np.argmax(bound))]
    near = [abs(math.sin(q[5]))] + ([abs(math.sin(q_prev[5]))] if q_prev is not None else [])
    if min(near) < settings.singular_sin_theta6:
        return "singularity", None
    return "no convergence", None


@dataclass
class _Points:
    """Converged numerical points as they are found."""

    q: list[FloatArray] = field(default_factory=list)
    index: list[int] = field(default_factory=list)
    slot: list[int] = field(default_factory=list)
    seed: list[int] = field(default_factory=list)
    deviation: list[FloatArray] = field(default_factory=list)

    def add(self, q: FloatArray, index: int, slot: int, seed: int, deviation: FloatArray) -> None:
        self.q.append(q)
        self.index.append(index)
        self.slot.append(slot)
        self.seed.append(seed)
        self.deviation.append(deviation)


def _closed_form_time(ik: ClosedFormIK, T: FloatArray, psi: FloatArray, repeats: int = 20) -> float:
    """Best-of-``repeats`` time of the closed form and its feasibility on the grid, per grid point [s]."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        ik.manifold(T, psi)
        best = min(best, time.perf_counter() - t0)
    return best / psi.size


def compare_self_motion(
    machine: Machine,
    T_mandrel_tcp: FloatArray,
    psi: FloatArray,
    feasible: NDArray[np.bool_],
    settings: TraceSettings | None = None,
) -> SelfMotionComparison:
    """Trace one pose's self-motion numerically over ``psi`` and compare it with the closed form.

    Args:
        machine: The cell.
        T_mandrel_tcp: The tool pose in M, ``(4, 4)``.
        psi: Mandrel-angle grid [rad], ``(M,)`` increasing.
        feasible: Closed-form slot feasibility the shares are taken of, ``(N_SLOTS, 1, M)``
            (the planner's: joint limits and its singularity floor).
        settings: Seeds, tolerance, iteration caps.
    """
    settings = settings or TraceSettings()
    T = np.asarray(T_mandrel_tcp, dtype=float).reshape(1, 4, 4)
    cf = ClosedFormIK(machine)
    sol = cf.solve(T, psi)
    Q = sol.slot_q()[0]  # (M, N_SLOTS, 7)
    time_cf = _closed_form_time(cf, T, psi)
    lm = LockedMandrelIK(machine, T[0], settings)
    rng = np.random.default_rng(settings.rng_seed)
    M = psi.size
    start = rng.integers(0, M, settings.seeds)
    q0 = rng.uniform(machine.lower, machine.upper, (settings.seeds, 7))
    t0 = time.perf_counter()
    q_seed, ok, _ = lm.solve(q0, psi[start], settings.cold_iterations)
    time_cold = (time.perf_counter() - t0) / max(settings.seeds, 1)
    points, failures = _Points(), []
    traces: list[tuple[int, int, int, FloatArray, int]] = []  # (seed, direction, index, q, slot)
    for k in range(settings.seeds):
        if not ok[k]:
            reason, joint = _why(q_seed[k], None, machine, settings)
            failures.append(
                TraceFailure(k, 0, int(start[k]), math.degrees(psi[start[k]]), reason, joint, _s6(q_seed[k]), 0)
            )
            continue
        slot, dev = _match(Q, start[k : k + 1], q_seed[k : k + 1])
        points.add(q_seed[k], int(start[k]), int(slot[0]), k, dev[0])
        traces += [(k, d, int(start[k]), q_seed[k], int(slot[0])) for d in (1, -1)]
    time_warm, solved, iterations = _walk(lm, Q, psi, traces, points, failures, machine, settings)
    per_point = time_warm / max(solved, 1)
    n = len(points.q)
    return SelfMotionComparison(
        psi=psi,
        closed_form=sol,
        feasible=feasible,
        points_q=np.array(points.q).reshape(n, 7),
        points_index=np.array(points.index, dtype=np.int64),
        points_slot=np.array(points.slot, dtype=np.int64),
        points_seed=np.array(points.seed, dtype=np.int64),
        deviation=np.array(points.deviation).reshape(n, 7),
        failures=tuple(failures),
        time=TimePerPoint(time_cf, per_point, time_cold, per_point / time_cf if time_cf > 0 else None),
        iterations_per_point=iterations / max(solved, 1),
        settings=settings,
    )


def _s6(q: FloatArray) -> float:
    return abs(math.sin(float(q[5])))


def _walk(
    lm: LockedMandrelIK,
    Q: FloatArray,
    psi: FloatArray,
    traces: list[tuple[int, int, int, FloatArray, int]],
    points: _Points,
    failures: list[TraceFailure],
    machine: Machine,
    settings: TraceSettings,
) -> tuple[float, int, int]:
    """Walk every trace along the grid, all traces batched per step, until each one stops.

    Returns:
        ``(seconds spent in the warm-started solves, points attempted, LM iterations)``.
    """
    M = psi.size
    seed = np.array([t[0] for t in traces], dtype=np.int64)
    step = np.array([t[1] for t in traces], dtype=np.int64)
    index = np.array([t[2] for t in traces], dtype=np.int64)
    q = np.array([t[3] for t in traces]).reshape(len(traces), 7)
    slot = np.array([t[4] for t in traces], dtype=np.int64)
    found = np.zeros(len(traces), dtype=np.int64)
    alive = np.ones(len(traces), dtype=bool)
    spent, solved, iterations = 0.0, 0, 0

    def stop(i: int, at: int, reason: str, joint: str | None, q_at: FloatArray) -> None:
        alive[i] = False
        failures.append(
            TraceFailure(int(seed[i]), int(step[i]), at, math.degrees(psi[at]), reason, joint, _s6(q_at), int(found[i]))
        )

    while alive.any():
        for end in np.flatnonzero(alive & ((index + step < 0) | (index + step >= M))).tolist():
            stop(end, int(index[end]), "mandrel range", None, q[end])
        rows = np.flatnonzero(alive)
        if rows.size == 0:
            break
        nxt = index[rows] + step[rows]
        t0 = time.perf_counter()
        q_new, conv, used = lm.solve(q[rows], psi[nxt], settings.warm_iterations)
        spent += time.perf_counter() - t0
        solved += rows.size
        iterations += int(used.sum())
        new_slot, dev = _match(Q, nxt, q_new)
        nw = len(WRAPS)
        for r, i in enumerate(rows.tolist()):
            if not conv[r]:
                reason, joint = _why(q_new[r], q[i], machine, settings)
                stop(i, int(nxt[r]), reason, joint, q_new[r])
                continue
            if dev[r].max() > 1e-6:  # at the singularity the closed form holds one point of a continuum
                singular = _s6(q_new[r]) < settings.singular_sin_theta6
                stop(i, int(nxt[r]), "singularity" if singular else "unmatched", None, q_new[r])
                continue
            jumped = np.abs(q_new[r, 4:] - q[i, 4:]).max() > settings.jump_rad
            if jumped or new_slot[r] // nw != slot[i] // nw:
                stop(i, int(nxt[r]), "branch switch", None, q_new[r])
                continue
            points.add(q_new[r], int(nxt[r]), int(new_slot[r]), int(seed[i]), dev[r])
            index[i], q[i], slot[i] = nxt[r], q_new[r], new_slot[r]
            found[i] += 1
    return spent, solved, iterations
