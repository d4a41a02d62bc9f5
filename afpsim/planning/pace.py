"""Acceleration-aware refinement of the route's psi(s): a shorter lay-up on the same exact poses.

The DP's time term sees only the joints' velocity limits, per stage; the lay-up
time (:mod:`afpsim.planning.timing`) is bound by the acceleration limits too,
so a route whose joints bend sharply is slower than one that winds evenly.
Here psi at a subsample of the course (every ``stride``-th sample) is the
variable of a continuous optimisation (L-BFGS-B) of a time estimate, every
other joint from the closed form on the route's wrist branch:

    J(psi) = sum_i h_i * (v^-p + sum_j (|q_j'|/V_j)^p + sum_j (|q_j''|/A_j)^(p/2))^(1/p)
             + the ramps from and to rest, v * max_j |q_j'| / A_j at both ends,

the integral of ds / ds/dt with ds/dt the smooth minimum of the lay-up speed v,
the velocity bounds V_j / |q_j'| and the TOPP curvature bounds
sqrt(A_j / |q_j''|) (V, A the limits times ``plan.limit_fraction``). q(psi),
dq/dpsi and the gradient are analytic in the closed form's coefficients (a
few numpy operations on ~200 points per evaluation). Joint limits and the
wrist singularity enter as quadratic penalties inside the optimisation and as
hard checks after it: psi(s) is interpolated to every course sample, every
joint recomputed from the closed form (exact poses), and wherever a joint
limit, the singularity floor or the machine-part clearance fails, the change
is pulled back towards the input route until none does. The result replaces
the input only when its estimate J on every sample is lower.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline
from scipy.ndimage import gaussian_filter1d

from afpsim.config import Config
from afpsim.machine import Machine
from afpsim.paths import Course
from afpsim.planning.clearance import ClearancePlan
from afpsim.planning.manifold import TWO_PI, ClosedFormIK, wrap_angle
from afpsim.proxies import column_clearance, column_up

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
        h = np.diff(s)
        d1 = np.diff(q, axis=0) / h[:, None]  # (n-1, 7) at the midpoints
        hm = 0.5 * (h[1:] + h[:-1])
        d2 = np.diff(d1, axis=0) / hm[:, None]  # (n-2, 7) at the interior samples
        inv = 1.0 / self.v_cap
        # 1/bound of every term: |q'|/V (velocity) and sqrt(|q''|/A) (curvature), smooth at 0
        a1 = np.sqrt(d1 * d1 + TINY)
        r1 = a1 / self.v
        a2 = np.sqrt(d2 * d2 + TINY)
        r2 = np.sqrt(a2 / self.a)
        e1, ge1 = _hinge(r1 - inv)
        e2, ge2 = _hinge(r2 - inv)
        J = float(h @ e1.sum(axis=1) + hm @ e2.sum(axis=1))
        g1 = h[:, None] * ge1 * d1 / (a1 * self.v)
        g2 = hm[:, None] * ge2 * 0.5 / r2 * d2 / (a2 * self.a)
        # ramps from and to rest: v_cap / (min_j A_j / |q_j'|), a smooth max over the joints
        for i in (0, -1):
            w = (d1[i] / self.a) ** 2
            m = float(np.sum(w**4)) ** 0.125
            J += self.v_cap * m
            if m > 0.0:
                g1[i] += self.v_cap * m ** (-7) * w**3 * d1[i] / self.a**2
        # back through d2 = diff(d1) / hm and d1 = diff(q) / h
        gd1 = g1.copy()
        t = g2 / hm[:, None]
        gd1[1:] += t
        gd1[:-1] -= t
        t = gd1 / h[:, None]
        gq = np.zeros_like(q)
        gq[1:] += t
        gq[:-1] -= t
        return J, gq


def _hinge(x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """max(x, 0) with its corner rounded over a width of SOFT [s/m] (quadratic there), and its derivative."""
    y = np.clip(x, 0.0, SOFT)
    return y * y * (0.5 / SOFT) + np.maximum(x - SOFT, 0.0), y * (1.0 / SOFT)


class BranchPath:
    """Closed-form joints of fixed poses on fixed wrist branches as a function of psi, and dq/dpsi.

    The closed form's eight coefficient rows per pose are linear in (1, cos psi, sin psi)
    (:meth:`ClosedFormIK.coefficients`): x, y, z are rows 0-2 and the wrist angles are
    atan2 of rows 3-7, so the derivative is analytic.

    Args:
        ik: The closed form.
        machine: The cell (the wrist joints' D-H offsets).
        T: Poses in M ``(n, 4, 4)``.
        branch: Wrist branch per pose ``(n,)`` (0: b = +1, 1: b = -1).
        q7_near: wrist3 to stay near per pose ``(n,)`` [rad].
    """

    def __init__(
        self, ik: ClosedFormIK, machine: Machine, T: FloatArray, branch: NDArray[np.int64], q7_near: FloatArray
    ) -> None:
        C = ik.coefficients(T)  # (n, 8, 3)
        self.C0, self.C1, self.C2 = (np.ascontiguousarray(C[..., k]) for k in range(3))
        self.sign = np.where(np.asarray(branch) == 0, 1.0, -1.0)
        self.flip = np.asarray(branch) != 0
        self.offset = np.array([machine.joints[i].theta for i in (4, 5, 6)])
        self.q7_near = q7_near

    def joints(self, psi: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Joints ``(n, 7)`` at ``psi (n,)`` and their derivative dq/dpsi ``(n, 7)``."""
        c, s = np.cos(psi)[:, None], np.sin(psi)[:, None]
        C0, C1, C2 = self.C0, self.C1, self.C2
        e = C0 + C1 * c + C2 * s  # (n, 8): every row at psi
        d = C2 * c - C1 * s  # and its derivative
        n = len(psi)
        q, dq = np.empty((n, 7)), np.empty((n, 7))
        q[:, 0], dq[:, 0] = psi, 1.0
        q[:, 1:4], dq[:, 1:4] = e[:, :3], d[:, :3]
        r2 = e[:, 3] ** 2 + e[:, 4] ** 2
        s6 = np.sqrt(r2)
        ds6 = (e[:, 3] * d[:, 3] + e[:, 4] * d[:, 4]) / s6
        w = np.stack([np.arctan2(e[:, 4], e[:, 3]), np.arctan2(s6, e[:, 5]), np.arctan2(e[:, 7], e[:, 6])], -1)
        dq[:, 4] = (e[:, 3] * d[:, 4] - e[:, 4] * d[:, 3]) / r2
        dq[:, 5] = self.sign * (e[:, 5] * ds6 - s6 * d[:, 5]) / (r2 + e[:, 5] ** 2)
        dq[:, 6] = (e[:, 6] * d[:, 7] - e[:, 7] * d[:, 6]) / (e[:, 6] ** 2 + e[:, 7] ** 2)
        w = wrap_angle(w - self.offset)
        # the b = -1 branch: wrist1 and wrist3 turned by pi, theta6 mirrored (as IKSolutions.branch_wrist)
        w[:, 0] = np.where(self.flip, w[:, 0] - np.copysign(np.pi, w[:, 0]), w[:, 0])
        w[:, 2] = np.where(self.flip, w[:, 2] - np.copysign(np.pi, w[:, 2]), w[:, 2])
        w[:, 1] = np.where(self.flip, wrap_angle(-w[:, 1] - 2.0 * self.offset[1]), w[:, 1])
        q[:, 4:7] = w
        q[:, 6] += TWO_PI * np.round((self.q7_near - q[:, 6]) / TWO_PI)
        return q, dq


def _penalty(
    q: FloatArray, sin6: FloatArray, lo: FloatArray, hi: FloatArray, floor: float
) -> tuple[float, FloatArray, FloatArray]:
    """Quadratic penalty of limit and singularity violations, and its gradients in q and |sin theta6|."""
    over = np.clip(q - hi, 0.0, None) - np.clip(lo - q, 0.0, None)
    under = np.clip(floor - sin6, 0.0, None)
    value = PENALTY * float(np.sum(over**2) + np.sum(under**2))
    return value, 2.0 * PENALTY * over, -2.0 * PENALTY * under


def pace_refine(
    ik: ClosedFormIK,
    T: FloatArray,
    s: FloatArray,
    q: FloatArray,
    branch: NDArray[np.int64],
    machine: Machine,
    pace: Pace,
    min_sin_theta6: float,
    ok: Callable[[FloatArray], BoolArray] | None = None,
    *,
    stride: int = 4,
    iterations: int = 60,
    reach: float = 0.6,
    knot_m: float = 0.08,
    pin_ends: bool = False,
) -> FloatArray | None:
    """A psi(s) with a lower time estimate than the path ``q (N, 7)``; None when none is found.

    Args:
        ik, T, s: The closed form, every course pose ``(N, 4, 4)`` and arc length ``(N,)`` [m].
        q: The refined route's joints ``(N, 7)`` (exact, inside every limit).
        branch: Its wrist branch per sample ``(N,)``.
        machine: Limits and the wrist's offset.
        pace: The time estimate.
        min_sin_theta6: Singularity floor.
        ok: Extra check of a joint path ``(N, 7)``, True where a sample is acceptable (the clearance).
        stride: Course samples per optimisation point.
        iterations: L-BFGS-B iteration cap.
        reach: Largest change of psi [rad].

    Returns:
        The joints ``(N, 7)`` from the closed form on the new psi(s), inside every limit.
    """
    N = len(s)
    if N < 8:
        return None
    sub = np.unique(np.append(np.arange(0, N, stride), N - 1))
    path = BranchPath(ik, machine, T[sub], branch[sub], q[sub, 6])
    lo, hi = machine.lower.copy(), machine.upper.copy()
    theta = machine.joints[5].theta
    floor = min_sin_theta6 * 1.05
    ss, psi0 = s[sub], q[sub, 0]

    def fun(psi: FloatArray) -> tuple[float, FloatArray]:
        qq, dq = path.joints(psi)
        J, gq = pace.estimate(ss, qq)
        sin6 = np.abs(np.sin(qq[:, 5] + theta))
        pen, gq_pen, g_sin = _penalty(qq, sin6, lo, hi, floor)
        gq = gq + gq_pen
        gq[:, 5] += g_sin * np.sign(np.sin(qq[:, 5] + theta)) * np.cos(qq[:, 5] + theta)
        return J + pen, np.einsum("ij,ij->i", gq, dq)

    K = max(4, int(round((s[-1] - s[0]) / knot_m)) + 1)
    knots = np.linspace(s[0], s[-1], K)
    free = slice(1, K - 1) if pin_ends else slice(0, K)
    basis = np.eye(K)[:, free]
    B = CubicSpline(knots, basis)(ss)  # (n, k): psi = psi0 + B x

    def fun_x(x: FloatArray) -> tuple[float, FloatArray]:
        J, g = fun(psi0 + B @ x)
        return J, B.T @ g

    x = _bfgs(fun_x, np.zeros(B.shape[1]), reach, iterations)
    delta = CubicSpline(knots, basis @ x)(s)
    return _pull_back(ik, T, s, q, branch, delta, machine, min_sin_theta6, pace, ok)


def _pull_back(
    ik: ClosedFormIK,
    T: FloatArray,
    s: FloatArray,
    q: FloatArray,
    branch: NDArray[np.int64],
    delta: FloatArray,
    machine: Machine,
    min_sin_theta6: float,
    pace: Pace,
    ok: Callable[[FloatArray], BoolArray] | None,
) -> FloatArray | None:
    """The input psi plus ``lam * delta``, lam shrunk where a sample fails; None when it is no faster."""
    lo, hi = machine.lower, machine.upper
    lam = np.ones_like(delta)
    before = pace.estimate(s, q)[0]
    for _ in range(12):
        qq = ik.solve_slot(T, q[:, 0] + lam * delta, branch, q[:, 6])
        sin6 = np.abs(np.sin(machine.theta6(qq)))
        bad = np.any((qq < lo) | (qq > hi), axis=1) | (sin6 < min_sin_theta6)
        if ok is not None and not bad.any():
            bad = ~ok(qq)
        if not bad.any():
            return qq if pace.estimate(s, qq)[0] < before else None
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
        c = column_clearance(guard.model, guard.wc, column_up(machine, q[:, 0]))
        good = np.ones(q.shape[0], dtype=bool)
        for b, body in enumerate(bodies):
            good &= c[b] >= body.min_clearance
        return good

    return ok


def faster_route(
    cfg: Config,
    machine: Machine,
    course: Course,
    T: FloatArray,
    ik: ClosedFormIK,
    branch: NDArray[np.int64],
    refined: tuple[FloatArray, FloatArray],
    guard: ClearancePlan,
) -> tuple[FloatArray, FloatArray]:
    """The refined path ``(q (N, 7), |sin theta6| (N,))`` reshaped by :func:`pace_refine` (``plan.pace_*``),
    or unchanged where that finds nothing faster."""
    p = cfg.plan
    pace = Pace(
        cfg.process.layup_speed_m_s,
        p.limit_fraction * machine.velocity_limits,
        p.limit_fraction * machine.acceleration_limits,
    )
    q = pace_refine(
        ik,
        T,
        course.arc_length,
        refined[0],
        branch,
        machine,
        pace,
        p.min_sin_theta6,
        column_check(guard, machine),
        stride=p.pace_stride,
        iterations=p.pace_iterations,
        knot_m=p.pace_knot_m,
        pin_ends=True,
    )
    return refined if q is None else (q, np.abs(np.sin(machine.theta6(q))))
