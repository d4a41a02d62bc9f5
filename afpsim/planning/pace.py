"""Acceleration-aware refinement of the route's psi(s): a shorter lay-up on the same exact poses.

The DP's time term sees only the joints' velocity limits, per stage; the lay-up
time (:mod:`afpsim.planning.timing`, TOPP-RA) is bound by the acceleration
limits too, so a route whose joints bend sharply is slower than one that winds
evenly. Here the change of psi(s) is a cubic spline in arc length (knots every
``plan.pace_knot_m``; the route's first and last node kept, its slope there
free) whose knot values and end slopes minimise a time estimate, every other joint from the closed form on the
route's wrist branch. The estimate, on every ``plan.pace_stride``-th course
sample, is the time lost against the lay-up speed v:

    J = sum_i h_i * sum_j [ hinge(|q_j'| / V_j - 1/v) + hinge(sqrt(|q_j''| / A_j) - 1/v) ]
        + v * max_j |q_j'| / A_j at both ends (the ramps from and to rest)

where V_j / |q_j'| is the velocity bound of ds/dt and sqrt(A_j / |q_j''|) the
TOPP bound from the path's curvature (V, A the limits times
``plan.limit_fraction``), hinge(x) = max(x, 0) with a rounded corner. q(psi),
dq/dpsi and the gradient are analytic in the closed form's coefficients, so
an evaluation is a few dozen numpy operations on ~100-150 points; a projected
BFGS (``plan.pace_iterations``) minimises it over the knots, then
:data:`END_ITERATIONS` more over the knots and the end slopes (the ramps from
and to rest: a mandrel that turns slowly at the ends shortens them). Joint limits and the wrist
singularity enter as quadratic penalties inside the optimisation and as hard
checks after it: every joint is recomputed from the closed form at every course
sample (exact poses), and wherever a joint limit, the singularity floor or the
column bodies' minimum clearance fails, the change is pulled back towards the
input route until none does. The result replaces the input only when its
estimate on every sample is lower, and the planner keeps it only when the exact
time parameterization lays it faster too (the estimate can rank two close paths
wrongly; :func:`afpsim.planning.planner.plan_course`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline, PPoly
from scipy.ndimage import gaussian_filter1d

from afpsim._jit import plain
from afpsim.config import Config
from afpsim.machine import Machine
from afpsim.paths import Course
from afpsim.planning.clearance import ClearancePlan
from afpsim.planning.pace_kernel import objective
from afpsim.planning.refine import BranchPath

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

SOFT = 0.02
"""Width of the rounded corner of the time excess [s/m]."""
TINY = 1.0e-12
"""Smooths |x| at 0."""
PENALTY = 1.0e3
"""Weight of the quadratic limit and singularity penalties [s per unit^2]."""
FIRST_STEP = 0.05
"""Largest change of a knot in the first step [rad]."""
TOLERANCE = 1.0e-4
"""Relative decrease of the estimate below which the optimisation stops."""
END_ITERATIONS = 4
"""Quasi-Newton iterations once the end slopes are free too."""


@dataclass(frozen=True)
class Pace:
    """The time estimate of a path and what it needs.

    Attributes:
        v_cap: Lay-up speed [m/s].
        v: Joint velocity limits times the limit fraction ``(7,)``.
        a: Joint acceleration limits times the limit fraction ``(7,)``.
    """

    v_cap: float
    v: FloatArray
    a: FloatArray

    def estimate(self, s: FloatArray, q: FloatArray) -> tuple[float, FloatArray]:
        """Time estimate [s] of joints ``q (n, 7)`` at arc lengths ``s (n,)`` and its gradient ``(n, 7)``."""
        return self.at(s)(q)

    def at(self, s: FloatArray) -> Callable[[FloatArray], tuple[float, FloatArray]]:
        """:meth:`estimate` at fixed arc lengths ``s (n,)`` [m], what depends on them alone computed once."""
        h = np.diff(s)
        hm = 0.5 * (h[1:] + h[:-1])
        ih, ihm = (1.0 / h)[:, None], (1.0 / hm)[:, None]
        iv, ia = 1.0 / self.v, 1.0 / self.a
        hiv = h[:, None] * iv
        inv, v_cap = 1.0 / self.v_cap, self.v_cap

        def f(q: FloatArray) -> tuple[float, FloatArray]:
            d1 = q[1:] - q[:-1]
            d1 *= ih  # (n-1, 7) at the midpoints
            d2 = d1[1:] - d1[:-1]
            d2 *= ihm  # (n-2, 7) at the interior samples
            # 1/bound of every term: |q'|/V (velocity) and sqrt(|q''|/A) (curvature), smooth at 0
            a1 = np.sqrt(d1 * d1 + TINY)
            a2 = np.sqrt(d2 * d2 + TINY)
            r2 = np.sqrt(a2 * ia)
            e1, ge1 = _hinge(a1 * iv - inv)
            e2, ge2 = _hinge(r2 - inv)
            J = float((h @ e1).sum() + (hm @ e2).sum())
            g1 = ge1 * d1 / a1 * hiv  # dJ/dq'
            g2 = ge2 * d2 / (r2 * a2) * (0.5 * ia)  # dJ/dq'' / hm
            # ramps from and to rest: v_cap / (min_j A_j / |q_j'|), a smooth max over the joints
            for i in (0, -1):
                x = d1[i] * ia
                w = x * x
                w4 = w * w
                m = float(w4 @ w4) ** 0.125
                J += v_cap * m
                if m > 0.0:
                    g1[i] += (v_cap * m**-7 * ia) * (w4 * w * x)
            # back through d2 = diff(d1) / hm and d1 = diff(q) / h
            g1[1:] += g2
            g1[:-1] -= g2
            g1 *= ih
            gq = np.empty_like(q)
            gq[0] = -g1[0]
            np.subtract(g1[:-1], g1[1:], out=gq[1:-1])
            gq[-1] = g1[-1]
            return J, gq

        return f


def _hinge(x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """max(x, 0) with its corner rounded over a width of SOFT [s/m] (quadratic there), and its derivative
    (``x`` is overwritten)."""
    y = np.maximum(x, 0.0)
    np.minimum(y, SOFT, out=y)
    x -= SOFT
    np.maximum(x, 0.0, out=x)
    x += y * y * (0.5 / SOFT)
    y *= 1.0 / SOFT
    return x, y


def pace_refine(
    path: BranchPath,
    s: FloatArray,
    q: FloatArray,
    machine: Machine,
    pace: Pace,
    min_sin_theta6: float,
    ok: Callable[[FloatArray], BoolArray] | None = None,
    *,
    stride: int = 8,
    iterations: int = 20,
    reach: float = 0.6,
    knot_m: float = 0.08,
) -> FloatArray | None:
    """A psi(s) with a lower time estimate than the path ``q (N, 7)``; None when none is found.

    Args:
        path: The closed form at every course sample on the route's wrist branches.
        s: Arc length of every course sample ``(N,)`` [m].
        q: The refined route's joints ``(N, 7)`` (exact, inside every limit).
        machine: Limits and the wrist's offset.
        pace: The time estimate.
        min_sin_theta6: Singularity floor.
        ok: Extra check of a joint path ``(N, 7)``, True where a sample is acceptable (the clearance).
        stride: Course samples per point of the estimate during the optimisation.
        iterations: Quasi-Newton iteration cap.
        reach: Largest change of a knot of psi [rad].
        knot_m: Knot spacing of the cubic spline that changes psi [m of arc length].

    Returns:
        The joints ``(N, 7)`` from the closed form on the new psi(s), inside every limit.
    """
    N = len(s)
    if N < 8:
        return None
    full = path.near(q[:, 6])
    lo, hi = machine.lower.copy(), machine.upper.copy()
    theta = machine.joints[5].theta
    floor = min_sin_theta6 * 1.05
    basis = _change_basis(s, knot_m)

    def objective(sub: NDArray[np.int64], columns: slice) -> Callable[[FloatArray], tuple[float, FloatArray]]:
        """The estimate on samples ``sub`` plus quadratic penalties of limit and singularity violations, as a
        function of the coefficients of the basis' ``columns``, and its gradient."""
        B = np.ascontiguousarray(basis(s[sub])[:, columns])
        return pace_objective(full.take(sub), pace, s[sub], q[sub, 0], B, lo, hi, theta, floor)

    # every stride-th sample and the two at either end: the ramps' term then sees the end slope as the
    # full-sample check after the optimisation does, not a mean over a whole stride
    sub = np.unique(np.concatenate([np.arange(0, N, stride), [1, N - 2, N - 1]]))
    # first the knots with the end slopes held, then everything from there: the end slopes alone trade
    # the ramps from and to rest against the course's middle, which a start from the route does poorly
    x = _bfgs(objective(sub, slice(0, -2)), np.zeros(basis.c.shape[2] - 2), reach, iterations)
    if iterations > 0:
        x = _bfgs(objective(sub, slice(None)), np.append(x, [0.0, 0.0]), reach, END_ITERATIONS)
    delta = PPoly(basis.c @ x, basis.x)(s)
    delta[[0, -1]] = 0.0  # the spline's value at its end knots, without rounding
    return _pull_back(full, s, q, delta, machine, min_sin_theta6, pace, ok)


