"""The paper's Fig. 3 / Fig. 4: the self-motion family of the four revolute joints over the effective distance r.

The reference paper reduces the cell to an "anthropomorphic manipulator" of its
four revolute joints (the mandrel theta1 and the wrist theta5, theta6, theta7;
docs/selfmotion_family.md gives the reading in full):

- the shoulder S is the wrist centre, where the axes of theta5, theta6, theta7
  meet (afpsim's frames 5, 6, 7 share that origin);
- the upper arm of length a0 runs from S along x7 to the elbow O, the joint
  theta1 (axis parallel to z7 through O); the forearm of length a3 runs from O
  along ``RotZ(theta1) x7`` to the end point P. In frame 4 (the ram):
  ``P - S = R_47(theta5, theta6, theta7) (a0 x + a3 RotZ(theta1) x)``,
  with ``R_47`` from afpsim's D-H chain (:func:`afpsim.kinematics.T_base_frames`);
- the effective distance ``r = |P - S|``, ``r^2 = a0^2 + a3^2 + 2 a0 a3 cos theta1``,
  runs from ``r_min = |a0 - a3|`` to ``r_max = a0 + a3``.

Along one self-motion curve P is held fixed (so r, theta1 and the direction of
SP); the curve is the rotation of the arm about SP by the arm angle psi, the
elbow sweeping a circle of cone half-angle ``alpha(r)`` about SP,
``cos alpha = (a0^2 + r^2 - a3^2) / (2 a0 r)``. The first joint axis is the line
through S along the mandrel axis x_W, at the angle beta from SP (held fixed
over the family). Pattern "a" (Fig. 3a): the axis ray's point X on the elbow's
sphere lies outside the cap the circle bounds round SP (beta > alpha); pattern
"b" (Fig. 3b): inside it (beta < alpha). The pattern switches where the circle
meets the axis, ``alpha(r) = beta``, in closed form
``r = a0 cos beta +- sqrt(a3^2 - a0^2 sin^2 beta)`` (the roots inside
[r_min, r_max]); none where ``a3 < a0 sin beta`` (alpha never reaches beta).

All functions are pure: a machine and settings in, typed results out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from afpsim.errors import ConfigError
from afpsim.kinematics import R_MANDREL_BASE, T_base_frames
from afpsim.machine import Machine

FloatArray = NDArray[np.float64]

PRINTED_THETA2_DEG = 0.0
"""theta2 in the printed end-effector form: Table 1's fixed D-H angle of the prismatic joint 2."""
PRINTED_THETA3_DEG = -90.0
"""theta3 in the printed form: Table 1's fixed D-H angle of the prismatic joint 3."""


@dataclass(frozen=True)
class FamilySettings:
    """What the family sweeps.

    Attributes:
        n_r: Number of curves, r evenly from r_min to r_max (ends included), >= 2.
        n_psi: Arm-angle samples per curve over [-180, 180) deg, >= 8.
        axis_angle_deg: beta, the angle between SP and the first joint axis, (0, 180) deg.
        bisect_tol_m: Bisection stops when the bracket is this narrow [m].
    """

    n_r: int = 9
    n_psi: int = 181
    axis_angle_deg: float = 60.0
    bisect_tol_m: float = 1e-12


@dataclass(frozen=True)
class FamilyCurve:
    """One self-motion curve at effective distance r (angles are D-H theta_i in degrees)."""

    r_m: float
    theta1_deg: float
    alpha_deg: float
    pattern: str
    psi_deg: list[float]
    theta5_deg: list[float]
    theta6_deg: list[float]
    theta7_deg: list[float]
    fk_max_error_m: float
    """Largest |FK(curve point) - P| over the curve [m]: every point holds the end point."""


@dataclass(frozen=True)
class PatternSwitch:
    """Where the pattern switches, found both ways.

    ``numerical_m`` brackets the sign changes of ``g(r) = (X - c(r)) . u`` (c: the
    centroid of the elbow positions the FK gives along the curve at r, u: SP's
    direction, X: the axis ray's point on the elbow sphere) on a grid of r and
    bisects each; ``closed_form_m`` solves ``alpha(r) = beta``.
    """

    numerical_m: list[float]
    brackets_m: list[list[float]]
    closed_form_m: list[float]
    max_difference_m: float | None
    direction: list[str]
    """Per switch, the pattern change as r decreases ("a->b" or "b->a")."""
    no_closed_form_reason: str | None


