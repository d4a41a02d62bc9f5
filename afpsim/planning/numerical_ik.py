"""Numerical inverse kinematics of the cell with the mandrel locked: the closed form's competitor.

Six joints (x, y, z, wrist1..3) for one tool pose at a given mandrel angle,
by a box-constrained Levenberg-Marquardt iteration on afpsim's D-H forward
kinematics alone: the geometric Jacobian of the chain in the fixed gantry
frame 1, damping ``lambda = mu |e|^2 + 1e-12`` (Yamashita-Fukushima), every
step projected onto the joint limits. Batched over problems (one numpy
call per iteration for all of them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from afpsim.kinematics import R_MANDREL_BASE, T_base_frames, link_transforms
from afpsim.machine import Machine

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class TraceSettings:
    """How the numerical trace runs.

    Attributes:
        seeds: Random starts (each traced both ways).
        rng_seed: Seed of the random starts (the comparison is reproducible).
        tol: Convergence: position residual [m] and rotation residual [rad] both below it.
        cold_iterations: Most LM iterations from a random seed.
        warm_iterations: Most LM iterations per grid step, warm-started.
        mu: Damping factor: lambda = mu |e|^2 + 1e-12.
        singular_sin_theta6: Below this |sin theta6| a failure counts as the singularity's.
        jump_rad: A converged step that moves a wrist joint further than this left its curve.
    """

    seeds: int = 16
    rng_seed: int = 0
    tol: float = 1e-12
    cold_iterations: int = 200
    warm_iterations: int = 30
    mu: float = 1e-2
    singular_sin_theta6: float = 0.05
    jump_rad: float = 0.5


def _rotation_vector(R: FloatArray) -> FloatArray:
    """Rotation vectors (axis times angle) of rotations ``(B, 3, 3)``, ``(B, 3)`` [rad]."""
    v = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], -1)
    s = 0.5 * np.linalg.norm(v, axis=-1)
    c = 0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0)
    angle = np.arctan2(s, c)
    scale = np.where(s > 1e-12, angle / np.maximum(2.0 * s, 1e-300), 0.5)
    return np.asarray(v * scale[:, None])


class LockedMandrelIK:
    """Box-constrained Levenberg-Marquardt IK of joints 2..7 for a locked mandrel, batched.

    Args:
        machine: The cell (its D-H chain and limits; nothing of the closed form).
        T_mandrel_tcp: The one tool pose in M, ``(4, 4)``.
        settings: Tolerance, damping and iteration caps.
    """

    def __init__(self, machine: Machine, T_mandrel_tcp: FloatArray, settings: TraceSettings) -> None:
        self.machine = machine
        self.T_mandrel_tcp = np.asarray(T_mandrel_tcp, dtype=float)
        self.settings = settings
        self.lower, self.upper = machine.lower, machine.upper

    def target(self, psi: FloatArray) -> FloatArray:
        """The pose in the fixed gantry frame 1 at mandrel angles psi, ``(B, 4, 4)``: inv(T_M1(psi)) T_MT."""
        q = np.zeros((len(psi), 7))
        q[:, 0] = psi
        T_m1 = np.eye(4)
        T_m1[:3, :3] = R_MANDREL_BASE
        T_m1 = T_m1 @ link_transforms(self.machine, q)[:, 0]
        R_1m = np.swapaxes(T_m1[:, :3, :3], 1, 2)
        out = np.zeros((len(psi), 4, 4))
        out[:, :3, :3] = R_1m @ self.T_mandrel_tcp[:3, :3]
        out[:, :3, 3] = np.einsum("bij,bj->bi", R_1m, self.T_mandrel_tcp[:3, 3] - T_m1[:, :3, 3])
        out[:, 3, 3] = 1.0
        return out

    def residual(self, q: FloatArray, target: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Pose error ``(B, 6)`` (position [m], rotation vector [rad] in frame 1) and the Jacobian ``(B, 6, 6)``."""
        frames = T_base_frames(self.machine, q)  # (B, 7, 4, 4): frames 2..7 and T in frame 1
        p, R = frames[:, 6, :3, 3], frames[:, 6, :3, :3]
        e = np.concatenate([target[:, :3, 3] - p, _rotation_vector(target[:, :3, :3] @ np.swapaxes(R, 1, 2))], -1)
        z = frames[:, :6, :3, 2]  # joint j + 1 (q index j) turns or slides along z of frame j + 1
        o = frames[:, :6, :3, 3]
        J = np.zeros((len(q), 6, 6))
        J[:, :3, :3] = np.swapaxes(z[:, :3], 1, 2)
        J[:, :3, 3:] = np.swapaxes(np.cross(z[:, 3:], p[:, None, :] - o[:, 3:]), 1, 2)
        J[:, 3:, 3:] = np.swapaxes(z[:, 3:], 1, 2)
        return e, J

    def solve(self, q0: FloatArray, psi: FloatArray, iterations: int) -> tuple[FloatArray, NDArray[np.bool_], IntArray]:
        """Iterate from ``q0`` ``(B, 7)`` with q1 locked at psi ``(B,)``.

        Returns:
            ``(q (B, 7), converged (B,), iterations used (B,))``.
        """
        lo, hi = self.lower[1:], self.upper[1:]
        q = q0.copy()
        q[:, 0] = psi
        target = self.target(psi)
        used = np.zeros(len(q), dtype=np.int64)
        done = np.zeros(len(q), dtype=bool)
        eye = np.eye(6)
        for _ in range(iterations + 1):
            active = np.flatnonzero(~done)
            if active.size == 0:
                break
            e, J = self.residual(q[active], target[active])
            ok = (np.linalg.norm(e[:, :3], axis=1) < self.settings.tol) & (
                np.linalg.norm(e[:, 3:], axis=1) < self.settings.tol
            )
            done[active[ok]] = True
            move = ~ok & (used[active] < iterations)
            if not move.any():
                break
            rows, e, J = active[move], e[move], J[move]
            lam = self.settings.mu * np.sum(e * e, axis=1) + 1e-12
            JT = np.swapaxes(J, 1, 2)
            dq = np.linalg.solve(JT @ J + lam[:, None, None] * eye, JT @ e[:, :, None])[:, :, 0]
            q[rows, 1:] = np.clip(q[rows, 1:] + dq, lo, hi)
            used[rows] += 1
        return q, done, used