Objective = Callable[[FloatArray], tuple[float, FloatArray]]


def pace_objective(
    part: BranchPath,
    pace: Pace,
    s: FloatArray,
    psi0: FloatArray,
    B: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    theta: float,
    floor: float,
) -> Objective:
    """The pace objective of points at arc lengths ``s (m,)`` [m] as a function of the change's coefficients.

    The estimate of the joints ``part.joints_and_slope(psi0 + B @ x)`` (``psi0 (m,)`` [rad], ``B (m, K)``)
    plus :data:`PENALTY` times the squared excursions past the joint limits ``lo``, ``hi`` ``(7,)`` and below
    the singularity ``floor`` of ``|sin(q6 + theta)|``; returns ``fun(x) -> (J, dJ/dx (K,))``, one call of
    :func:`afpsim.planning.pace_kernel.objective` an evaluation (the vectorised reference is the tests').
    """
    f = plain
    args = (
        f(psi0, dtype=float),
        f(B, dtype=float),
        f(part.C0),
        f(part.C1),
        f(part.C2),
        f(part.flip),
        f(part.offset, dtype=float),
        f(part.q7_near, dtype=float),
        f(np.diff(s)),
        1.0 / pace.v,
        1.0 / pace.a,
        float(pace.v_cap),
        f(lo, dtype=float),
        f(hi, dtype=float),
        float(theta),
        float(floor),
        PENALTY,
        SOFT,
        TINY,
    )

    def fun(x: FloatArray) -> tuple[float, FloatArray]:
        J, g = objective(f(x, dtype=float), *args)
        return float(J), g

    return fun