@dataclass(frozen=True)
class PrintedFormCheck:
    """The paper's printed end-effector position against afpsim's FK on random configurations."""

    samples: int
    seed: int
    theta2_deg: float
    theta3_deg: float
    max_printed_minus_fk_m: float
    max_printed_minus_fk_best_frame_m: float
    """After the best orthogonal map (reflections allowed, Kabsch) of the printed vectors onto the FK ones."""
    r1_norm_over_a3: list[float]
    """[min, max] of |r1| / a3 (1 where r1 is a link of length a3)."""
    r2_norm_over_a0: list[float]
    """[min, max] of |r2| / a0 (1 where r2 is a link of length a0)."""
    printed_r_range_m: list[float]
    """[min, max] of |r1 + r2|, against [r_min, r_max]."""
    max_corrected_minus_fk_m: float
    verdict: str


@dataclass(frozen=True)
class SelfMotionFamily:
    """The family of Fig. 4 with the patterns of Fig. 3 and the printed form's check."""

    a0_m: float
    a3_m: float
    r_min_m: float
    r_max_m: float
    axis_angle_deg: float
    axis_frame4: list[float]
    """The first joint axis direction (x_W, the mandrel axis) in frame 4."""
    sp_direction_frame4: list[float]
    curves: list[FamilyCurve]
    switch: PatternSwitch
    printed_form: PrintedFormCheck


# ------------------------------------------------------------------ kinematics
def wrist_rotation(machine: Machine, theta567: FloatArray) -> FloatArray:
    """``R_47`` from afpsim's FK for D-H angles ``(..., 3)`` of joints 5..7 [rad], ``(..., 3, 3)``."""
    th = np.asarray(theta567, dtype=float)
    q = np.zeros(th.shape[:-1] + (7,))
    for k, i in enumerate((4, 5, 6)):
        q[..., i] = th[..., k] - machine.joints[i].theta
    frames = T_base_frames(machine, q)
    R14 = frames[..., 2, :3, :3]
    R17 = frames[..., 5, :3, :3]
    return np.einsum("...ji,...jk->...ik", R14, R17)


def arm_vector(a0: float, a3: float, theta1: FloatArray) -> FloatArray:
    """``a0 x + a3 RotZ(theta1) x`` in frame 7 [m], ``(..., 3)``."""
    t = np.asarray(theta1, dtype=float)
    return np.stack([a0 + a3 * np.cos(t), a3 * np.sin(t), np.zeros_like(t)], -1)


def end_point_fk(machine: Machine, a0: float, a3: float, theta: FloatArray) -> FloatArray:
    """``P - S`` in frame 4 from afpsim's FK, for ``(..., 4)`` D-H angles (theta1, theta5, theta6, theta7) [m]."""
    th = np.asarray(theta, dtype=float)
    R = wrist_rotation(machine, th[..., 1:])
    return np.einsum("...ij,...j->...i", R, arm_vector(a0, a3, th[..., 0]))


def end_point_printed(a0: float, a3: float, theta: FloatArray) -> FloatArray:
    """The paper's printed ``r = r1 + r2`` for ``(..., 4)`` angles (theta1, theta5, theta6, theta7) [m].

    theta2 and theta3 are Table 1's fixed D-H angles of the prismatic joints 2 and 3 (0 and -90 deg).
    """
    th = np.asarray(theta, dtype=float)
    t1, t5, t6, t7 = (th[..., k] for k in range(4))
    t2, t3 = math.radians(PRINTED_THETA2_DEG), math.radians(PRINTED_THETA3_DEG)
    c1, s1, c5, s5, c6, s6, c7, s7 = (
        np.cos(t1),
        np.sin(t1),
        np.cos(t5),
        np.sin(t5),
        np.cos(t6),
        np.sin(t6),
        np.cos(t7),
        np.sin(t7),
    )
    c2, c3, s3 = math.cos(t2), math.cos(t3), math.sin(t3)
    r1 = a3 * np.stack([-s6, s5 * c6, -c5 * c6], -1)
    r2 = a0 * np.stack(
        [
            c1 * c2 * c6,
            (s3 * s6 * c7 + c3 * s7) * c1 + s1 * s3 * c6,
            (-c3 * s6 * c7 + s3 * s7) * c1 - s1 * c3 * c6,
        ],
        -1,
    )
    return r1 + r2


