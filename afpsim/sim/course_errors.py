"""Simulated errors measured against the course's desired poses, never against the plan's own kinematics.

:func:`afpsim.sim.simulate.simulate` compares the simulated tool with the
forward kinematics of the reference joints it was driven with. That says how
well the servos follow the plan, not whether the tow lands on the course: a
plan for another course would look perfect. DESIGN.md section 5 therefore
measures every simulated error against ``desired_path.csv``; this module
replaces, over the course phase, the desired pose of every control step with
the course pose there and recomputes the errors from it.

The course pose of a step is found along the course: the plan's reference
tool position is projected onto the course's polyline (nearest sample, then
the nearer of its two segments), and the course position and tool frame are
interpolated there (frames geodesically). Along-track lag of the simulated
tool behind the reference is thus kept in the in-plane error, and any
distance of the plan from the course is added to it.

The nearest sample is looked for along the course, not over all of it: a
course may pass close to itself (a hoop of more than one turn ends beside
its own start, 0.5 mm away), and the nearest sample of a step near the end
would then be one at the start. The steps are in time order, so a step's
arc length along the course is estimated from the reference's own path
length (scaled to the course's), and only samples within a quarter of the
course (at least 20 samples) of that estimate are candidates.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from afpsim.kinematics import quat_wxyz_to_matrix, rotation_angle
from afpsim.paths import Course
from afpsim.sim.simulate import SimResult
from afpsim.sim.verify import segment_distance, slerp_frames

FloatArray = NDArray[np.float64]


def course_poses_at(course: Course, p_mandrel: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The course pose nearest along the course to each point.

    Args:
        course: The desired course.
        p_mandrel: Points ``(K, 3)`` in M [m].

    Returns:
        Course positions ``(K, 3)`` [m] and tool rotations ``(K, 3, 3)`` in M
        at the foot of each point on the course's polyline.
    """
    c = course.p_mandrel_tcp
    n = c.shape[0]
    i = _nearest_along(course, np.asarray(p_mandrel, dtype=float))
    best_j = np.zeros(i.size, dtype=int)
    best_u = np.zeros(i.size)
    best_d = np.full(i.size, np.inf)
    for j in (np.maximum(i - 1, 0), np.minimum(i, n - 2)):
        dist, u = segment_distance(p_mandrel, c[j], c[j + 1])
        closer = dist < best_d
        best_j, best_u, best_d = np.where(closer, j, best_j), np.where(closer, u, best_u), np.minimum(dist, best_d)
    a, b = c[best_j], c[best_j + 1]
    R = slerp_frames(course.R_mandrel_tcp[best_j], course.R_mandrel_tcp[best_j + 1], best_u)
    return a + best_u[:, None] * (b - a), R


def _nearest_along(course: Course, p: FloatArray) -> NDArray[np.int64]:
    """Index of the nearest course sample of each point ``(K, 3)``, among those near the point's place along the course.

    The points are a path in time order; its path length, scaled to the
    course's arc length, estimates each point's arc length, and only samples
    within ``max(L / 4, 20 samples)`` of it count (DESIGN.md section 5: a
    course that passes beside itself is measured where the tool is on it).
    """
    c, arc = course.p_mandrel_tcp, course.arc_length
    n = c.shape[0]
    if p.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    ell = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    span = float(arc[-1] - arc[0])
    sigma = arc[0] + (ell / ell[-1] * span if ell[-1] > 0.0 else np.zeros_like(ell))
    window = max(0.25 * span, 20.0 * span / max(n - 1, 1))
    k = min(n, 32)
    _, idx = cKDTree(c).query(p, k=k)
    idx = np.asarray(idx, dtype=np.int64).reshape(p.shape[0], k)
    ok = np.abs(arc[idx] - sigma[:, None]) <= window
    first = np.argmax(ok, axis=1)
    out: NDArray[np.int64] = idx[np.arange(idx.shape[0]), first]
    for r in np.flatnonzero(~ok.any(axis=1)):  # none of the k nearest in the window: search the window itself
        cand = np.flatnonzero(np.abs(arc - sigma[r]) <= window)
        cand = cand if cand.size else np.arange(n)
        out[r] = cand[np.argmin(np.linalg.norm(c[cand] - p[r], axis=1))]
    return out


def measure_against_course(result: SimResult, course: Course) -> SimResult:
    """The simulation with its desired poses and errors, over the course phase, taken from the course.

    Args:
        result: What :func:`afpsim.sim.simulate.simulate` measured.
        course: The course the plan was to lay (``desired_path.csv``).

    Returns:
        A copy whose ``p_desired``, ``R_desired``, ``in_plane_error``,
        ``tool_axis_error`` and ``orientation_error`` are measured against the
        course on course-phase steps (approach, settle and retract keep the
        plan's, there being no course pose there). ``normal_offset`` is
        already measured against the analytic surface.
    """
    c = result.course
    if course.n_samples < 2 or not c.any():
        return result
    p_des, R_des = course_poses_at(course, result.p_desired[c])
    p_sim = result.p_mandrel_tcp[c]
    R_sim = quat_wxyz_to_matrix(result.quat_mandrel_tcp[c])
    err = p_sim - p_des
    z_des, z_sim = R_des[:, :, 2], R_sim[:, :, 2]
    err_t = err - np.einsum("ij,ij->i", err, z_des)[:, None] * z_des
    axis = np.arctan2(np.linalg.norm(np.cross(z_sim, z_des), axis=1), np.einsum("ij,ij->i", z_sim, z_des))

    def put(old: FloatArray, new: FloatArray) -> FloatArray:
        out = old.copy()
        out[c] = new
        return out

    return dataclasses.replace(
        result,
        p_desired=put(result.p_desired, p_des),
        R_desired=put(result.R_desired, R_des),
        in_plane_error=put(result.in_plane_error, np.linalg.norm(err_t, axis=1)),
        tool_axis_error=put(result.tool_axis_error, axis),
        orientation_error=put(result.orientation_error, rotation_angle(R_sim, R_des)),
    )
