"""The feasible self-motion set's topology (paper eq. 4): disjoint components per pose."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from afpsim import kinematics as kin
from afpsim.config import Config
from afpsim.machine import Machine
from afpsim.paths import course_for
from afpsim.planning.manifold import N_SLOTS, IKSolutions
from afpsim.planning.planner import course_poses, plan_course, pose_manifold, psi_grid
from afpsim.planning.topology import component_counts, course_topology, lifted_curves, pose_components


def _graph_components(sol: IKSolutions, feasible: np.ndarray, pose: int, periodic: bool) -> int:
    """Reference: connected components of the graph of feasible (slot, sample) nodes.

    Neighbouring samples are joined when their joint vectors are close (a grid
    step moves a wrist joint by hundredths of a radian; a 2 pi wrap or a wrist
    flip by more than 1 rad). Nothing of the lifted-curve bookkeeping is used.
    """
    q = sol.slot_q()[pose]  # (M, S, 7)
    ok = np.moveaxis(feasible[:, pose], 0, 1)  # (M, S)
    M = q.shape[0]
    node = -np.ones((M, N_SLOTS), dtype=int)
    node[ok] = np.arange(int(ok.sum()))
    rows, cols = [], []
    pairs = [(i, i + 1) for i in range(M - 1)] + ([(M - 1, 0)] if periodic else [])
    for i, j in pairs:
        close = np.abs(q[i, :, None, 1:] - q[j, None, :, 1:]).max(axis=-1) < 1.0  # joints 2..7
        a, b = np.nonzero(close & ok[i, :, None] & ok[j, None, :])
        rows += list(node[i, a])
        cols += list(node[j, b])
    n = int(ok.sum())
    if n == 0:
        return 0
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    return int(connected_components(graph, directed=False)[0])


@pytest.fixture(scope="module")
def course_manifold(cfg: Config, machine: Machine) -> tuple[IKSolutions, np.ndarray, np.ndarray]:
    course = course_for(cfg)
    sol, feasible = pose_manifold(cfg, machine, course_poses(course))
    return sol, feasible, course.arc_length


@pytest.mark.parametrize("periodic", [False, True])
def test_counts_equal_a_graph_search_on_the_default_course(
    course_manifold: tuple[IKSolutions, np.ndarray, np.ndarray], periodic: bool
) -> None:
    sol, feasible, _ = course_manifold
    counts = component_counts(sol, feasible, periodic)
    curves = lifted_curves(sol, feasible)
    for n in range(0, len(counts), 60):
        assert counts[n] == _graph_components(sol, feasible, n, periodic)
        assert counts[n] == len(pose_components(sol.psi, curves, n, periodic))


@pytest.mark.parametrize("periodic", [False, True])
def test_counts_equal_a_graph_search_on_random_poses(cfg: Config, machine: Machine, periodic: bool) -> None:
    """Random reachable poses: every count from 0 to several, wrist3 winding +-1 per turn."""
    rng = np.random.default_rng(31)
    T = kin.T_mandrel_tcp(machine, rng.uniform(machine.lower, machine.upper, (40, 7)))
    sol, feasible = pose_manifold(
        dataclasses.replace(cfg, plan=dataclasses.replace(cfg.plan, psi_samples=360)), machine, T
    )
    counts = component_counts(sol, feasible, periodic)
    assert len(set(counts.tolist())) >= 3
    for n in range(len(T)):
        assert counts[n] == _graph_components(sol, feasible, n, periodic)


def _boxed(machine: Machine, q: np.ndarray, half_width: float) -> Machine:
    """The machine with the y and z slides limited to q's position +- half_width."""
    joints = list(machine.joints)
    for j in (2, 3):
        joints[j] = dataclasses.replace(joints[j], lower=q[j] - half_width, upper=q[j] + half_width)
    return dataclasses.replace(machine, joints=tuple(joints))