def _change_basis(s: FloatArray, knot_m: float) -> PPoly:
    """The change of psi's basis over arc lengths ``s (N,)`` [m]: K columns, K - 2 knots then 2 end slopes.

    Cubic splines with knots every ``knot_m`` that are zero at both ends, so the route's first and last
    nodes stay (the part sequencer's transits start and end there): a clamped spline per interior knot
    (one at that knot, zero and level at the ends), then one per end with slope there and zero at every
    knot, scaled to a largest value of 1 [rad] like the knot columns.
    """
    K = max(4, int(round((s[-1] - s[0]) / knot_m)) + 1)
    knots = np.linspace(s[0], s[-1], K)
    values = np.zeros((K, K))
    values[1 : K - 1, : K - 2] = np.eye(K - 2)
    start, end = np.zeros(K), np.zeros(K)
    start[K - 2] = end[K - 1] = 1.0
    spline = CubicSpline(knots, values, bc_type=((1, start), (1, end)))
    scale = np.ones(K)
    scale[K - 2 :] = 1.0 / np.abs(PPoly(spline.c[..., K - 2 :], knots)(s)).max(axis=0)
    return PPoly(spline.c * scale, knots)


def _pull_back(
    full: BranchPath,
    s: FloatArray,
    q: FloatArray,
    delta: FloatArray,
    machine: Machine,
    min_sin_theta6: float,
    pace: Pace,
    ok: Callable[[FloatArray], BoolArray] | None,
) -> FloatArray | None:
    """The input psi plus ``lam * delta``, lam shrunk where a sample fails; None when it is no faster."""
    lo, hi = machine.lower, machine.upper
    lam = np.ones_like(delta)
    estimate = pace.at(s)
    before = estimate(q)[0]
    for _ in range(12):
        psi = q[:, 0] + lam * delta
        qq = full.joints(psi)
        qq[psi == q[:, 0]] = q[psi == q[:, 0]]  # where psi is unchanged, exactly the input
        sin6 = np.abs(np.sin(machine.theta6(qq)))
        bad = np.any((qq < lo) | (qq > hi), axis=1) | (sin6 < min_sin_theta6)
        if ok is not None and not bad.any():
            bad = ~ok(qq)
        if not bad.any():
            return qq if estimate(qq)[0] < before else None
        grow = np.convolve(bad.astype(float), np.ones(41), mode="same") > 0
        lam = np.where(grow, 0.5 * lam, lam)
        lam[bad & (lam < 1e-2)] = 0.0
        lam = np.minimum(lam, gaussian_filter1d(lam, 10.0, mode="nearest"))
    return None


