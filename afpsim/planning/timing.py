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
toppra's spline (scipy's not-a-knot CubicSpline), joint velocity bounds at the
gridpoints, and acceleration bounds ``|q'(s) u + q''(s) x| <= a`` at both ends
of each stage (toppra's default "interpolation" discretization: at ``s_i``
with ``(u, x_i)`` and at ``s_{i+1}`` with ``(u, x_i + 2 ds u)``), in
``u = s_ddot``, ``x = s_dot^2``:

- ``"toppra"``: the toppra library (TOPPRA, a Seidel LP per stage and pass),
  kept as the reference.
- ``"numpy"`` (default): the same LPs in closed form. Eliminating u
  (Fourier-Motzkin) turns the backward pass's LP "largest x_i from which some
  feasible u leads into [0, K_{i+1}]" into ``K_i = min(cap_i, min_p(offset_p +
  slope_p K_{i+1}))``. The caps (velocity cap, stopping at the next gridpoint,
  every pair of acceleration rows, found by Newton steps on the convex gap of
  the rows' u ranges) and the lines are computed for all stages at once. The
  backward pass walks only the chains of stages where K_{i+1} binds, the
  greedy forward pass (largest feasible u, toppra's 1e-8 margin on every next
  x) only the stages where acceleration binds; elsewhere x follows the
  controllable sets. It gives toppra's speeds to rounding (<= 1e-14 relative on
  the courses, tests/test_timing.py) with 6-10x less CPU time
  (benchmarks/bench_timing.py). Where speeds sink to toppra's absolute tolerances (x <
  1e-8 m^2/s^2 inside the path) or its forward step would find no feasible u,
  it hands the path to toppra, so such paths get toppra's answer or failure.
