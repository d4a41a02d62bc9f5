"""Curves on the S-duct surface: tool frames, in-plane curvature, geodesic offsets, steering.

The geometry :mod:`afpsim.paths` samples a course with, and that the ply
strategies (:mod:`afpsim.layup`) and the part program share.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from afpsim.intervals import true_runs
from afpsim.mandrel import SDuct, SurfaceDerivatives

FloatArray = NDArray[np.float64]

_EDGE_STEP_M = 0.01
"""Largest RK4 step of the edge geodesics [m]: about 1e-11 m error on the default duct."""


def geodesic_rate(d: SurfaceDerivatives, theta: FloatArray) -> FloatArray:
    """``dtheta/dl`` of a geodesic [rad/m] from exact derivatives, vectorised (``kappa_g = 0``)."""
    E = np.einsum("...i,...i", d.X_s, d.X_s)
    G = np.einsum("...i,...i", d.X_phi, d.X_phi)
    E_phi = 2.0 * np.einsum("...i,...i", d.X_s, d.X_sphi)
    G_s = 2.0 * np.einsum("...i,...i", d.X_phi, d.X_sphi)
    rate: FloatArray = E_phi * np.cos(theta) / (2.0 * E * np.sqrt(G)) - G_s * np.sin(theta) / (2.0 * G * np.sqrt(E))
    return rate


def geodesic_offset(
    duct: SDuct, s: FloatArray, phi: FloatArray, theta: FloatArray, distance: float
) -> tuple[FloatArray, FloatArray]:
    """Walk ``distance`` [m] along surface geodesics from every point at once (RK4).

    Args:
        duct: The surface.
        s: Start stations [m], shape ``(n,)``.
        phi: Start angles [rad], shape ``(n,)``.
        theta: Start directions from e_s towards e_phi [rad], shape ``(n,)``.
        distance: Geodesic length to walk [m].

    Returns:
        ``(s, phi)`` of the end points, each ``(n,)``.
    """
    steps = max(2, math.ceil(distance / _EDGE_STEP_M))
    h = distance / steps

    def rate(y: FloatArray) -> FloatArray:
        d = duct.derivatives(y[0], y[1])
        c, sn = np.cos(y[2]), np.sin(y[2])
        return np.stack(
            [
                c / np.linalg.norm(d.X_s, axis=-1),
                sn / np.linalg.norm(d.X_phi, axis=-1),
                geodesic_rate(d, y[2]),
            ]
        )

    y = np.stack([s, phi, theta])
    for _ in range(steps):
        k1 = rate(y)
        k2 = rate(y + 0.5 * h * k1)
        k3 = rate(y + 0.5 * h * k2)
        k4 = rate(y + h * k3)
        y = y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return y[0], y[1]


def steering_violations(arc: FloatArray, kappa_g: FloatArray, kappa_max: float) -> tuple[tuple[float, float], ...]:
    """Arc-length intervals [m] where ``|kappa_g| > kappa_max``, ends interpolated between samples."""
    excess = np.abs(kappa_g) - kappa_max
    bad = excess > 0.0
    if not bad.any():
        return ()

    def crossing(i: int, j: int) -> float:
        # linear interpolation of the zero of the excess between samples i (ok) and j (bad)
        w = excess[i] / (excess[i] - excess[j])
        return float(arc[i] + w * (arc[j] - arc[i]))

    n = len(arc)
    return tuple(
        (
            float(arc[a]) if a == 0 else crossing(a - 1, a),
            float(arc[b]) if b == n - 1 else crossing(b + 1, b),
        )
        for a, b in true_runs(bad)
    )


def continuous_quaternions(R: FloatArray) -> FloatArray:
    """Unit quaternions (w, x, y, z) of ``(n, 3, 3)`` rotations with no sign flips between neighbours."""
    # scalar-last is the one layout every supported scipy returns
    q: FloatArray = Rotation.from_matrix(R).as_quat()[:, [3, 0, 1, 2]]
    flip = np.ones(len(q))
    flip[1:] = np.where(np.einsum("ij,ij->i", q[1:], q[:-1]) < 0.0, -1.0, 1.0)
    q = q * np.cumprod(flip)[:, None]
    return q if q[0, 0] >= 0.0 else -q


def tool_frames(d: SurfaceDerivatives, theta: FloatArray) -> FloatArray:
    """Tool frames ``(n, 3, 3)`` (columns x_T, y_T, z_T) of feed directions theta [rad] from e_s towards e_phi."""
    e_s = d.X_s / np.linalg.norm(d.X_s, axis=-1)[:, None]
    e_phi = d.X_phi / np.linalg.norm(d.X_phi, axis=-1)[:, None]
    normal = np.cross(e_s, e_phi)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    x_t = np.cos(theta)[:, None] * e_s + np.sin(theta)[:, None] * e_phi
    z_t = -normal
    return np.stack([x_t, np.cross(z_t, x_t), z_t], axis=-1)


def tool_poses(duct: SDuct, s: FloatArray, phi: FloatArray, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Exact tool poses on the surface at parameters ``(s, phi)`` [m, rad] with feed angles theta [rad], ``(n,)`` each.

    Returns:
        ``(p_mandrel_tcp (n, 3) [m], R_mandrel_tcp (n, 3, 3))``, the frames of :func:`generate_course`.
    """
    d = duct.derivatives(np.asarray(s, dtype=float), np.asarray(phi, dtype=float))
    return d.X, tool_frames(d, np.asarray(theta, dtype=float))


def in_plane_curvature(d: SurfaceDerivatives, theta: FloatArray, rate: FloatArray, y_t: FloatArray) -> FloatArray:
    """kappa_g = X'' . (N x t) [1/m] of a curve with feed angle theta and angle rate dtheta/dl, ``(n,)``.

    By the chain rule on exact second derivatives, not by Liouville's formula:
    for a geodesic the angle rate is the ODE's, so this shows whether that rate
    really zeroes the in-plane curvature.
    """
    sqrt_e = np.linalg.norm(d.X_s, axis=-1)
    sqrt_g = np.linalg.norm(d.X_phi, axis=-1)
    c, sn = np.cos(theta), np.sin(theta)
    s1, p1 = c / sqrt_e, sn / sqrt_g
    E, G = sqrt_e**2, sqrt_g**2
    dE = 2.0 * (np.einsum("ij,ij->i", d.X_s, d.X_ss) * s1 + np.einsum("ij,ij->i", d.X_s, d.X_sphi) * p1)
    dG = 2.0 * (np.einsum("ij,ij->i", d.X_phi, d.X_sphi) * s1 + np.einsum("ij,ij->i", d.X_phi, d.X_phiphi) * p1)
    s2 = -sn * rate / sqrt_e - c * dE / (2.0 * E * sqrt_e)
    p2 = c * rate / sqrt_g - sn * dG / (2.0 * G * sqrt_g)
    accel = (
        d.X_ss * (s1 * s1)[:, None]
        + 2.0 * d.X_sphi * (s1 * p1)[:, None]
        + d.X_phiphi * (p1 * p1)[:, None]
        + d.X_s * s2[:, None]
        + d.X_phi * p2[:, None]
    )
    out: FloatArray = np.einsum("ij,ij->i", accel, -y_t)
    return out
