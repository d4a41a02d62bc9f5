"""Forward kinematics of the 7-DOF AFP cell from its modified D-H table.

Frames (DESIGN.md section 1):

- W, world: z up; the mandrel axis is the line (t, 0, axis_height).
- M, mandrel: turns with q1 about +x_W;
  ``T_world_mandrel(q1) = Trans(0, 0, h) RotX(q1) Trans(0, 0, -a0)``: Table 1's
  a0 puts M's origin a0 off the rotation axis (a part mounted off-axis), at
  ``-a0 z_M`` from it.
- 0, D-H base: fixed to the mandrel at M's origin with z0 = +x_M, x0 = +z_M,
  y0 = -y_M (``R_MANDREL_BASE``). Joint 1's axis z1, a0 along x0 from z0, is the
  mandrel axis.
- 1, gantry base: ``T_mandrel_1 = R_MANDREL_BASE TransX(a0) RotZ(theta1)``. Turning the
  mandrel by +q1 about x is, relative to the part, the arm turning by -q1 about
  it (the paper's equivalence principle), so ``theta1 = -q1`` and frame 1 is
  fixed in the world: x1 = +z_W, y1 = -y_W, z1 = +x_W.
- 2..7: Table 1's chain; 7 is the flange at the wrist centre.
- T, tool: at the nip point, ``T_flange_tool`` from the machine file.

The relative tool pose ``T_mandrel_tcp(q) = inv(T_world_mandrel(q1)) T_world_tcp(q)``
is what the MuJoCo scene reproduces (tests/test_kinematics.py).
All functions are vectorised over a leading batch axis of q.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from afpsim.machine import Machine

FloatArray = NDArray[np.float64]

R_MANDREL_BASE: FloatArray = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])
"""Rotation of D-H frame 0 in the mandrel frame M (columns x0, y0, z0)."""


def dh_transform(a: ArrayLike, alpha: ArrayLike, theta: ArrayLike, d: ArrayLike) -> FloatArray:
    """Modified D-H link transform RotX(alpha) TransX(a) RotZ(theta) TransZ(d).

    Args:
        a: Link length a_{i-1} [m], any shape broadcastable with the others.
        alpha: Link twist alpha_{i-1} [rad].
        theta: Joint angle theta_i [rad].
        d: Link offset d_i [m].

    Returns:
        Homogeneous transforms, shape ``broadcast_shape + (4, 4)``.
    """
    a, alpha, theta, d = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (a, alpha, theta, d)))
    ca, sa = np.cos(alpha), np.sin(alpha)
    ct, st = np.cos(theta), np.sin(theta)
    T = np.zeros(a.shape + (4, 4))
    T[..., 0, 0] = ct
    T[..., 0, 1] = -st
    T[..., 0, 3] = a
    T[..., 1, 0] = st * ca
    T[..., 1, 1] = ct * ca
    T[..., 1, 2] = -sa
    T[..., 1, 3] = -sa * d
    T[..., 2, 0] = st * sa
    T[..., 2, 1] = ct * sa
    T[..., 2, 2] = ca
    T[..., 2, 3] = ca * d
    T[..., 3, 3] = 1.0
    return T


def dh_variables(machine: Machine, q: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """D-H ``theta_i`` [rad] and ``d_i`` [m] for joint positions q, each ``(..., 7)``."""
    q = np.asarray(q, dtype=float)
    if q.shape[-1] != len(machine.joints):
        raise ValueError(f"q must have shape (..., {len(machine.joints)}), got {q.shape}")
    theta = np.empty_like(q)
    d = np.empty_like(q)
    for i, joint in enumerate(machine.joints):
        if joint.revolute:
            sign = -1.0 if i == 0 else 1.0
            theta[..., i] = joint.theta + sign * q[..., i]
            d[..., i] = joint.d
        else:
            theta[..., i] = joint.theta
            d[..., i] = joint.d + q[..., i]
    return theta, d


def link_transforms(machine: Machine, q: ArrayLike) -> FloatArray:
    """The seven link transforms T_{i-1,i}(q), shape ``(..., 7, 4, 4)``."""
    theta, d = dh_variables(machine, q)
    a = np.array([j.a_prev for j in machine.joints])
    alpha = np.array([j.alpha_prev for j in machine.joints])
    return dh_transform(a, alpha, theta, d)


def T_base_frames(machine: Machine, q: ArrayLike) -> FloatArray:
    """Frames 2..7 and T in the gantry base frame 1, shape ``(..., 7, 4, 4)``.

    Independent of q1: the gantry does not turn with the mandrel.
    Index 0..5 are frames 2..7 (flange), index 6 is the tool frame T.
    """
    links = link_transforms(machine, q)
    out = np.empty(links.shape[:-3] + (7, 4, 4))
    T = np.broadcast_to(np.eye(4), links.shape[:-3] + (4, 4)).copy()
    for i in range(1, 7):
        T = T @ links[..., i, :, :]
        out[..., i - 1, :, :] = T
    out[..., 6, :, :] = T @ machine.tool.T_flange_tool
    return out


def T_world_base(machine: Machine) -> FloatArray:
    """Fixed pose of the gantry base frame 1 in the world, ``(4, 4)`` [m]."""
    T = np.eye(4)
    T[:3, :3] = R_MANDREL_BASE
    T[2, 3] = machine.axis_height
    return T


def T_world_mandrel(machine: Machine, q_mandrel: ArrayLike) -> FloatArray:
    """Pose of the mandrel frame M in the world for mandrel angles q1 [rad], ``(..., 4, 4)``.

    ``Trans(0, 0, h) RotX(q1) Trans(0, 0, -a0)``: M's origin circles the axis at
    the distance a0 (zero for Table 1's default machine file).
    """
    q1 = np.asarray(q_mandrel, dtype=float)
    c, s = np.cos(q1), np.sin(q1)
    a0 = machine.joints[0].a_prev
    T = np.zeros(q1.shape + (4, 4))
    T[..., 0, 0] = 1.0
    T[..., 1, 1] = c
    T[..., 1, 2] = -s
    T[..., 2, 1] = s
    T[..., 2, 2] = c
    T[..., 1, 3] = s * a0
    T[..., 2, 3] = machine.axis_height - c * a0
    T[..., 3, 3] = 1.0
    return T


def T_world_tcp(machine: Machine, q: ArrayLike) -> FloatArray:
    """Tool pose in the world, ``(..., 4, 4)`` [m]."""
    return T_world_base(machine) @ T_base_frames(machine, q)[..., 6, :, :]


def T_mandrel_tcp(machine: Machine, q: ArrayLike) -> FloatArray:
    """Tool pose relative to the mandrel, from the D-H chain, ``(..., 4, 4)`` [m].

    ``T_M0 * prod_i T_{i-1,i}(q) * T_7T`` with ``T_M0 = R_MANDREL_BASE``; equal
    to ``inv(T_world_mandrel(q1)) @ T_world_tcp(q)`` by construction of frame 1.
    """
    links = link_transforms(machine, q)
    T = np.broadcast_to(np.eye(4), links.shape[:-3] + (4, 4)).copy()
    T[..., :3, :3] = R_MANDREL_BASE
    for i in range(7):
        T = T @ links[..., i, :, :]
    return T @ machine.tool.T_flange_tool


def invert_transform(T: FloatArray) -> FloatArray:
    """Inverse of rigid transforms, ``(..., 4, 4)``."""
    R = T[..., :3, :3]
    p = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, p)
    out[..., 3, 3] = 1.0
    return out


def rotation_angle(R_a: ArrayLike, R_b: ArrayLike) -> FloatArray:
    """Angle of the rotation between two orientations [rad], ``(...)``.

    Uses atan2(|axis|, cos) of the relative rotation, accurate near zero where
    ``arccos((trace - 1)/2)`` loses half the digits.
    """
    R_a = np.asarray(R_a, dtype=float)
    R_b = np.asarray(R_b, dtype=float)
    R = np.einsum("...ji,...jk->...ik", R_a, R_b)
    v = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    return np.arctan2(0.5 * np.linalg.norm(v, axis=-1), 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0))


def pose_error(T_a: ArrayLike, T_b: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Position [m] and rotation [rad] differences between transforms ``(..., 4, 4)``."""
    T_a = np.asarray(T_a, dtype=float)
    T_b = np.asarray(T_b, dtype=float)
    dp = np.linalg.norm(T_a[..., :3, 3] - T_b[..., :3, 3], axis=-1)
    return dp, rotation_angle(T_a[..., :3, :3], T_b[..., :3, :3])


def matrix_to_quat_wxyz(R: ArrayLike) -> FloatArray:
    """Rotation matrices ``(..., 3, 3)`` to unit quaternions ``(..., 4)`` (w, x, y, z), w >= 0.

    Shepperd's method: row k of the symmetric matrix below is ``4 q_k q``; the
    row with the largest diagonal entry is the best-conditioned one.
    """
    m = np.asarray(R, dtype=float)
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    rows = np.stack(
        [
            np.stack([1 + m00 + m11 + m22, m21 - m12, m02 - m20, m10 - m01], -1),
            np.stack([m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20], -1),
            np.stack([m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21], -1),
            np.stack([m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22], -1),
        ],
        -2,
    )
    k = np.argmax(np.diagonal(rows, axis1=-2, axis2=-1), axis=-1)
    q = np.take_along_axis(rows, k[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return q * np.where(q[..., :1] < 0.0, -1.0, 1.0)


def quat_wxyz_to_matrix(quat: ArrayLike) -> FloatArray:
    """Unit quaternions ``(..., 4)`` (w, x, y, z) to rotation matrices ``(..., 3, 3)``."""
    q = np.asarray(quat, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R
