"""Maps of a course's self-motion manifold for reports and figures.

The psi grid, one pose's manifold (the paper's Fig. 4), the downsampled
map of the whole course the figures draw, the tightest pose and the
topology (disjoint feasible components per pose, eq. 4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from afpsim.config import Config
from afpsim.machine import Machine
from afpsim.paths import Course
from afpsim.planning.diagnose import feasible_nodes
from afpsim.planning.manifold import IKSolutions, closed_form
from afpsim.planning.metrics import (
    course_poses,
)
from afpsim.planning.search import Grid, Problem, layer, levels
from afpsim.planning.topology import CourseTopology, course_topology

FloatArray = NDArray[np.float64]


MAP_CELLS = 1_000_000
"""Largest manifold map a plan keeps for its figures (cells)."""

MAP_ROWS = 500
"""At most this many course samples in the :class:`NodeMap`."""


@dataclass(frozen=True)
class ManifoldMap:
    """The course's manifold map for figures: the cheapest node penalty of any slot.

    Downsampled to at most :data:`MAP_CELLS` cells by taking every k-th pose
    and every l-th mandrel angle (a figure cannot show more).

    Attributes:
        s: Arc length of the rows [m], ``(n,)``.
        psi: Mandrel angle of the columns [rad], ``(m,)``.
        cost: Cheapest node penalty, ``inf`` where no slot is feasible, ``(n, m)`` float32.
    """

    s: FloatArray
    psi: FloatArray
    cost: NDArray[np.float32]


@dataclass(frozen=True)
class PoseManifold:
    """The self-motion manifold of one course pose (the paper's Fig. 4).

    Attributes:
        pose: Course sample index.
        s_m: Its arc length [m].
        psi: The mandrel-angle grid [rad], ``(M,)``.
        solutions: Closed-form solutions of that pose over ``psi``.
        feasible: ``(N_SLOTS, 1, M)``, the singularity floor applied.
    """

    pose: int
    s_m: float
    psi: FloatArray
    solutions: IKSolutions
    feasible: NDArray[np.bool_]


def psi_grid(samples: int) -> FloatArray:
    """Mandrel-angle grid over one turn, [-pi, pi) [rad]."""
    return np.linspace(-math.pi, math.pi, samples, endpoint=False)


def pose_manifold(cfg: Config, machine: Machine, T_mandrel_tcp: FloatArray) -> tuple[IKSolutions, NDArray[np.bool_]]:
    """Self-motion manifold of poses ``(N, 4, 4)`` over the configured psi grid.

    Returns:
        The solutions and their feasibility ``(N_SLOTS, N, M)`` with the
        singularity floor applied.
    """
    sol, feasible = closed_form(machine).manifold(T_mandrel_tcp, psi_grid(cfg.plan.psi_samples))
    return sol, feasible_nodes(sol, feasible, cfg.plan.min_sin_theta6)


def feasible_share(feasible: NDArray[np.bool_]) -> FloatArray:
    """Share of the mandrel angles at which some slot is feasible, per pose ``(N,)``."""
    out: FloatArray = feasible.any(axis=0).mean(axis=1)
    return out


def tightest_pose(feasible: NDArray[np.bool_]) -> int:
    """The pose with the smallest share of feasible mandrel angles."""
    return int(np.argmin(feasible_share(feasible)))


@dataclass(frozen=True)
class NodeMap:
    """A downsampled map of the course's manifold, for the report and the figures.

    Attributes:
        index: Course samples of the rows, ``(n,)``.
        psi: Mandrel angles of the columns [rad], ``(m,)``.
        feasible: Feasible nodes per slot, ``(N_SLOTS, n, m)``.
        cost: Cheapest node penalty over the slots, inf where none is feasible, ``(n, m)``.
    """

    index: NDArray[np.int64]
    psi: FloatArray
    feasible: NDArray[np.bool_]
    cost: FloatArray


def map_index(n: int) -> NDArray[np.int64]:
    """The course samples of the node map's rows: every k-th of ``n``, at most :data:`MAP_ROWS`."""
    return np.arange(0, n, max(1, math.ceil(n / MAP_ROWS)))


def manifold_map(cfg: Config, problem: Problem, T: FloatArray) -> NodeMap:
    """The manifold of (at most :data:`MAP_ROWS`) course samples on the coarse grid."""
    index = map_index(T.shape[0])
    grid = Grid(levels(cfg.plan.psi_samples, cfg.plan.coarse_psi_samples)[0])
    L = layer(problem, T[index], grid, np.zeros(len(index), dtype=np.int64), grid.samples)
    feasible = np.isfinite(L.node)
    return NodeMap(index, grid.psi, feasible, L.node.min(axis=0))


def map_topology(cfg: Config, problem: Problem, T: FloatArray, course: Course, periodic: bool) -> CourseTopology:
    """The self-motion topology of every course sample on the coarse grid (the map's psi samples).

    Every pose, but on the coarse grid only: the search never holds the full-grid manifold.
    """
    grid = Grid(levels(cfg.plan.psi_samples, cfg.plan.coarse_psi_samples)[0])
    sol, feasible = problem.ik.manifold(T, grid.psi)
    feasible = feasible_nodes(sol, feasible, problem.min_sin_theta6)
    return course_topology(sol, feasible, course.arc_length, periodic=periodic)


def pose_manifold_of(
    course: Course, grid: FloatArray, sol: IKSolutions, feasible: NDArray[np.bool_], pose: int
) -> PoseManifold:
    """The manifold of course sample ``pose``, cut from the whole course's."""
    idx = np.array([pose])
    return PoseManifold(pose, float(course.arc_length[pose]), grid, sol.take(idx), feasible[:, idx])


def tightest_pose_manifold(cfg: Config, machine: Machine, course: Course) -> PoseManifold:
    """The manifold of the course's tightest pose, for plans that carry none (mink, plan files)."""
    grid = psi_grid(cfg.plan.psi_samples)
    sol, feasible = pose_manifold(cfg, machine, course_poses(course))
    return pose_manifold_of(course, grid, sol, feasible, tightest_pose(feasible))
