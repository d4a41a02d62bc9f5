"""From the route on the grid to exact joints at every course sample.

The DP stages (:func:`dp_stages`), the joints of a route from the closed form
(:func:`route_q`) and the smoothing of psi(s) inside the route's corridor
(:func:`refine`), with every joint recomputed from the closed form so the
planned tool pose is exact.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter1d

from afpsim.intervals import wrap_angle
from afpsim.machine import Machine
from afpsim.paths import Course
from afpsim.planning.manifold import TWO_PI, WRAPS, ClosedFormIK, IKSolutions
from afpsim.planning.selection import Route

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class BranchPath:
    """Closed-form joints of fixed poses on fixed wrist branches as a function of psi, and dq/dpsi.

    The closed form's eight coefficient rows per pose are affine in (1, cos psi, sin psi)
    (:meth:`ClosedFormIK.coefficients`): x, y, z are rows 0-2 and the wrist angles atan2
    of rows 3-7, so the joints at any psi cost a few numpy operations once the
    coefficients are known, and the derivative is analytic. The values are those of
    :meth:`ClosedFormIK.solve_slot` (to rounding).

    Attributes:
        C0, C1, C2: Coefficients of 1, cos psi and sin psi, each ``(n, 8)``.
        flip: Poses on the b = -1 branch ``(n,)``.
        offset: D-H theta offsets of wrist1..3 [rad] ``(3,)``.
        q7_near: wrist3 to stay near per pose ``(n,)`` [rad] (the theta7 + 2 pi k alternative closest to it).
    """

    C0: FloatArray
    C1: FloatArray
    C2: FloatArray
    flip: NDArray[np.bool_]
    offset: FloatArray
    q7_near: FloatArray

    @classmethod
    def of(
        cls,
        ik: ClosedFormIK,
        machine: Machine,
        T: FloatArray,
        branch: NDArray[np.int64],
        q7_near: FloatArray,
        C: FloatArray | None = None,
    ) -> BranchPath:
        """Poses ``T (n, 4, 4)`` in M on branch indices ``branch (n,)`` (0: b = +1, 1: b = -1).

        ``C``: the poses' ``ik.coefficients(T)`` ``(n, 8, 3)`` if known.
        """
        C = ik.coefficients(T) if C is None else C  # (n, 8, 3)
        C0, C1, C2 = (np.ascontiguousarray(C[..., k]) for k in range(3))
        offset = np.array([machine.joints[i].theta for i in (4, 5, 6)])
        return cls(C0, C1, C2, np.asarray(branch) != 0, offset, np.asarray(q7_near, dtype=float))

    def take(self, idx: NDArray[np.int64]) -> BranchPath:
        """The same for a subset of the poses."""
        return BranchPath(self.C0[idx], self.C1[idx], self.C2[idx], self.flip[idx], self.offset, self.q7_near[idx])

    def near(self, q7_near: FloatArray) -> BranchPath:
        """The same poses, staying near other wrist3 values ``(n,)``."""
        return dataclasses.replace(self, q7_near=np.asarray(q7_near, dtype=float))

    def joints(self, psi: FloatArray) -> FloatArray:
        """Joint vectors ``(n, 7)`` at mandrel angles ``psi (n,)`` [rad]."""
        return self._solve(psi, False)[0]

    def joints_and_slope(self, psi: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Joints ``(n, 7)`` at ``psi (n,)`` and their derivative dq/dpsi ``(n, 7)``."""
        q, dq = self._solve(psi, True)
        assert dq is not None
        return q, dq

    def _solve(self, psi: FloatArray, slope: bool) -> tuple[FloatArray, FloatArray | None]:
        c, s = np.cos(psi)[:, None], np.sin(psi)[:, None]
        e = self.C0 + self.C1 * c + self.C2 * s  # (n, 8): every row at psi
        n = len(psi)
        q = np.empty((n, 7))
        q[:, 0], q[:, 1:4] = psi, e[:, :3]
        r2 = e[:, 3] ** 2 + e[:, 4] ** 2
        s6 = np.sqrt(r2)
        w = np.stack([np.arctan2(e[:, 4], e[:, 3]), np.arctan2(s6, e[:, 5]), np.arctan2(e[:, 7], e[:, 6])])
        for i in range(3):
            if self.offset[i] != 0.0:
                w[i] = wrap_angle(w[i] - self.offset[i])
        # the b = -1 branch: wrist1 and wrist3 turned by pi, theta6 mirrored (as IKSolutions.branch_wrist)
        f = self.flip
        w1 = wrap_angle(-w[1] - 2.0 * self.offset[1]) if self.offset[1] else -w[1]
        q[:, 4] = np.where(f, w[0] - np.copysign(math.pi, w[0]), w[0])
        q[:, 5] = np.where(f, w1, w[1])
        q[:, 6] = np.where(f, w[2] - np.copysign(math.pi, w[2]), w[2])
        q[:, 6] += TWO_PI * np.round((self.q7_near - q[:, 6]) / TWO_PI)
        if not slope:
            return q, None
        d = self.C2 * c - self.C1 * s  # d(row)/dpsi
        dq = np.empty((n, 7))
        dq[:, 0], dq[:, 1:4] = 1.0, d[:, :3]
        ds6 = (e[:, 3] * d[:, 3] + e[:, 4] * d[:, 4]) / s6
        dq[:, 4] = (e[:, 3] * d[:, 4] - e[:, 4] * d[:, 3]) / r2
        dq[:, 5] = np.where(f, -1.0, 1.0) * (e[:, 5] * ds6 - s6 * d[:, 5]) / (r2 + e[:, 5] ** 2)
        dq[:, 6] = (e[:, 6] * d[:, 7] - e[:, 7] * d[:, 6]) / (e[:, 6] ** 2 + e[:, 7] ** 2)
        return q, dq


