"""Time parameterization of a joint path along the course.

The joint path is the cubic spline through the planned waypoints as a function
of the course arc length s. TOPP-RA (toppra) finds the fastest s(t) under the
per-axis velocity and acceleration limits; the lay-up speed caps ds/dt through
an extra path coordinate equal to s itself with that speed as its velocity
limit. The result is evaluated here from toppra's gridpoint velocities
(constant path acceleration between gridpoints), so the time at which the
tool passes every waypoint is known exactly. Both planners (manifold and mink)
use this one function, so their lay-up times compare like with like.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from afpsim.errors import InfeasiblePathError

FloatArray = NDArray[np.float64]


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

    Raises:
        InfeasiblePathError: if toppra finds no parameterization.
    """
    import toppra
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    s = np.asarray(s, dtype=float)
    q = np.asarray(q, dtype=float)
    if np.any(np.diff(s) <= 0.0):
        raise ValueError("waypoint arc lengths must increase")
    toppra.setup_logging("WARNING")
    path_q = np.column_stack([q, s])
    vlim = np.append(limit_fraction * np.asarray(v_max, dtype=float), path_speed)
    alim = np.append(limit_fraction * np.asarray(a_max, dtype=float), 1.0e3)
    path = toppra.SplineInterpolator(s, path_q)
    inst = algo.TOPPRA(
        [
            constraint.JointVelocityConstraint(np.column_stack([-vlim, vlim])),
            constraint.JointAccelerationConstraint(np.column_stack([-alim, alim])),
        ],
        path,
        gridpoints=s,
        parametrizer="ParametrizeConstAccel",
    )
    _, sd, _ = inst.compute_parameterization(0.0, 0.0)
    if sd is None or not np.all(np.isfinite(sd)):
        raise InfeasiblePathError("time parameterization failed: no velocity profile meets the joint limits")
    sd = np.maximum(np.asarray(sd, dtype=float), 0.0)
    dt = 2.0 * np.diff(s) / np.maximum(sd[:-1] + sd[1:], 1e-12)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    return Trajectory(s=s, q=q, t_waypoints=t, sd=sd, duration=float(t[-1]))