def end_point_corrected(a0: float, a3: float, theta: FloatArray) -> FloatArray:
    """The corrected closed form of ``P - S`` in frame 4 (Table 1's wrist: ``R_47 = RotZ(t5) RotY(-t6) RotZ(t7)``).

    ``a0 (c5 c6 c7 - s5 s7, s5 c6 c7 + c5 s7, s6 c7) + a3 (c5 c6 c17 - s5 s17, s5 c6 c17 + c5 s17, s6 c17)``
    with ``c17 = cos(theta1 + theta7)``: the same form in each link, the forearm's angle being theta1 + theta7.
    """
    th = np.asarray(theta, dtype=float)
    t1, t5, t6, t7 = (th[..., k] for k in range(4))
    c5, s5, c6, s6 = np.cos(t5), np.sin(t5), np.cos(t6), np.sin(t6)

    def link(length: float, t: FloatArray) -> FloatArray:
        c, s = np.cos(t), np.sin(t)
        return length * np.stack([c5 * c6 * c - s5 * s, s5 * c6 * c + c5 * s, s6 * c], -1)

    return link(a0, t7) + link(a3, t1 + t7)


def wrist_angles(R47: FloatArray) -> FloatArray:
    """D-H (theta5, theta6, theta7) [rad] of ``R_47 = RotZ(t5) RotY(-t6) RotZ(t7)``, ``(..., 3)``.

    The theta6 >= 0 branch of the wrist (the other is theta5 + pi, -theta6, theta7 + pi).
    """
    R = np.asarray(R47, dtype=float)
    t6 = np.arctan2(np.hypot(R[..., 0, 2], R[..., 1, 2]), R[..., 2, 2])
    t5 = np.arctan2(-R[..., 1, 2], -R[..., 0, 2])
    t7 = np.arctan2(-R[..., 2, 1], R[..., 2, 0])
    return np.stack([t5, t6, t7], -1)


def _rotation_between(a: FloatArray, b: FloatArray) -> FloatArray:
    """The smallest rotation taking unit vector a to unit vector b, ``(3, 3)``."""
    v = np.cross(a, b)
    c = float(a @ b)
    if np.linalg.norm(v) < 1e-15:
        if c > 0:
            return np.eye(3)
        p = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        p /= np.linalg.norm(p)
        return 2.0 * np.outer(p, p) - np.eye(3)
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


