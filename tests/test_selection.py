"""Global route selection: the banded DP against brute force, the dense ladder and random routes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from afpsim.config import Config, CourseConfig, MachineConfig
from afpsim.machine import Machine, machine_for
from afpsim.mandrel import SDuct
from afpsim.paths import Course, course_for, generate_course
from afpsim.planning import dense as ref
from afpsim.planning import selection as sel
from afpsim.planning.diagnose import feasible_nodes
from afpsim.planning.manifold import N_SLOTS, ClosedFormIK
from afpsim.planning.planner import (
    cost_weights,
    course_poses,
    dp_stages,
    psi_grid,
    step_times,
    take_poses,
)


@pytest.fixture(scope="module")
def default_course(duct: SDuct, cfg: Config):
    return generate_course(duct, cfg.course, cfg.process)


def _instance(machine: Machine, cfg: Config, T: np.ndarray, psi: np.ndarray):
    sol, feasible = ClosedFormIK(machine).manifold(T, psi)
    feasible = feasible_nodes(sol, feasible, cfg.plan.min_sin_theta6)
    return sol, sel.node_costs(sol, feasible, cost_weights(cfg, machine))


@pytest.mark.parametrize("seed", range(5))
def test_banded_dp_equals_exhaustive_search_and_dense_ladder(
    machine: Machine, cfg: Config, default_course, seed: int
) -> None:
    """6 poses x 12 mandrel samples x all 6 slots; steps long enough that psi may move one sample."""
    rng = np.random.default_rng(seed)
    start = int(rng.integers(0, default_course.n_samples - 80))
    T = course_poses(default_course)[start + np.arange(6) * 12]
    psi = np.linspace(-math.pi, math.pi, 12, endpoint=False) + rng.uniform(0.0, 0.5)
    sol, node = _instance(machine, cfg, T, psi)
    dt = np.full(5, 0.2)  # 3 rad/s x 0.2 s = 0.6 rad > one 30 deg sample
    banded = sel.banded_dp(sol, node, dt, machine.velocity_limits, machine.cost_weights)
    dense = ref.dense_ladder_dp(sol, node, dt, machine.velocity_limits, machine.cost_weights)
    brute = ref.exhaustive_search(sol, node, dt, machine.velocity_limits, machine.cost_weights)
    assert math.isfinite(brute)
    assert banded is not None and dense is not None
    assert banded.cost == pytest.approx(brute, rel=1e-12)
    assert dense.cost == pytest.approx(brute, rel=1e-12)
    assert sel.route_cost(sol, node, banded, machine.cost_weights) == pytest.approx(banded.cost, rel=1e-12)


def test_dp_reports_no_route_when_none_exists(machine: Machine, cfg: Config, default_course) -> None:
    T = course_poses(default_course)[:4]
    psi = psi_grid(24)
    sol, node = _instance(machine, cfg, T, psi)
    node[:, 2] = np.inf
    assert sel.banded_dp(sol, node, np.full(3, 0.2), machine.velocity_limits, machine.cost_weights) is None
    assert sel.reachable_until(sol, node, np.full(3, 0.2), machine.velocity_limits, False) == 2


def _random_feasible_route(sol, node, dt, machine: Machine, rng: np.random.Generator) -> sel.Route:
    """A uniformly random walk over edges that can still reach the last pose."""
    inst = sel.instance(sol, node, dt, machine.velocity_limits, machine.cost_weights, False)
    deltas = sel.band_deltas(inst, dt, float(machine.velocity_limits[0]))
    N, M = node.shape[1], node.shape[2]
    edges = [sel.stage_edges(inst, i, i + 1, deltas) for i in range(N - 1)]
    alive = [np.zeros(N_SLOTS * M, bool) for _ in range(N)]
    alive[-1] = np.isfinite(node[:, -1]).reshape(-1)
    for i in range(N - 2, -1, -1):
        cost, src = edges[i][0][0].reshape(N_SLOTS, -1, M), edges[i][1][0].reshape(N_SLOTS, -1, M)
        ok = np.isfinite(cost) & alive[i + 1].reshape(N_SLOTS, 1, M)
        back = np.zeros(N_SLOTS * M, bool)
        back[src[ok]] = True
        alive[i] = back & np.isfinite(node[:, i]).reshape(-1)
    here = int(rng.choice(np.flatnonzero(alive[0])))
    nodes = [here]
    for i in range(N - 1):
        cost, src = edges[i][0][0].reshape(-1), edges[i][1][0].reshape(-1)
        targets = np.repeat(np.arange(N_SLOTS * M).reshape(N_SLOTS, 1, M), len(deltas), axis=1).reshape(-1)
        ok = (src == here) & np.isfinite(cost) & alive[i + 1][targets]
        here = int(rng.choice(targets[ok]))
        nodes.append(here)
    slots, js = np.divmod(np.array(nodes), M)
    return sel.Route(js, slots, np.zeros(N, dtype=np.int64), math.nan)


def test_dp_route_never_costs_more_than_random_feasible_routes(machine: Machine, cfg: Config, default_course) -> None:
    T = course_poses(default_course)
    psi = psi_grid(180)
    dt = 4.0 * step_times(default_course, cfg.process.layup_speed_m_s)  # coarse grid: allow one sample per step
    sol, node = _instance(machine, cfg, T, psi)
    best = sel.banded_dp(sol, node, dt, machine.velocity_limits, machine.cost_weights)
    assert best is not None
    rng = np.random.default_rng(0)
    for _ in range(5):
        route = _random_feasible_route(sol, node, dt, machine, rng)
        cost = sel.route_cost(sol, node, route, machine.cost_weights)
        assert math.isfinite(cost)
        assert best.cost <= cost + 1e-9


def test_band_is_what_the_mandrel_velocity_limit_allows() -> None:
    step = math.radians(0.5)
    assert sel.band_width(step, np.array([0.004]), 3.0) == 1  # 12 mrad per 4 ms step
    assert sel.band_width(step, np.array([0.004]), 1.0) == 0
    assert sel.band_width(step, np.array([0.02]), 3.0) == 6


def _hoop(s0_m: float) -> tuple[Config, Machine, Course]:
    """One turn round the section at station s0_m, with the continuous mandrel option."""
    cfg_h = Config(
        machine=MachineConfig(continuous_mandrel=True),
        course=CourseConfig(alpha_deg=90.0, s0_m=s0_m, turns=1.0, phi0_deg=0.0),
    )
    return cfg_h, machine_for(cfg_h), course_for(cfg_h)


def test_hoop_with_continuous_mandrel_winds_a_whole_turn() -> None:
    cfg_h, machine, course = _hoop(0.15)
    psi = psi_grid(720)
    sol, node = _instance(machine, cfg_h, course_poses(course), psi)
    stages = dp_stages(course, psi, machine.velocity_limits[0], cfg_h.process.layup_speed_m_s, cfg_h.plan.min_band)
    dt = np.diff(course.arc_length[stages]) / cfg_h.process.layup_speed_m_s
    assert sel.band_width(psi[1] - psi[0], dt, machine.velocity_limits[0]) >= cfg_h.plan.min_band
    sub = take_poses(sol, stages)
    route = sel.banded_dp(sub, node[:, stages], dt, machine.velocity_limits, machine.cost_weights, continuous=True)
    assert route is not None
    q = sel.route_joints(sub, route)
    travel = q[-1, 0] - q[0, 0]
    assert abs(abs(travel) - 2 * math.pi) < math.radians(30)
    assert np.all(np.abs(np.diff(q[:, 0])) <= machine.velocity_limits[0] * dt + 1e-12)


def test_mid_duct_hoop_needs_a_wrist_branch_flip() -> None:
    """At mid-duct the section is tilted 25 deg: each wrist branch covers only part of the hoop."""
    _, machine, course = _hoop(0.7)
    sol, feasible = ClosedFormIK(machine).manifold(course_poses(course), psi_grid(720))
    per_branch = np.stack([feasible[:3].any(axis=(0, 2)), feasible[3:].any(axis=(0, 2))])
    assert per_branch.any(axis=0).all()  # every pose is reachable ...
    assert not per_branch.all(axis=1).any()  # ... but by neither branch all the way round


@pytest.mark.parametrize("unlimited", [(), (0, 6), (0, 1, 2, 3, 4, 5, 6)])
def test_node_costs_are_the_scalar_margin_and_singularity_ramps(
    machine: Machine, cfg: Config, default_course, unlimited: tuple[int, ...]
) -> None:
    """Every node of a few poses on a coarse grid, against the documented formula evaluated node by node:
    ``margin * sum_j ramp(margin_j / range_j)`` over the limited joints plus ``singularity * ramp(|sin theta6|)``,
    inf where infeasible (a random mask); joints without limits add nothing."""
    import dataclasses

    T = course_poses(default_course)[:: default_course.n_samples // 5]
    sol, _ = ClosedFormIK(machine).manifold(T, psi_grid(36))
    lo, hi = sol.lower.copy(), sol.upper.copy()
    lo[list(unlimited)], hi[list(unlimited)] = -np.inf, np.inf
    sol = dataclasses.replace(sol, lower=lo, upper=hi)
    feasible = np.random.default_rng(1).random((N_SLOTS,) + sol.sin_theta6.shape) < 0.7
    w = cost_weights(cfg, machine)
    node = sel.node_costs(sol, feasible, w)
    q = sol.slot_q()  # (N, M, slots, 7)

    def ramp(x: float, threshold: float) -> float:
        return max(1.0 - x / threshold, 0.0) ** 2

    for i in range(q.shape[0]):
        for j in range(q.shape[1]):
            for s in range(N_SLOTS):
                if not feasible[s, i, j]:
                    assert node[s, i, j] == math.inf
                    continue
                margin = 0.0
                for k in range(7):
                    if math.isfinite(lo[k]) and math.isfinite(hi[k]):
                        m = min(q[i, j, s, k] - lo[k], hi[k] - q[i, j, s, k]) / (hi[k] - lo[k])
                        margin += ramp(m, w.margin_threshold)
                want = w.margin * margin + w.singularity * ramp(float(sol.sin_theta6[i, j]), w.singularity_threshold)
                assert node[s, i, j] == pytest.approx(want, rel=1e-12, abs=1e-15)
