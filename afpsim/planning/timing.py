"""Time parameterization of a joint path along the course.

The joint path is the cubic spline through the planned waypoints as a function
of the course arc length s. TOPP-RA (Pham & Pham 2018) finds the fastest s(t)
under the per-axis velocity and acceleration limits; the lay-up speed caps
ds/dt through an extra path coordinate equal to s itself with that speed as its
velocity limit. The result is evaluated here from the gridpoint velocities
(constant path acceleration between gridpoints), so the time at which the tool
passes every waypoint is known exactly. Both planners (manifold and mink) use
this one function, so their lay-up times compare like with like.

Two solvers solve the same problem, toppra's: gridpoints at every waypoint,
joint velocity bounds collocated at the gridpoints, acceleration bounds
``|q'(s) u + q''(s) x| <= a`` at both ends of each stage (toppra's default
"interpolation" discretization: at ``s_i`` with ``(u, x_i)`` and at
``s_{i+1}`` with ``(u, x_i + 2 ds u)``), in ``u = s_ddot``, ``x = s_dot^2``.

- ``"toppra"``: the toppra library (TOPPRA, its Seidel LP per stage), kept as
  the reference.
- ``"numpy"`` (default): the same LPs in closed form. Eliminating u
  (Fourier-Motzkin) turns each stage's LP "largest x from which some feasible u
  leads into [0, K_{i+1}]" into ``K_i = min(C_i, min_p(n_p + m_p K_{i+1}))``:
  the cap C_i (velocity cap, pairs of acceleration bounds, reaching x >= 0 at
  the next gridpoint) and the lines (m_p, n_p) are computed for all stages at
  once; the backward pass and the greedy forward pass (largest feasible u, with
  toppra's own 1e-8 margin on every next x) are scalar loops over precomputed
  lines, usually one line per stage (the one that is lowest at both ends of the
  stage's range is the lowest throughout). It agrees with toppra to ~1e-14
  relative (tests/test_timing.py) at ~10x the speed (benchmarks/bench_timing.py).
  Where speeds fall to toppra's absolute tolerances (x < 1e-8 m^2/s^2 inside
  the path), or its forward step finds no feasible u, it hands the case to
  toppra, so even degenerate paths give toppra's answer or its failure.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from afpsim.errors import InfeasiblePathError

FloatArray = NDArray[np.float64]
Solver = Literal["numpy", "toppra"]
SOLVERS: tuple[str, ...] = ("numpy", "toppra")

S_ACCELERATION_LIMIT = 1.0e3
"""Acceleration limit of the extra path coordinate s [m/s^2]: never binding, it only closes the setup."""
# toppra's constants, reproduced so the numpy solver solves toppra's LPs exactly:
_VAR_BOX = 1.0e8  # the Seidel wrapper bounds |u| and x by VAR_MAX
_MAX_SD = np.float32(1.0e8)  # JVEL_MAXSD, held in float32 (as are sdmax and its square) by _CythonUtils
_A_TINY = 1.0e-10  # the 1-D LP of the forward pass ignores rows with |a| <= TINY
_X_MARGIN = 1.0e-8  # the forward pass lowers each next x by max(TINY, 1e-4 x) (constants.TINY)
_X_RESOLUTION = 1.0e-8  # interior x below this: toppra's tolerances decide, so ask toppra
_ALPHA_ZERO = 1.0e-100  # a row's |q'| below this: a bound on x alone


@dataclass(frozen=True)
class Trajectory:
    """A time-parameterized joint path.

    Attributes:
        s: Waypoint arc lengths [m], ``(N,)``.
        q: Waypoint joint vectors, ``(N, 7)``.
        t_waypoints: Time at which each waypoint is passed [s], ``(N,)``.
        sd: Path speed ds/dt at each waypoint [m/s], ``(N,)``.
        duration: Total time [s].
    """

    s: FloatArray
    q: FloatArray
    t_waypoints: FloatArray
    sd: FloatArray
    duration: float

    @cached_property
    def _spline(self) -> CubicSpline:
        """q(s) through the waypoints, built once (every sample, CSV and report reads it)."""
        return CubicSpline(self.s, self.q, axis=0, bc_type="not-a-knot")

    def path_state(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Arc length s(t) [m], ds/dt [m/s] and d2s/dt2 [m/s^2] at times t."""
        tt: FloatArray = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        i = np.clip(np.searchsorted(self.t_waypoints, tt, side="right") - 1, 0, len(self.s) - 2)
        h = self.s[i + 1] - self.s[i]
        sdd = (self.sd[i + 1] ** 2 - self.sd[i] ** 2) / (2.0 * h)
        tau = tt - self.t_waypoints[i]
        return self.s[i] + self.sd[i] * tau + 0.5 * sdd * tau**2, self.sd[i] + sdd * tau, sdd

    def sample(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Joint positions, velocities and accelerations at times t, each ``(K, 7)``."""
        s, sd, sdd = self.path_state(t)
        spline = self._spline
        dq = spline(s, 1)
        return spline(s), dq * sd[:, None], spline(s, 2) * (sd**2)[:, None] + dq * sdd[:, None]

    def sample_uniform(self, rate_hz: float) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """``(t, q, qd, qdd)`` at a fixed control rate, ending exactly at ``duration``."""
        n = int(np.ceil(self.duration * rate_hz)) + 1
        t = np.linspace(0.0, self.duration, n)
        return (t, *self.sample(t))


def time_parameterize(
    s: ArrayLike,
    q: ArrayLike,
    v_max: ArrayLike,
    a_max: ArrayLike,
    path_speed: float,
    *,
    limit_fraction: float = 0.95,
    solver: Solver = "numpy",
) -> Trajectory:
    """Fastest traversal of a joint path, at rest at both ends.

    Args:
        s: Waypoint arc lengths [m], ``(N,)``, increasing.
        q: Waypoint joint vectors, ``(N, 7)``.
        v_max: Joint velocity limits ``(7,)``.
        a_max: Joint acceleration limits ``(7,)``.
        path_speed: Cap on ds/dt, the lay-up speed [m/s].
        limit_fraction: Share of each limit the plan may use; the rest covers
            the spline between gridpoints and the servos' tracking.
        solver: ``"numpy"`` (closed form, default) or ``"toppra"`` (the
            library, the reference); they agree to ~1e-14 relative.

    Raises:
        InfeasiblePathError: if no velocity profile meets the limits (toppra fails).
    """
    if solver not in SOLVERS:
        raise ValueError(f"time parameterization solver {solver!r} is not one of {SOLVERS}")
    s = np.asarray(s, dtype=float)
    q = np.asarray(q, dtype=float)
    if np.any(np.diff(s) <= 0.0):
        raise ValueError("waypoint arc lengths must increase")
    path_q = np.column_stack([q, s])
    vlim = np.append(limit_fraction * np.asarray(v_max, dtype=float), path_speed)
    alim = np.append(limit_fraction * np.asarray(a_max, dtype=float), S_ACCELERATION_LIMIT)
    sd = _speeds_numpy(s, path_q, vlim, alim) if solver == "numpy" else None
    if sd is None:
        sd = _speeds_toppra(s, path_q, vlim, alim)
    if sd is None or not np.all(np.isfinite(sd)):
        raise InfeasiblePathError("time parameterization failed: no velocity profile meets the joint limits")
    sd = np.maximum(sd, 0.0)
    dt = 2.0 * np.diff(s) / np.maximum(sd[:-1] + sd[1:], 1e-12)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    return Trajectory(s=s, q=q, t_waypoints=t, sd=sd, duration=float(t[-1]))


def _speeds_toppra(s: FloatArray, path_q: FloatArray, vlim: FloatArray, alim: FloatArray) -> FloatArray | None:
    """Gridpoint speeds ds/dt [m/s] ``(N,)`` from the toppra library, or None where it fails."""
    import toppra
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    toppra.setup_logging("WARNING")
    inst = algo.TOPPRA(
        [
            constraint.JointVelocityConstraint(np.column_stack([-vlim, vlim])),
            constraint.JointAccelerationConstraint(np.column_stack([-alim, alim])),
        ],
        toppra.SplineInterpolator(s, path_q),
        gridpoints=s,
        parametrizer="ParametrizeConstAccel",
    )
    _, sd, _ = inst.compute_parameterization(0.0, 0.0)
    return None if sd is None else np.asarray(sd, dtype=float)


def _speeds_numpy(s: FloatArray, path_q: FloatArray, vlim: FloatArray, alim: FloatArray) -> FloatArray | None:
    """Gridpoint speeds ds/dt [m/s] ``(N,)``, toppra's problem in closed form; None: ask toppra.

    Args:
        s: Gridpoints [m] ``(N,)``.
        path_q: Path coordinates at the gridpoints ``(N, D)`` (joints, then s).
        vlim, alim: Velocity and acceleration limits ``(D,)``.
    """
    dq, ddq = _path_derivatives(s, path_q)
    delta = np.diff(s)
    if not (np.all(np.isfinite(dq)) and np.all(np.isfinite(ddq))) or 2.0 * delta.min() <= _A_TINY:
        return None
    alpha, beta, bound = _stage_rows(delta, dq, ddq, alim)
    cap, slope, offset = _stage_bounds(delta, alpha, beta, bound, _velocity_cap(dq[:-1], vlim))
    k_up = _controllable_sets(cap, slope, offset)
    if k_up.size > 2 and k_up[1:-1].min() < _X_RESOLUTION:
        return None
    # u <= r - c x for every row but those toppra's 1-D LP ignores (|a| <= 1e-10)
    counted = alpha > _A_TINY
    r_up = np.divide(bound, alpha, out=np.full_like(alpha, np.inf), where=counted)
    c_up = np.divide(beta, alpha, out=np.zeros_like(alpha), where=counted)
    x, u = _forward_pass(delta, k_up, r_up, c_up)
    # toppra's forward step fails where the lowest feasible u (rows, x_{i+1} >= 0) exceeds the largest
    u_low = np.maximum(np.max(-r_up - c_up * x[:-1, None], axis=1), -x[:-1] / (2.0 * delta))
    if np.any(u_low > u):
        return None
    return np.sqrt(x)


def _path_derivatives(s: FloatArray, path_q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """q'(s) and q''(s) at the gridpoints ``(N, D)``, bit for bit those of toppra's SplineInterpolator.

    Its spline is scipy's not-a-knot CubicSpline, differentiated as PPolys: at a knot
    starting a piece they are that piece's coefficients c1 and 2 c2, read here directly;
    the last knot is evaluated as toppra evaluates it.
    """
    spline = CubicSpline(s, path_q, bc_type="not-a-knot")
    d1 = spline.derivative()
    dq = np.concatenate([spline.c[2], d1(s[-1:])])
    ddq = np.concatenate([2.0 * spline.c[1], d1.derivative()(s[-1:])])
    return dq, ddq


def _velocity_cap(dq: FloatArray, vlim: FloatArray) -> FloatArray:
    """Cap on x [m^2/s^2] ``(n,)`` from the velocity limits, rounded as toppra's cython rounds it (float32)."""
    with np.errstate(divide="ignore"):
        sd_max = np.minimum((vlim / np.abs(dq)).min(axis=1), _MAX_SD).astype(np.float32)
    return np.minimum((sd_max * sd_max).astype(np.float64), _VAR_BOX)


def _stage_rows(
    delta: FloatArray, dq: FloatArray, ddq: FloatArray, alim: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Every stage's acceleration rows ``|alpha u + beta x| <= bound``, each ``(n, 2D)``, alpha >= 0.

    Row p of stage i: coordinate p at s_i; row D + p: coordinate p at s_{i+1}, where
    x_{i+1} = x + 2 delta u. toppra's box |u| <= 1e8 is left out: the row of s itself
    (s' = 1, s'' = 0, bound 1e3) is tighter.
    """
    a = np.concatenate([dq[:-1], dq[1:] + 2.0 * delta[:, None] * ddq[1:]], axis=1)
    b = np.concatenate([ddq[:-1], ddq[1:]], axis=1)
    sign = np.where(a < 0.0, -1.0, 1.0)
    bound = np.broadcast_to(np.concatenate([alim, alim]), a.shape)
    return a * sign, b * sign, bound


def _stage_bounds(
    delta: FloatArray, alpha: FloatArray, beta: FloatArray, bound: FloatArray, x_cap: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Each stage's LP with u eliminated: ``K_i = min(cap_i, min_p(offset_ip + slope_ip K_{i+1}))``.

    Returns:
        cap ``(n,)`` [m^2/s^2]: the velocity cap, every row that must still allow
        x + 2 delta u >= 0, and every pair of rows (their u ranges must meet);
        slope ``(n, 2D)`` [-] and offset ``(n, 2D)`` [m^2/s^2]: the rows that
        x + 2 delta u <= K_{i+1} tightens (offset inf: not one of them).
    """
    two_delta = 2.0 * delta[:, None]
    d = alpha - two_delta * beta
    stop_cap = np.divide(two_delta * bound, -d, out=np.full_like(d, np.inf), where=d < 0.0).min(axis=1)
    slope = np.divide(alpha, d, out=np.zeros_like(d), where=d > 0.0)
    offset = np.divide(two_delta * bound, d, out=np.full_like(d, np.inf), where=d > 0.0)
    return _pair_cap(alpha, beta, bound, np.minimum(x_cap, stop_cap)), slope, offset


def _pair_cap(alpha: FloatArray, beta: FloatArray, bound: FloatArray, cap: FloatArray) -> FloatArray:
    """Largest x <= cap [m^2/s^2] at which every row's u range still meets every other's, ``(n,)``.

    Row p allows u in [-r_p - c_p x, r_p - c_p x] (r = bound / alpha, c = beta / alpha; a row
    with alpha ~ 0 is the bound x <= bound / |beta|). The gap g(x) = max_p(-r_p - c_p x) -
    min_q(r_q - c_q x) is convex with g(0) < 0, its root the smallest pair crossing
    (r_p + r_q) / (c_q - c_p). Newton's method from x = cap steps down onto that root without
    overshooting, each step the crossing of the pair active at the current x, and stops where
    g <= 0 or x no longer falls; a few steps on the few stages where cap is too high.
    """
    moving = alpha > _ALPHA_ZERO
    r = np.divide(bound, alpha, out=np.full_like(alpha, np.inf), where=moving)
    c = np.divide(beta, alpha, out=np.zeros_like(alpha), where=moving)
    with np.errstate(divide="ignore"):
        alone = bound / np.abs(beta)
    x = np.minimum(cap, np.where(moving, np.inf, alone).min(axis=1))
    # a crossing is at least the smaller of its rows' bound / |beta| (a mediant): stages where
    # every row's is above x need no step
    todo = np.flatnonzero(alone.min(axis=1) < x)
    while todo.size:
        rr, cc, xx = r[todo], c[todo], x[todo, None]
        low, high = -rr - cc * xx, rr - cc * xx
        k = np.arange(todo.size)
        p, q = np.argmax(low, axis=1), np.argmin(high, axis=1)
        over = low[k, p] > high[k, q]
        k, p, q, todo = k[over], p[over], q[over], todo[over]
        crossing = (rr[k, p] + rr[k, q]) / (cc[k, q] - cc[k, p])
        falls = crossing < x[todo]
        x[todo[falls]] = crossing[falls]
        todo = todo[falls]
    return x


_BLOCK = 32  # stages listed at first, twice as many each time after


class _StageLines:
    """Each stage's lines ``offset + slope k`` [m^2/s^2], listed on demand for the scalar loops.

    Only the lines that can be lowest for k in [0, hi_i] are listed: a line above the
    lowest one at k = 0 at both ends of the range, or above the lowest one at k = hi at
    both ends, never is (two lines cross once). The loops visit few stages, so the
    lists are made a block at a time ahead of the loop's direction, ``_BLOCK`` stages
    first and twice as many each time after.
    """

    def __init__(self, slope: FloatArray, offset: FloatArray, hi: FloatArray, *, descending: bool) -> None:
        self._slope, self._offset, self._hi, self._descending = slope, offset, hi, descending
        self._start = self._stop = 0
        self._block = _BLOCK
        self._lines: list[tuple[list[float], list[float]]] = []

    def lowest(self, i: int, k: float) -> float:
        """The lowest line of stage i at k."""
        if not self._start <= i < self._stop:
            self._list(i)
        slopes, offsets = self._lines[i - self._start]
        if len(slopes) == 1:
            return offsets[0] + slopes[0] * k
        return min([o + m * k for m, o in zip(slopes, offsets, strict=True)])

    def _list(self, i: int) -> None:
        start = max(0, i - self._block + 1) if self._descending else i
        stop = i + 1 if self._descending else min(i + self._block, self._hi.size)
        self._block *= 2
        slope, offset = self._slope[start:stop], self._offset[start:stop]
        rows = np.arange(stop - start)[:, None]
        at_hi = offset + slope * self._hi[start:stop, None]
        lo_0 = np.argmin(offset, axis=1)[:, None]
        lo_hi = np.argmin(at_hi, axis=1)[:, None]
        keep = (at_hi < at_hi[rows, lo_0]) & (offset < offset[rows, lo_hi])
        keep[rows, lo_0] = True
        keep[rows, lo_hi] = True
        order = np.argsort(~keep, axis=1, kind="stable")
        counts = keep.sum(axis=1).tolist()
        slopes = np.take_along_axis(slope, order, axis=1).tolist()
        offsets = np.take_along_axis(offset, order, axis=1).tolist()
        self._start, self._stop = start, stop
        self._lines = [(m[:n], o[:n]) for n, m, o in zip(counts, slopes, offsets, strict=True)]


def _controllable_sets(cap: FloatArray, slope: FloatArray, offset: FloatArray) -> FloatArray:
    """Upper ends of the controllable sets K_i [m^2/s^2] ``(n + 1,)``, K_n = 0 (at rest at the end).

    K_i = cap_i wherever K_{i+1} >= free_from_i; the loop walks only the chains of stages
    that K_{i+1} bounds, each starting where even cap_{i+1} is below free_from_i.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        free_from = np.max(np.where(offset < cap[:, None], (cap[:, None] - offset) / slope, -np.inf), axis=1)
    k_up = np.append(cap, 0.0)
    starts = np.flatnonzero(k_up[1:] < free_from)
    if starts.size == 0:
        return k_up
    lines = _StageLines(slope, offset, np.minimum(k_up[1:], np.maximum(free_from, 0.0)), descending=True)
    ks, caps, thresholds = k_up.tolist(), cap.tolist(), free_from.tolist()
    done = cap.size
    for start in reversed(starts.tolist()):
        if start >= done:
            continue
        i, k = start, ks[start + 1]
        while i >= 0 and k < thresholds[i]:
            k = min(caps[i], lines.lowest(i, k))
            ks[i] = k
            i -= 1
        done = i
    return np.array(ks)


def _forward_pass(
    delta: FloatArray, k_up: FloatArray, r_up: FloatArray, c_up: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Greedy pass from rest: x_i [m^2/s^2] ``(n + 1,)`` and u_i [m/s^2] ``(n,)``, the largest u each stage allows.

    u_i = min(min_p(r_p - c_p x_i), (K_{i+1} - x_i) / (2 delta_i)); the next x is lowered by
    max(1e-8, 1e-4 x) and kept in [0, K_{i+1}], as toppra does. Where the second term binds,
    x_{i+1} is K_{i+1} so lowered ("on track") whatever x_i was; the loop steps only through
    the stages where the rows bind (accelerating from rest or out of a dip of K).
    """
    two_delta = 2.0 * delta
    track = np.minimum(k_up, np.maximum(np.maximum(k_up - _X_MARGIN, 0.9999 * k_up), 0.0))
    u_track = (k_up[1:] - track[:-1]) / two_delta
    follows = np.min(r_up - c_up * track[:-1, None], axis=1) >= u_track
    n = delta.size
    next_stop = np.minimum.accumulate(np.where(follows, n, np.arange(n))[::-1])[::-1].tolist()
    lines = _StageLines(-c_up, r_up, k_up[:-1], descending=False)
    xs, us, tds, ks = track.tolist(), u_track.tolist(), two_delta.tolist(), k_up.tolist()
    x, i, on_track = 0.0, 0, False
    while i < n:
        if on_track and follows[i]:
            i = next_stop[i]
            x = xs[i]
            continue
        rows = lines.lowest(i, x)
        to_track = (ks[i + 1] - x) / tds[i]
        if rows >= to_track:
            us[i], x, on_track = to_track, xs[i + 1], True
        else:
            x_next = x + tds[i] * rows
            x_next = max(x_next - _X_MARGIN, 0.9999 * x_next)
            us[i], x, on_track = rows, min(ks[i + 1], max(x_next, 0.0)), False
            xs[i + 1] = x
        i += 1
    xs[0] = 0.0
    return np.array(xs), np.array(us)