"""

from __future__ import annotations

from dataclasses import dataclass, field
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
_TINY = 1.0e-300  # divisor standing in for <= 0: the bound it gives is huge, never the lowest


@dataclass(frozen=True)
class Trajectory:
    """A time-parameterized joint path.

    Attributes:
        s: Waypoint arc lengths [m], ``(N,)``.
        q: Waypoint joint vectors, ``(N, 7)``.
        t_waypoints: Time at which each waypoint is passed [s], ``(N,)``.
        sd: Path speed ds/dt at each waypoint [m/s], ``(N,)``.
        duration: Total time [s].
        spline: The not-a-knot cubic spline q(s) through the waypoints if known (built on first use otherwise).
    """

    s: FloatArray
    q: FloatArray
    t_waypoints: FloatArray
    sd: FloatArray
    duration: float
    spline: CubicSpline | None = field(default=None, repr=False, compare=False)

    @cached_property
    def _spline(self) -> CubicSpline:
        """q(s) through the waypoints, built once (every sample, CSV and report reads it)."""
        if self.spline is not None:
            return self.spline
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
            library, the reference); they agree to rounding (~1e-14 relative).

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
    # the path's spline (toppra's interpolator): the numpy solver reads its derivatives, the trajectory its
    # joint columns (a cubic spline solves every column on its own: the same numbers as one of q alone)
    spline = CubicSpline(s, path_q, bc_type="not-a-knot") if solver == "numpy" else None
    sd = _speeds_numpy(s, path_q, vlim, alim, spline) if spline is not None else None
    if sd is None:
        sd = _speeds_toppra(s, path_q, vlim, alim)
    if sd is None or not np.all(np.isfinite(sd)):
        raise InfeasiblePathError("time parameterization failed: no velocity profile meets the joint limits")
    sd = np.maximum(sd, 0.0)
    dt = 2.0 * np.diff(s) / np.maximum(sd[:-1] + sd[1:], 1e-12)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    joints = None
    if spline is not None:
        joints = CubicSpline.construct_fast(
            np.ascontiguousarray(spline.c[..., : q.shape[1]]), spline.x, spline.extrapolate, 0
        )
    return Trajectory(s=s, q=q, t_waypoints=t, sd=sd, duration=float(t[-1]), spline=joints)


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


def _speeds_numpy(
    s: FloatArray, path_q: FloatArray, vlim: FloatArray, alim: FloatArray, spline: CubicSpline | None = None
) -> FloatArray | None:
    """Gridpoint speeds ds/dt [m/s] ``(N,)``, toppra's problem in closed form; None: ask toppra.

    Per-stage arrays are laid out ``(rows, stages)``, so that every min or max over a stage's
    rows is a fast reduction over the first axis.

    Args:
        s: Gridpoints [m] ``(N,)``.
        path_q: Path coordinates at the gridpoints ``(N, D)`` (joints, then s).
        vlim, alim: Velocity and acceleration limits ``(D,)``.
        spline: The not-a-knot cubic spline of ``path_q`` over ``s`` if built already.
    """
    dq, ddq = _path_derivatives(s, path_q, spline)
    delta = np.diff(s)
    if not (np.isfinite(dq).all() and np.isfinite(ddq).all()) or 2.0 * delta.min() <= _A_TINY:
        return None
    dq_t, ddq_t = np.ascontiguousarray(dq.T), np.ascontiguousarray(ddq.T)
    alpha, beta, bound = _stage_rows(delta, dq_t, ddq_t, alim)
    cap, slope, offset = _stage_bounds(delta, alpha, beta, bound, _velocity_cap(dq_t[:, :-1], vlim))
    k_up = _controllable_sets(cap, slope, offset)
    if not np.isfinite(k_up).all() or (k_up.size > 2 and k_up[1:-1].min() < _X_RESOLUTION):
        return None
    r_up, c_up = _forward_rows(alpha, beta, bound)
    x, u = _forward_pass(delta, k_up, r_up, c_up)
    # toppra's forward step fails where the lowest feasible u (rows, x_{i+1} >= 0) exceeds the largest
    u_low = np.maximum((-r_up - c_up * x[:-1]).max(axis=0), -x[:-1] / (2.0 * delta))
    if not (np.isfinite(x).all() and np.all(u_low <= u)):
        return None
    return np.sqrt(x)


def _path_derivatives(
    s: FloatArray, path_q: FloatArray, spline: CubicSpline | None = None
) -> tuple[FloatArray, FloatArray]:
    """q'(s) and q''(s) at the gridpoints ``(N, D)``, bit for bit those of toppra's SplineInterpolator.

    Its spline is scipy's not-a-knot CubicSpline, differentiated as PPolys: at a knot
    starting a piece they are that piece's coefficients c1 and 2 c2, read here directly;
    the last knot is evaluated as toppra evaluates it.
    """
    spline = CubicSpline(s, path_q, bc_type="not-a-knot") if spline is None else spline
    d1 = spline.derivative()
    dq = np.concatenate([spline.c[2], d1(s[-1:])])
    ddq = np.concatenate([2.0 * spline.c[1], d1.derivative()(s[-1:])])
    return dq, ddq


def _velocity_cap(dq_t: FloatArray, vlim: FloatArray) -> FloatArray:
    """Cap on x [m^2/s^2] ``(n,)`` from the velocity limits and q' ``(D, n)``, rounded as toppra's cython rounds it.

    toppra holds the largest speed and its square in float32.
    """
    with np.errstate(divide="ignore", over="ignore"):  # q' ~ 0 (a joint at rest): no cap, inf then _MAX_SD
        sd_max = np.minimum((vlim[:, None] / np.abs(dq_t)).min(axis=0), _MAX_SD).astype(np.float32)
    return np.minimum((sd_max * sd_max).astype(np.float64), _VAR_BOX)


def _stage_rows(
    delta: FloatArray, dq_t: FloatArray, ddq_t: FloatArray, alim: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Every stage's acceleration rows ``|alpha u + beta x| <= bound``: alpha >= 0, beta ``(2D, n)``, bound ``(2D, 1)``.

    Row p of stage i: coordinate p at s_i; row D + p: coordinate p at s_{i+1}, where
    x_{i+1} = x + 2 delta u. toppra's box |u| <= 1e8 is left out: the row of s itself
    (s' = 1, s'' = 0, bound 1e3) is tighter.
    """
    a = np.concatenate([dq_t[:, :-1], dq_t[:, 1:] + 2.0 * delta * ddq_t[:, 1:]])
    b = np.concatenate([ddq_t[:, :-1], ddq_t[:, 1:]])
    return np.abs(a), b * np.copysign(1.0, a), np.concatenate([alim, alim])[:, None]