def _axis_rotation(u: FloatArray, psi: FloatArray) -> FloatArray:
    """Rotations about unit u by angles psi (Rodrigues), ``psi.shape + (3, 3)``."""
    K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    s, c = np.sin(psi)[..., None, None], np.cos(psi)[..., None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


# ------------------------------------------------------------------ geometry
def axis_in_frame4(machine: Machine) -> FloatArray:
    """x_W (joint 1's axis, the mandrel axis) in frame 4, from the FK at home, ``(3,)``."""
    R14 = T_base_frames(machine, np.zeros(7))[2, :3, :3]
    R_w4 = R_MANDREL_BASE @ R14
    return np.asarray(R_w4.T @ np.array([1.0, 0.0, 0.0]))


def sp_direction(axis: FloatArray, beta: float) -> FloatArray:
    """SP's direction at the angle beta [rad] from ``axis``, turned towards frame 4's z4 (the ram), ``(3,)``."""
    ref = np.array([0.0, 0.0, 1.0]) - axis * axis[2]
    if np.linalg.norm(ref) < 1e-9:
        ref = np.array([1.0, 0.0, 0.0]) - axis * axis[0]
    ref /= np.linalg.norm(ref)
    return np.asarray(math.cos(beta) * axis + math.sin(beta) * ref)


def elbow_angle(a0: float, a3: float, r: float) -> float:
    """theta1 >= 0 [rad] that puts the end point at distance r (law of cosines)."""
    c = (r * r - a0 * a0 - a3 * a3) / (2.0 * a0 * a3)
    return math.acos(min(1.0, max(-1.0, c)))


def cone_angle(a0: float, a3: float, r: float) -> float:
    """alpha(r) [rad], the elbow circle's half-angle about SP seen from the shoulder."""
    c = (a0 * a0 + r * r - a3 * a3) / (2.0 * a0 * r)
    return math.acos(min(1.0, max(-1.0, c)))


def curve_angles(machine: Machine, a0: float, a3: float, r: float, u: FloatArray, psi: FloatArray) -> FloatArray:
    """The self-motion at r: D-H (theta1, theta5, theta6, theta7) [rad] for arm angles psi, ``(n, 4)``."""
    t1 = elbow_angle(a0, a3, r)
    v = arm_vector(a0, a3, np.array(t1))
    R0 = _rotation_between(v / np.linalg.norm(v), u)
    R = _axis_rotation(u, psi) @ R0
    w = wrist_angles(R)
    return np.concatenate([np.full((len(psi), 1), t1), w], axis=1)


def switch_function(machine: Machine, a0: float, a3: float, r: float, u: FloatArray, axis: FloatArray) -> float:
    """g(r) = (X - c) . u [m] from the FK's elbow positions along the curve at r; > 0 is pattern "b".

    c is the centroid of the elbow positions ``a0 R_47 x7`` at evenly spaced arm
    angles (the circle's centre), X = a0 * axis the axis ray's point on the elbow sphere.
    """
    psi = np.linspace(-math.pi, math.pi, 24, endpoint=False)
    th = curve_angles(machine, a0, a3, r, u, psi)
    elbow = wrist_rotation(machine, th[:, 1:])[..., :, 0] * a0
    centre = elbow.mean(axis=0)
    return float((a0 * axis - centre) @ u)


def closed_form_switches(a0: float, a3: float, beta: float) -> tuple[list[float], str | None]:
    """Roots of alpha(r) = beta in (r_min, r_max): ``a0 cos beta +- sqrt(a3^2 - a0^2 sin^2 beta)``."""
    disc = a3 * a3 - (a0 * math.sin(beta)) ** 2
    if disc < 0.0:
        return [], (
            f"a3 = {a3:g} m < a0 sin(beta) = {a0 * math.sin(beta):g} m: alpha(r) peaks at "
            f"asin(a3/a0) = {math.degrees(math.asin(a3 / a0)):.3f} deg < beta, the circle never meets the axis"
        )
    r_lo, r_hi = abs(a0 - a3), a0 + a3
    roots = sorted(a0 * math.cos(beta) + sgn * math.sqrt(disc) for sgn in (1.0, -1.0))
    return [r for r in roots if r_lo < r < r_hi], None


def find_switches(
    machine: Machine, a0: float, a3: float, u: FloatArray, axis: FloatArray, tol: float, n_grid: int = 64
) -> tuple[list[float], list[list[float]]]:
    """Sign changes of :func:`switch_function` bracketed on ``n_grid`` intervals of r and bisected to ``tol``."""
    r_lo, r_hi = abs(a0 - a3), a0 + a3
    grid = np.linspace(r_lo, r_hi, n_grid + 1)
    g = [switch_function(machine, a0, a3, float(r), u, axis) for r in grid]
    roots: list[float] = []
    brackets: list[list[float]] = []
    for k in range(n_grid):
        lo, hi, g_lo = float(grid[k]), float(grid[k + 1]), g[k]
        if g_lo == 0.0 or g_lo * g[k + 1] >= 0.0:
            continue
        brackets.append([lo, hi])
        while hi - lo > tol:
            mid = 0.5 * (lo + hi)
            g_mid = switch_function(machine, a0, a3, mid, u, axis)
            if g_mid * g_lo > 0.0:
                lo, g_lo = mid, g_mid
            else:
                hi = mid
        roots.append(0.5 * (lo + hi))
    return roots, brackets


# ------------------------------------------------------------------ the check of the printed form
def check_printed_form(machine: Machine, a0: float, samples: int = 10_000, seed: int = 0) -> PrintedFormCheck:
    """The printed r = r1 + r2 and the corrected form against the FK on ``samples`` uniform random angles."""
    a3 = machine.joints[3].a_prev
    rng = np.random.default_rng(seed)
    theta = rng.uniform(-math.pi, math.pi, size=(samples, 4))
    fk = end_point_fk(machine, a0, a3, theta)
    printed = end_point_printed(a0, a3, theta)
    corrected = end_point_corrected(a0, a3, theta)
    # the best orthogonal map of the printed vectors onto the FK's (the paper's frame is not drawn)
    U, _, Vt = np.linalg.svd(printed.T @ fk)
    best = printed @ (U @ Vt)
    th = theta
    r1 = a3 * np.stack(
        [-np.sin(th[:, 2]), np.sin(th[:, 1]) * np.cos(th[:, 2]), -np.cos(th[:, 1]) * np.cos(th[:, 2])], -1
    )
    r1n = np.linalg.norm(r1, axis=1) / a3
    r2n = np.linalg.norm(printed - r1, axis=1) / a0
    rn = np.linalg.norm(printed, axis=1)
    err = float(np.linalg.norm(printed - fk, axis=1).max())
    err_corr = float(np.linalg.norm(corrected - fk, axis=1).max())
    holds = err < 1e-9
    verdict = (
        "the printed form holds"
        if holds
        else (
            f"the printed form does not hold: |r2| / a0 spans {r2n.min():.3f}..{r2n.max():.3f} (a rigid link of length "
            f"a0 keeps 1), so no choice of frame makes it a position (best orthogonal fit still "
            f"{float(np.linalg.norm(best - fk, axis=1).max()):.3f} m off) and |r| reaches {rn.max():.4f} m > r_max = "
            f"{a0 + a3:.4f} m; r1 holds as a link (|r1| = a3 to {float(np.abs(r1n - 1).max()):.1e}); "
            f"the corrected form matches the FK to {err_corr:.1e} m"
        )
    )
    return PrintedFormCheck(
        samples=samples,
        seed=seed,
        theta2_deg=PRINTED_THETA2_DEG,
        theta3_deg=PRINTED_THETA3_DEG,
        max_printed_minus_fk_m=err,
        max_printed_minus_fk_best_frame_m=float(np.linalg.norm(best - fk, axis=1).max()),
        r1_norm_over_a3=[float(r1n.min()), float(r1n.max())],
        r2_norm_over_a0=[float(r2n.min()), float(r2n.max())],
        printed_r_range_m=[float(rn.min()), float(rn.max())],
        max_corrected_minus_fk_m=err_corr,
        verdict=verdict,
    )


# ------------------------------------------------------------------ the family
def selfmotion_family(machine: Machine, settings: FamilySettings | None = None) -> SelfMotionFamily:
    """The self-motion curves of (theta1, theta5, theta6, theta7) for r from r_min to r_max, patterns and switch.

    Args:
        machine: The cell; its mandrel ``a_prev`` is a0, joint z's ``a_prev`` is a3.
        settings: The sweep (default :class:`FamilySettings`).

    Raises:
        ConfigError: a0 = 0 (r_min = r_max: no family), a3 = 0, or settings out of range.
    """
    st = settings or FamilySettings()
    a0 = machine.joints[0].a_prev
    a3 = machine.joints[3].a_prev
    if a0 == 0.0:
        raise ConfigError(
            f"machine file {machine.source}: mandrel a_prev_m (a0) = 0 m makes r_min = |a0 - a3| = r_max = a0 + a3, "
            "no family; allowed: a0 != 0 (selfmotion --family --a0 M, or a machine file with it)"
        )
    if a3 == 0.0 or a0 < 0.0 or a3 < 0.0:
        raise ConfigError(f"machine file {machine.source}: a0 = {a0:g} m, a3 = {a3:g} m; allowed: a0 > 0, a3 > 0")
    if st.n_r < 2 or st.n_psi < 8 or not 0.0 < st.axis_angle_deg < 180.0:
        raise ConfigError(
            f"family settings n_r = {st.n_r}, n_psi = {st.n_psi}, axis angle = {st.axis_angle_deg:g} deg; "
            "allowed: n_r >= 2, n_psi >= 8, 0 < axis angle < 180"
        )
    beta = math.radians(st.axis_angle_deg)
    axis = axis_in_frame4(machine)
    u = sp_direction(axis, beta)
    r_lo, r_hi = abs(a0 - a3), a0 + a3
    psi = np.linspace(-math.pi, math.pi, st.n_psi, endpoint=False)
    curves = []
    for r in np.linspace(r_lo, r_hi, st.n_r):
        th = curve_angles(machine, a0, a3, float(r), u, psi)
        err = np.linalg.norm(end_point_fk(machine, a0, a3, th) - float(r) * u, axis=1).max()
        alpha = cone_angle(a0, a3, float(r))
        deg = np.degrees(th)
        curves.append(
            FamilyCurve(
                r_m=float(r),
                theta1_deg=float(deg[0, 0]),
                alpha_deg=math.degrees(alpha),
                pattern="b" if alpha > beta else "a",
                psi_deg=np.degrees(psi).tolist(),
                theta5_deg=deg[:, 1].tolist(),
                theta6_deg=deg[:, 2].tolist(),
                theta7_deg=deg[:, 3].tolist(),
                fk_max_error_m=float(err),
            )
        )
    numerical, brackets = find_switches(machine, a0, a3, u, axis, st.bisect_tol_m)
    closed, reason = closed_form_switches(a0, a3, beta)
    diff = (
        max(abs(x - y) for x, y in zip(numerical, closed, strict=True))
        if numerical and len(numerical) == len(closed)
        else None
    )
    direction = ["a->b" if switch_function(machine, a0, a3, r - 1e-6, u, axis) > 0 else "b->a" for r in numerical]
    return SelfMotionFamily(
        a0_m=a0,
        a3_m=a3,
        r_min_m=r_lo,
        r_max_m=r_hi,
        axis_angle_deg=st.axis_angle_deg,
        axis_frame4=axis.tolist(),
        sp_direction_frame4=u.tolist(),
        curves=curves,
        switch=PatternSwitch(
            numerical_m=numerical,
            brackets_m=brackets,
            closed_form_m=closed,
            max_difference_m=diff,
            direction=direction,
            no_closed_form_reason=reason,
        ),
        printed_form=check_printed_form(machine, a0),
    )