def route_q(ik: ClosedFormIK, T: FloatArray, psi: FloatArray, slot: NDArray[np.int64]) -> FloatArray:
    """Joint vectors of route nodes, ``(n, 7)``: poses ``(n, 4, 4)``, unwrapped psi [rad] and slots, each ``(n,)``."""
    # wrist3 nearest 0 is the branch's base value in [-pi, pi]; the slot's wrap adds 2 pi k
    q = ik.solve_slot(T, psi, slot // len(WRAPS), np.zeros(len(psi)))
    q[:, 6] += TWO_PI * np.asarray(WRAPS)[slot % len(WRAPS)]
    return q


def dp_stages(
    course: Course, grid: FloatArray, v_mandrel: float, layup_speed: float, min_band: int, *, even_end: bool = False
) -> NDArray[np.int64]:
    """Course samples the DP stages sit on: every m-th sample, and the last.

    On a grid of step dpsi the mandrel can only move whole samples per stage,
    so a one-sample band would quantise its speed to dpsi/dt or zero (a hoop
    at 0.5 m/s needs 2.4 rad/s; one 0.5 deg sample per 4 ms step allows 2.2).
    Stages m samples apart give a band of at least ``min_band`` samples, so
    the speed quantum is at most 1/min_band of the limit; the refinement puts
    the joints of the samples in between on the same closed form.

    ``even_end``: a last step shorter than half the stride is merged into the
    one before it (on a coarse grid a short last step allows the mandrel no
    move at all).
    """
    n = course.n_samples
    if n < 3:
        return np.arange(n)
    dt = float(np.mean(np.diff(course.arc_length))) / layup_speed
    dpsi = float(grid[1] - grid[0])
    m = max(1, math.ceil(min_band * dpsi / (v_mandrel * dt) - 1e-9))
    idx = np.arange(0, n, m)
    if idx[-1] != n - 1:
        if even_end and len(idx) > 1 and 2 * (n - 1 - idx[-1]) < m:
            idx[-1] = n - 1
        else:
            idx = np.append(idx, n - 1)
    return idx


def take_poses(sol: IKSolutions, idx: NDArray[np.int64]) -> IKSolutions:
    """The solutions of a subset of poses."""
    return sol.take(idx)


def sample_branch(route: Route, stages: NDArray[np.int64], n_samples: int) -> NDArray[np.int64]:
    """The route's wrist branch at every course sample ``(n_samples,)``: that of the stage at or before it."""
    out: NDArray[np.int64] = route.branch[
        np.clip(np.searchsorted(stages, np.arange(n_samples), side="right") - 1, 0, None)
    ]
    return out


def refine(
    ik: ClosedFormIK,
    T: FloatArray,
    course: Course,
    stages: NDArray[np.int64],
    route: Route,
    q_route: FloatArray,
    smoothing_m: float,
    machine: Machine,
    min_sin_theta6: float,
    *,
    path: BranchPath | None = None,
) -> tuple[FloatArray, FloatArray] | None:
    """Smooth psi(s) inside the route's corridor; joints from the closed form.

    The route's psi is a staircase on the grid at the DP stages. It is
    interpolated to every course sample and smoothed by a Gaussian of width
    ``smoothing_m`` (arc length); wherever the smoothed value would leave the
    joint limits or come closer to the singularity than allowed, the
    smoothing is pulled back towards the interpolated route until every
    sample is inside. Every joint comes from the closed form at the final
    psi(s), so the tool pose is exact whatever psi(s) is.

    ``path``: the closed form at every course sample on the route's branches
    (:meth:`BranchPath.of`; built here when None).

    Returns:
        ``(q (N, 7), |sin theta6| (N,))``, or None when even the unsmoothed
        route leaves the limits between its stages.
    """
    s = course.arc_length
    psi_route = np.interp(s, s[stages], q_route[:, 0])
    q7_near = np.interp(s, s[stages], q_route[:, 6])
    branch = sample_branch(route, stages, course.n_samples)
    spacing = float(np.mean(np.diff(s))) if course.n_samples > 1 else 1.0
    sigma = smoothing_m / spacing
    psi_smooth = gaussian_filter1d(psi_route, sigma, mode="nearest") if sigma > 0 else psi_route
    lam = np.ones_like(psi_route)
    lo, hi = machine.lower, machine.upper

    exact = (path or BranchPath.of(ik, machine, T, branch, q7_near)).near(q7_near)

    def solve(psi: FloatArray) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
        q = exact.joints(psi)
        sin6 = np.abs(np.sin(machine.theta6(q)))
        return q, sin6, np.any((q < lo) | (q > hi), axis=1) | (sin6 < min_sin_theta6)

    for _ in range(30):
        q, sin6, bad = solve(psi_route + lam * (psi_smooth - psi_route))
        if not bad.any():
            return q, sin6
        grow = np.convolve(bad.astype(float), np.ones(2 * max(int(sigma), 1) + 1), mode="same") > 0
        lam = np.where(grow, 0.5 * lam, lam)
        lam[bad & (lam < 1e-3)] = 0.0
        lam = np.minimum(lam, gaussian_filter1d(lam, max(sigma, 1.0) / 2, mode="nearest"))
    q, sin6, bad = solve(psi_route)
    return None if bad.any() else (q, sin6)