def _stage_bounds(
    delta: FloatArray, alpha: FloatArray, beta: FloatArray, bound: FloatArray, x_cap: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Each stage's LP with u eliminated: ``K_i = min(cap_i, min_p(offset_pi + slope_pi K_{i+1}))``.

    Row p with d = alpha - 2 delta beta < 0 caps x at 2 delta bound / -d (x_{i+1} >= 0 must stay
    reachable); with d > 0 it is the line (2 delta bound + alpha K_{i+1}) / d (x_{i+1} <= K_{i+1}).

    Returns:
        cap ``(n,)`` [m^2/s^2]: the velocity cap, those caps, and every pair of rows (their u
        ranges must meet); slope [-] and offset [m^2/s^2] ``(2D, n)``: the lines (a row that is
        none: slope 0, offset huge).
    """
    two_delta_bound = 2.0 * delta * bound
    d = alpha - 2.0 * delta * beta
    with np.errstate(divide="ignore", over="ignore"):
        stop_cap = (two_delta_bound / np.maximum(-d, _TINY)).min(axis=0)
        d_line = np.maximum(d, _TINY)
        offset = two_delta_bound / d_line
        slope = alpha * ((d > 0.0) / d_line)
    return _pair_cap(alpha, beta, bound, np.minimum(x_cap, stop_cap)), slope, offset


def _pair_cap(alpha: FloatArray, beta: FloatArray, bound: FloatArray, cap: FloatArray) -> FloatArray:
    """Largest x <= cap [m^2/s^2] at which every row's u range still meets every other's, ``(n,)``.

    Row p allows u in [-r_p - c_p x, r_p - c_p x] (r = bound / alpha, c = beta / alpha; a row
    with alpha ~ 0 is the bound x <= bound / |beta|). The gap g(x) = max_p(-r_p - c_p x) -
    min_q(r_q - c_q x) is convex with g(0) < 0, its root the smallest pair crossing
    (r_p + r_q) / (c_q - c_p). Newton's method from x = cap steps down onto that root without
    overshooting, each step the crossing of the pair active at the current x, and stops where
    g <= 0 or x no longer falls. A crossing is at least the smaller of its rows' bound / |beta|
    (a mediant), so only stages where one of those is below cap take steps.
    """
    with np.errstate(
        divide="ignore", invalid="ignore", over="ignore"
    ):  # 0 / 0 (bound 0, beta 0) limits nothing: fmin skips it
        alone = bound / np.abs(beta)
    still = alpha <= _ALPHA_ZERO
    x = cap.copy()
    if still.any():
        x = np.minimum(x, np.fmin.reduce(np.where(still, alone, np.inf), axis=0))
    todo = np.flatnonzero(np.fmin.reduce(alone, axis=0) < x)
    if todo.size == 0:
        return x
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        r, c = bound / alpha[:, todo], beta[:, todo] / alpha[:, todo]
    if still.any():
        r[still[:, todo]], c[still[:, todo]] = np.inf, 0.0
    at = np.arange(todo.size)
    while at.size:
        rr, cc, xx = r[:, at], c[:, at], x[todo[at]]
        low, high = -rr - cc * xx, rr - cc * xx
        k = np.arange(at.size)
        p, q = low.argmax(axis=0), high.argmin(axis=0)
        over = low[p, k] > high[q, k]
        k, p, q, at = k[over], p[over], q[over], at[over]
        crossing = (rr[p, k] + rr[q, k]) / (cc[q, k] - cc[p, k])
        falls = crossing < x[todo[at]]
        x[todo[at[falls]]] = crossing[falls]
        at = at[falls]
    return x


def _forward_rows(alpha: FloatArray, beta: FloatArray, bound: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The forward pass's u <= r - c x per row ``(2D, n)``: r = bound / alpha, c = beta / alpha.

    The rows toppra's 1-D LP ignores (alpha <= 1e-10) get r = inf, c = 0.
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        r, c = bound / alpha, beta / alpha
    ignored = alpha <= _A_TINY
    if ignored.any():
        r[ignored], c[ignored] = np.inf, 0.0
    return r, c


_BLOCK = 32  # stages listed at first, twice as many each time the loop runs on into the next block


class _StageLines:
    """Each stage's lines ``offset + slope k`` [m^2/s^2] (``(rows, n)``), listed on demand for the scalar loops.

    Only the lines that can be lowest for k in [0, hi_i] are listed: a line above the
    lowest one at k = 0 at both ends of the range, or above the lowest one at k = hi at
    both ends, never is (two lines cross once). The loops visit few stages, so the
    lists are made a block at a time ahead of the loop's direction.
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
        runs_on = i == (self._start - 1 if self._descending else self._stop)
        self._block = 2 * self._block if runs_on else _BLOCK
        start = max(0, i - self._block + 1) if self._descending else i
        stop = i + 1 if self._descending else min(i + self._block, self._hi.size)
        slope, offset = self._slope[:, start:stop], self._offset[:, start:stop]
        cols = np.arange(stop - start)
        at_hi = offset + slope * self._hi[start:stop]
        lo_0, lo_hi = offset.argmin(axis=0), at_hi.argmin(axis=0)
        keep = (at_hi < at_hi[lo_0, cols]) & (offset < offset[lo_hi, cols])
        keep[lo_0, cols] = True
        keep[lo_hi, cols] = True
        counts = keep.sum(axis=0)
        order = np.argsort(~keep, axis=0, kind="stable")[: counts.max()]
        slopes = np.take_along_axis(slope, order, axis=0).T.tolist()
        offsets = np.take_along_axis(offset, order, axis=0).T.tolist()
        self._start, self._stop = start, stop
        self._lines = [(m[:n], o[:n]) for n, m, o in zip(counts.tolist(), slopes, offsets, strict=True)]


def _controllable_sets(cap: FloatArray, slope: FloatArray, offset: FloatArray) -> FloatArray:
    """Upper ends of the controllable sets K_i [m^2/s^2] ``(n + 1,)``, K_n = 0 (at rest at the end).

    K_i = cap_i wherever K_{i+1} >= free_from_i; the loop walks only the chains of stages
    that K_{i+1} bounds, each starting where even cap_{i+1} is below free_from_i.
    """
    with np.errstate(
        divide="ignore", invalid="ignore", over="ignore"
    ):  # a slope-0 line at cap gives nan: it never binds
        free_from = np.fmax.reduce((cap - offset) / slope, axis=0)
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
    follows = (r_up - c_up * track[:-1]).min(axis=0) >= u_track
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
