"""The controller model that runs a program: linear joint interpolation with parabolic blends.

Every motion block moves all axes linearly in joint space from its start to
its end in the block time that its inverse-time feed gives (``60 / F`` s).
In continuous-path mode (G64) the controller does not stop at a block end: it
changes from one block's velocity to the next with a constant acceleration
over an interval ``[T_k - h_k, T_k + h_k]`` centred on the block end: the
classic "linear segments with parabolic blends through via points" (Craig,
ch. 7). The blend is as short as the machine allows: every axis at most at
its acceleration limit, ``2 h_k = max_j |dv_j| / a_max_j``, and never longer
than ``blend_fraction`` times the shorter of the two blocks, so blends never
overlap and every block keeps its programmed time. A blend that this cap
shortens needs more than the limit: :meth:`BlendedMotion.peak_acceleration`
is what the replay checks against the machine. Inside a blend the motion
passes within ``|dv| h_k / 4`` of the block end (joint space), which the post
counts against the chord tolerance. Rest before the first block and after
the last is blended the same way, so the motion starts ``h_0`` before the
first block's programmed start; the clock here starts there (t = 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class BlendedMotion:
    """Block points and times run by the controller model; a :class:`~afpsim.sim.plan_file.JointTrajectory`.

    Attributes:
        T: Programmed time of every block point [s], ``(n,)``, increasing;
            ``T[0]`` is the start of the first block.
        Q: Joint vector at every block point [rad or m], ``(n, 7)``.
        a_max: Acceleration limit of every joint [rad/s^2 or m/s^2], ``(7,)``.
        blend_fraction: The profile's cap on a blend, a share of the shorter block (0 < f <= 1).
    """

    T: FloatArray
    Q: FloatArray
    a_max: FloatArray
    blend_fraction: float

    def __post_init__(self) -> None:
        if self.T.ndim != 1 or self.T.size < 2 or self.Q.shape != (self.T.size, self.Q.shape[1]):
            raise ValueError(f"need >= 2 block points with T (n,) and Q (n, dof); got {self.T.shape}, {self.Q.shape}")
        if np.any(np.diff(self.T) <= 0.0):
            raise ValueError("block times must increase")

    @cached_property
    def _v(self) -> FloatArray:
        """Velocity of each block with rest before and after, ``(n + 1, dof)``."""
        v = np.diff(self.Q, axis=0) / np.diff(self.T)[:, None]
        rest = np.zeros((1, self.Q.shape[1]))
        return np.vstack([rest, v, rest])

    @cached_property
    def h(self) -> FloatArray:
        """Half-length of the blend at every block point [s], ``(n,)``."""
        dT = np.diff(self.T)
        shorter = np.minimum(np.concatenate([[dT[0]], dT]), np.concatenate([dT, [dT[-1]]]))
        needed = (np.abs(np.diff(self._v, axis=0)) / self.a_max).max(axis=1)
        out: FloatArray = 0.5 * np.minimum(needed, self.blend_fraction * shorter)
        return out

    @property
    def t0(self) -> float:
        """Where the motion starts on the program's clock, ``T[0] - h[0]`` [s]."""
        return float(self.T[0] - self.h[0])

    @property
    def duration(self) -> float:
        """From the start of the first blend to the end of the last [s]."""
        return float(self.T[-1] + self.h[-1] - self.t0)

    @property
    def t_waypoints(self) -> FloatArray:
        """Block points on this clock (t = 0 where the motion starts) [s], ``(n,)``."""
        out: FloatArray = self.T - self.t0
        return out

    @cached_property
    def blend_acceleration(self) -> FloatArray:
        """Constant acceleration of every blend [rad/s^2 or m/s^2], ``(n, dof)``."""
        h = self.h[:, None]
        out: FloatArray = np.divide(np.diff(self._v, axis=0), 2.0 * h, out=np.zeros_like(self.Q), where=h > 0.0)
        return out

    def peak_acceleration(self) -> FloatArray:
        """Largest |acceleration| per joint over the whole motion, ``(dof,)``."""
        out: FloatArray = np.abs(self.blend_acceleration).max(axis=0)
        return out

    def peak_velocity(self) -> FloatArray:
        """Largest |velocity| per joint (the block velocities), ``(dof,)``."""
        out: FloatArray = np.abs(self._v).max(axis=0)
        return out

    def sample(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Joint positions, velocities and accelerations at times t (this clock), each ``(K, dof)``."""
        tt = np.clip(np.asarray(t, dtype=float).reshape(-1), 0.0, self.duration) + self.t0
        T, Q, h, v = self.T, self.Q, self.h, self._v
        k = np.clip(np.searchsorted(T, tt), 0, T.size - 1)
        # the nearest block point: the blend there is the only one that can contain tt
        left = np.clip(k - 1, 0, T.size - 1)
        k = np.where(np.abs(tt - T[left]) < np.abs(tt - T[k]), left, k)
        dt = tt - T[k]
        in_blend = np.abs(dt) < h[k]
        v_in, v_out = v[k], v[k + 1]
        lin_v = np.where((dt < 0.0)[:, None], v_in, v_out)
        q = Q[k] + lin_v * dt[:, None]
        qd = lin_v.copy()
        qdd = np.zeros_like(q)
        b = in_blend
        if b.any():
            u = (dt[b] + h[k[b]])[:, None]
            a = self.blend_acceleration[k[b]]
            q[b] = Q[k[b]] + v_in[b] * dt[b, None] + 0.5 * a * u**2
            qd[b] = v_in[b] + a * u
            qdd[b] = a
        return q, qd, qdd