def _bfgs(
    fun: Callable[[FloatArray], tuple[float, FloatArray]], x: FloatArray, reach: float, iterations: int
) -> FloatArray:
    """Projected BFGS with backtracking on the box ``|x| <= reach``: a few dozen variables, so a dense inverse
    Hessian (scipy's L-BFGS-B calls threaded BLAS that a busy machine makes 10x slower)."""
    f, g = fun(x)
    H = np.eye(x.size) * (FIRST_STEP / max(float(np.max(np.abs(g))), 1e-12))
    for _ in range(iterations):
        d = -H @ g
        stuck = ((x <= -reach) & (d < 0.0)) | ((x >= reach) & (d > 0.0))
        d[stuck] = 0.0
        if g @ d >= 0.0:
            d = np.where(stuck, 0.0, -g) * (FIRST_STEP / max(float(np.max(np.abs(g))), 1e-12))
        step, improved = 1.0, False
        while step > 1e-4:
            xn = np.clip(x + step * d, -reach, reach)
            fn, gn = fun(xn)
            if fn <= f + 1e-4 * float(g @ (xn - x)):
                improved = True
                break
            step *= 0.5
        if not improved:
            break
        sk, yk = xn - x, gn - g
        sy = float(sk @ yk)
        if sy > 1e-12:
            Hy = H @ yk
            H = H + ((sy + yk @ Hy) / sy**2) * np.outer(sk, sk) - (np.outer(Hy, sk) + np.outer(sk, Hy)) / sy
        done = f - fn <= TOLERANCE * max(abs(f), 1e-9)
        x, f, g = xn, fn, gn
        if done:
            break
    return x


def column_check(guard: ClearancePlan, machine: Machine) -> Callable[[FloatArray], BoolArray] | None:
    """The column bodies' hard clearance minimum at every sample of a joint path (None when the guard is off)."""
    if guard.mode == "off":
        return None
    bodies = guard.model.column_bodies

    def ok(q: FloatArray) -> BoolArray:
        c = guard.column_along(q[:, 0])
        good = np.ones(q.shape[0], dtype=bool)
        for b, body in enumerate(bodies):
            good &= c[b] >= body.min_clearance
        return good

    return ok


def faster_route(
    cfg: Config,
    machine: Machine,
    course: Course,
    path: BranchPath,
    refined: tuple[FloatArray, FloatArray],
    guard: ClearancePlan,
) -> tuple[FloatArray, FloatArray]:
    """The refined path ``(q (N, 7), |sin theta6| (N,))`` reshaped by :func:`pace_refine` (``plan.pace_*``),
    or unchanged where that finds nothing faster."""
    p = cfg.plan
    f = p.limit_fraction
    pace = Pace(cfg.process.layup_speed_m_s, f * machine.velocity_limits, f * machine.acceleration_limits)
    q = pace_refine(
        path,
        course.arc_length,
        refined[0],
        machine,
        pace,
        p.min_sin_theta6,
        column_check(guard, machine),
        stride=p.pace_stride,
        iterations=p.pace_iterations,
        knot_m=p.pace_knot_m,
    )
    return refined if q is None else (q, np.abs(np.sin(machine.theta6(q))))