@pytest.mark.parametrize(("wrist3", "expected"), [(0.5, 1), (2.5, 2), (-2.5, 2)])
def test_count_known_by_construction(cfg: Config, machine: Machine, wrist3: float, expected: int) -> None:
    """The y/z slides boxed round one configuration q*: its wrist-centre circle passes the box once.

    Inside the window the wrist stays near q*'s (wrist1 0.3 rad, wrist2 0.8 rad):
    branch b = +1 only (b = -1 has wrist1 = 0.3 - pi, outside +-90 deg). wrist3 at
    0.5 rad fits the +-260 deg range once; at +-2.5 rad also shifted by -+2 pi
    (-3.78 / +3.78 rad): two configurations 2 pi apart in wrist3, two components
    over the same psi window. Boxed away from the circle: none.
    """
    q_star = np.array([0.4, 0.1, 0.2, 0.1, 0.3, 0.8, wrist3])
    T = kin.T_mandrel_tcp(machine, q_star)[None]
    half = 0.02
    boxed = _boxed(machine, q_star, half)
    sol, feasible = pose_manifold(cfg, boxed, T)
    grid = psi_grid(cfg.plan.psi_samples)
    p_wc = kin.T_base_frames(machine, q_star)[5, :3, 3]
    radius = math.hypot(p_wc[1], p_wc[0])  # frame 1: z1 is the mandrel axis
    for periodic in (False, True):
        topo = course_topology(sol, feasible, np.zeros(1), periodic)
        assert topo.counts.tolist() == [expected]
        comps = topo.components[0]
        assert len(comps) == expected
        for c in comps:
            assert c.branch == 0
            assert c.psi_start <= q_star[0] <= c.psi_end
            assert c.psi_end - c.psi_start <= 2 * math.sqrt(2) * half / radius + 2 * (grid[1] - grid[0])
        assert {c.wrap for c in comps} == ({0} if expected == 1 else {0, -int(np.sign(wrist3))})
    far = _boxed(machine, q_star + np.array([0, 0, 0.5, 0, 0, 0, 0]), half)
    sol, feasible = pose_manifold(cfg, far, T)
    assert component_counts(sol, feasible, False).tolist() == [0]


def test_plan_report_and_plan_carry_the_topology(cfg: Config) -> None:
    plan = plan_course(cfg)
    assert plan.topology is not None
    topo = plan.report["topology"]
    assert topo["components_per_pose"] == plan.topology.counts.tolist()
    assert len(topo["components_per_pose"]) == plan.course.n_samples
    assert topo["components_min"] >= 1  # the planned route runs through one at every pose
    for seg in topo["segments"]:
        assert len(seg["intervals_at_first_pose"]) == seg["components"]
        assert all(
            seg["components"] == c for c in topo["components_per_pose"][seg["first_index"] : seg["last_index"] + 1]
        )


def test_closed_loops_and_wrist_cuts_on_a_skewed_gantry(cfg: Config, machine: Machine) -> None:
    """A cross-slide turned by 50 deg (theta3 = -40 deg) tilts the ram off the plane normal to the
    mandrel axis, so wrist3 can wind 0 times per turn (and wrist1 then winds once); with the
    continuous mandrel and wrist1/wrist2 open to +-180 deg, curves run into wrist1's atan2 cut,
    where a component must end. The counts still equal the graph search."""
    j = list(machine.with_continuous_mandrel().joints)
    j[2] = dataclasses.replace(j[2], theta=math.radians(-40.0))
    for i in (1, 2, 3):
        j[i] = dataclasses.replace(j[i], lower=-10.0, upper=10.0)
    for i in (4, 5):
        j[i] = dataclasses.replace(j[i], lower=-math.pi, upper=math.pi)
    skewed = dataclasses.replace(machine, joints=tuple(j))
    rng = np.random.default_rng(5)
    q = np.zeros((80, 7))
    q[:, 1:4] = rng.uniform(-1.0, 1.0, (80, 3))
    q[:, 4:] = rng.uniform(-3.0, 3.0, (80, 3))
    q[:, 5] = rng.uniform(-1.9, 1.9, 80)
    small = dataclasses.replace(cfg, plan=dataclasses.replace(cfg.plan, psi_samples=360))
    sol, feasible = pose_manifold(small, skewed, kin.T_mandrel_tcp(skewed, q))
    curves = lifted_curves(sol, feasible)
    assert (curves.winding == 0).any() and (np.abs(curves.winding) == 1).any()
    assert not curves.continuous.all()  # wrist1 crosses its cut somewhere feasible-looking
    counts = component_counts(sol, feasible, True)
    for n in range(len(q)):
        assert counts[n] == _graph_components(sol, feasible, n, True)
        assert len(pose_components(sol.psi, curves, n, True)) == counts[n]
