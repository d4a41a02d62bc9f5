"""From the route on the grid to exact joints at every course sample.

The DP stages (:func:`dp_stages`), the joints of a route from the closed form
(:func:`route_q`) and the smoothing of psi(s) inside the route's corridor
(:func:`refine`), with every joint recomputed from the closed form so the
planned tool pose is exact.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter1d

from afpsim.machine import Machine
from afpsim.paths import Course
from afpsim.planning.manifold import TWO_PI, WRAPS, ClosedFormIK, IKSolutions
from afpsim.planning.selection import Route

FloatArray = NDArray[np.float64]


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
) -> tuple[FloatArray, FloatArray] | None:
    """Smooth psi(s) inside the route's corridor; joints from the closed form.

    The route's psi is a staircase on the grid at the DP stages. It is
    interpolated to every course sample and smoothed by a Gaussian of width
    ``smoothing_m`` (arc length); wherever the smoothed value would leave the
    joint limits or come closer to the singularity than allowed, the
    smoothing is pulled back towards the interpolated route until every
    sample is inside. Every joint comes from the closed form at the final
    psi(s), so the tool pose is exact whatever psi(s) is.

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

    def solve(psi: FloatArray) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
        q = ik.solve_slot(T, psi, branch, q7_near)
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
