"""How far a tool motion strays from the course: the measure of the post and of the replay.

The reference is the course itself (its sampled poses, DESIGN.md section 5),
never a plan's forward kinematics: a cubic spline through the course positions
in arc length, resampled densely as a polyline, and the tool axis z_T
interpolated along it. A TCP point's deviation is its distance to the nearest
point of that polyline; its tool-axis deviation is the angle to the course's
z_T there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

from afpsim.paths import Course
from afpsim.sim.verify import segment_distance

FloatArray = NDArray[np.float64]

#: Polyline vertices whose neighbouring segments a deviation query searches (two passes of a course, each
#: with its two vertices nearer than the spacing, fit).
NEAREST_VERTICES = 4


@dataclass(frozen=True)
class Deviation:
    """Where points lie relative to the course, each ``(n,)``.

    Attributes:
        distance: To the nearest course point [m].
        tool_axis: Angle between the point's z_T and the course's z_T there [rad].
    """

    distance: FloatArray
    tool_axis: FloatArray


class CourseReference:
    """The course as a dense polyline with its tool frames, for deviation queries.

    Args:
        course: The desired course.
        spacing: Polyline spacing [m]; its sag on the course's curvature is
            below ``spacing^2 kappa / 8`` (0.01 um at 0.1 mm on a 0.2 m radius).
    """

    def __init__(self, course: Course, spacing: float = 1.0e-4) -> None:
        arc = course.arc_length
        n = max(int(np.ceil((arc[-1] - arc[0]) / spacing)) + 1, 2)
        self.arc = np.linspace(arc[0], arc[-1], n)
        self.p = CubicSpline(arc, course.p_mandrel_tcp, axis=0)(self.arc)
        R = CubicSpline(arc, course.R_mandrel_tcp.reshape(-1, 9), axis=0)(self.arc).reshape(-1, 3, 3)
        self.R = _orthonormal(R)
        self._tree = cKDTree(self.p)

    def arc_at(self, p: FloatArray) -> FloatArray:
        """Arc length [m] ``(n,)`` of the polyline vertex nearest to each TCP position ``(n, 3)`` [m]."""
        _, i = self._tree.query(p)
        out: FloatArray = self.arc[i]
        return out

    def measure(self, p: FloatArray, R: FloatArray) -> Deviation:
        """Deviation of TCP positions ``(n, 3)`` [m] with tool frames ``(n, 3, 3)`` from the course.

        The nearest point is sought on the segments next to the
        :data:`NEAREST_VERTICES` nearest polyline vertices, not only the
        nearest one: where a course comes back close to itself (a hoop whose
        end overlaps its start, a few um across), the nearest vertex can lie
        on the other pass while the nearest point is on this one.
        """
        k = min(NEAREST_VERTICES, len(self.arc))
        _, near = self._tree.query(p, k=k)
        near = np.asarray(near).reshape(len(p), k)
        best_d = np.full(len(p), np.inf)
        best_u = np.zeros(len(p))
        best_a = np.zeros(len(p), dtype=np.int64)
        for i in near.T:
            for a in (np.maximum(i - 1, 0), np.minimum(i, len(self.arc) - 2)):
                d, u = segment_distance(p, self.p[a], self.p[a + 1])
                better = d < best_d
                best_d, best_u = np.where(better, d, best_d), np.where(better, u, best_u)
                best_a = np.where(better, a, best_a)
        w = best_u[:, None, None]
        z_c = _orthonormal((1.0 - w) * self.R[best_a] + w * self.R[best_a + 1])[:, :, 2]
        z = R[:, :, 2]
        axis = np.arctan2(np.linalg.norm(np.cross(z, z_c), axis=1), np.einsum("ij,ij->i", z, z_c))
        return Deviation(best_d, axis)


def _orthonormal(R: FloatArray) -> FloatArray:
    """The nearest rotations to ``(n, 3, 3)`` matrices (polar factor by SVD)."""
    U, _, Vt = np.linalg.svd(R)
    out: FloatArray = U @ Vt
    return out
