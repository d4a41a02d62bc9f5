"""Route search: the streamed kernel against the in-memory banded DP, the time term against the dense
ladder, coarse-to-fine against the full grid, the budget refusal."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest

from afpsim.config import Config
from afpsim.errors import ConfigError
from afpsim.machine import Machine
from afpsim.mandrel import SDuct
from afpsim.paths import generate_course
from afpsim.planning import dense as ref
from afpsim.planning import search
from afpsim.planning import selection as sel
from afpsim.planning.diagnose import feasible_nodes
from afpsim.planning.manifold import ClosedFormIK
from afpsim.planning.planner import (
    check_budget,
    cost_weights,
    course_poses,
    dp_stages,
    psi_grid,
    search_problem,
)


@pytest.fixture(scope="module")
def course(duct: SDuct, cfg: Config):
    return generate_course(duct, cfg.course, cfg.process)


def _stages(course, cfg: Config, M: int) -> np.ndarray:
    return dp_stages(course, psi_grid(M), 3.0, cfg.process.layup_speed_m_s, cfg.plan.min_band)


def _problem(cfg: Config, machine: Machine, time_weight: float) -> search.Problem:
    plan = dataclasses.replace(cfg.plan, time_weight=time_weight)
    return search_problem(dataclasses.replace(cfg, plan=plan), machine)


def test_streamed_full_search_returns_the_banded_dp_route_node_for_node(
    cfg: Config, machine: Machine, course, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Default course, 180 samples, time weight 0: same samples, slots and cost; blocks of a few stages."""
    M = 180
    stages = _stages(course, cfg, M)
    T = course_poses(course)[stages]
    dt = np.diff(course.arc_length[stages]) / cfg.process.layup_speed_m_s
    sol, feasible = ClosedFormIK(machine).manifold(T, psi_grid(M))
    node = sel.node_costs(sol, feasible_nodes(sol, feasible, cfg.plan.min_sin_theta6), cost_weights(cfg, machine))
    ref = sel.banded_dp(sol, node, dt, machine.velocity_limits, machine.cost_weights)
    assert ref is not None
    monkeypatch.setattr(search, "BLOCK_EDGES", 6 * 9 * M * 5)  # 5 stages per block
    found = search.full_search(_problem(cfg, machine, 0.0), T, search.Grid(M), dt)
    assert found is not None
    assert np.array_equal(found.j, ref.j) and np.array_equal(found.slot, ref.slot)
    assert found.cost == ref.cost


def _dead_branch_layers(cfg: Config, machine: Machine, course, M: int, n: int, dies: int):
    """Closed-form layers on the full grid (joint limits ignored) where wrist branch ``dies`` is infeasible over
    stages 12..22 and the other has holes at 30..32."""
    stages = _stages(course, cfg, 180)[:n]
    sol, _ = ClosedFormIK(machine).manifold(course_poses(course)[stages], psi_grid(M))
    feasible = np.ones((sel.N_SLOTS, n, M), dtype=bool)
    feasible[3 * dies : 3 * dies + 3, 12:23] = False
    feasible[3 * (1 - dies) : 3 * (2 - dies), 30:33, ::2] = False
    node = sel.node_costs(sol, feasible, cost_weights(cfg, machine))
    lo = np.zeros((n, 1), dtype=np.int64)

    def layers(i0: int, i1: int) -> search.Layer:
        part = sol.take(slice(i0, i1 + 1))
        return search.Layer(
            np.broadcast_to(part.psi_grid, (i1 + 1 - i0, M)).copy(),
            part.gantry,
            part.branch_wrist(),
            node[:, i0 : i1 + 1],
            lo[i0 : i1 + 1],
        )

    return sol, node, layers


@pytest.mark.parametrize("wrap", [False, True])
@pytest.mark.parametrize("dies", [0, 1])
def test_a_wrist_branch_that_dies_and_revives_between_blocks_keeps_the_banded_dp_route(
    cfg: Config, machine: Machine, course, monkeypatch: pytest.MonkeyPatch, wrap: bool, dies: int
) -> None:
    """Both wrist branches feasible (the joint limits ignored), then one dead over whole blocks and
    feasible again (a wrist flip is no step, so the route takes the other): the kernel skips a dead
    branch's edges and recursion, and still returns banded_dp's route and cost."""
    M, n = 48, 40
    dt = np.full(n - 1, 0.4)
    sol, node, layers = _dead_branch_layers(cfg, machine, course, M, n, dies)
    ref = sel.banded_dp(sol, node, dt, machine.velocity_limits, machine.cost_weights, continuous=wrap)
    assert ref is not None and np.all(ref.slot // 3 == 1 - dies)
    problem = dataclasses.replace(_problem(cfg, machine, 0.0), continuous=wrap)
    monkeypatch.setattr(search, "BLOCK_EDGES", 6 * 9 * M * 5)  # 5 stages per block
    k = search._band(search.Grid(M), dt, float(machine.velocity_limits[0]))
    table = search.layer_table(layers, n, M, dt, problem, k, wrap)
    assert table is not None
    found = table.best()
    assert found is not None
    assert np.array_equal(found.j % M, ref.j % M) and np.array_equal(found.slot, ref.slot)
    assert found.cost == pytest.approx(ref.cost, rel=1e-12)


@pytest.mark.parametrize("case", ["windows", "full", "full-continuous", "dead-branch", "dead-branch-continuous"])
def test_the_compiled_dp_step_is_the_vectorised_one_bit_for_bit(
    cfg: Config, machine: Machine, course, monkeypatch: pytest.MonkeyPatch, case: str
) -> None:
    """dp_kernel.advance against the vectorised step (dp_reference): the same final costs and back-pointers,
    bit for bit, on two drifting windows of a limited mandrel (columns off the grid), the whole grid with and
    without wrap, and a wrist branch dead over whole blocks; time weight on, blocks of a few stages."""
    continuous = case.endswith("continuous")
    problem = dataclasses.replace(_problem(cfg, machine, 2.0), continuous=continuous)
    M, n = 90, 40
    if case.startswith("dead"):
        _, _, layers = _dead_branch_layers(cfg, machine, course, M, n, dies=1)
        dt = np.full(n - 1, 0.4)
        width, wrap = M, continuous
    else:
        stages = _stages(course, cfg, M)[:n]
        T = course_poses(course)[stages]
        dt = np.diff(course.arc_length[stages]) / cfg.process.layup_speed_m_s
        grid = search.Grid(M)
        if case == "windows":
            half = 6
            route = search.full_search(problem, T, grid, dt)
            assert route is not None
            wobble = np.random.default_rng(7).integers(-2, 3, size=n)
            # round the full grid's route, and one that leaves the grid's low end
            lo = np.stack([route.j - half + wobble, np.minimum(np.arange(n) // 4 - 8, M - 1)], axis=1)
            width, wrap = 2 * (2 * half + 1), False

            def layers(i0: int, i1: int) -> search.Layer:
                return search.layer(problem, T[i0 : i1 + 1], grid, lo[i0 : i1 + 1], 2 * half + 1)

        else:
            width, wrap = M, continuous

            def layers(i0: int, i1: int) -> search.Layer:
                return search.layer(problem, T[i0 : i1 + 1], grid, np.zeros(i1 + 1 - i0, dtype=np.int64), M)

    k = search._band(search.Grid(M), dt, float(machine.velocity_limits[0]))
    monkeypatch.setattr(search, "BLOCK_EDGES", 6 * (2 * k + 1) * width * 5)  # 5 stages per block
    import dp_reference

    fast = search.layer_table(layers, n, width, dt, problem, k, wrap)
    monkeypatch.setattr(search, "advance", dp_reference.advance)
    slow = search.layer_table(layers, n, width, dt, problem, k, wrap)
    assert fast is not None and slow is not None
    assert np.isfinite(slow.cost).any() and np.isinf(slow.cost).any()  # reached and unreachable end nodes
    assert np.array_equal(fast.cost, slow.cost)
    assert np.array_equal(fast.back, slow.back)
    assert np.count_nonzero(slow.back) > slow.back.size // 4


@pytest.mark.parametrize("seed", range(3))
def test_time_term_matches_the_dense_ladder_with_the_same_cost(
    cfg: Config, machine: Machine, course, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    start = int(rng.integers(0, course.n_samples - 80))
    T = course_poses(course)[start + np.arange(6) * 12]
    M = 24
    sol, feasible = ClosedFormIK(machine).manifold(T, psi_grid(M))
    node = sel.node_costs(sol, feasible_nodes(sol, feasible, cfg.plan.min_sin_theta6), cost_weights(cfg, machine))
    dt = np.full(5, 0.2)
    v, w = machine.velocity_limits, machine.cost_weights
    dense0 = ref.dense_ladder_dp(sol, node, dt, v, w)
    dense = ref.dense_ladder_dp(sol, node, dt, v, w, time_weight=2.0)
    found = search.full_search(_problem(cfg, machine, 2.0), T, search.Grid(M), dt)
    assert dense is not None and dense0 is not None and found is not None
    assert found.cost == pytest.approx(dense.cost, rel=1e-12)
    # the term adds 2 x (the slowest joint's time at its limit) per step: the cost grows by at most 2 x sum(dt)
    assert dense0.cost < dense.cost <= dense0.cost + 2.0 * dt.sum() + 1e-12


def test_coarse_to_fine_finds_the_full_grid_optimum_on_the_default_course(
    cfg: Config, machine: Machine, course
) -> None:
    M = 360
    problem = _problem(cfg, machine, cfg.plan.time_weight)
    s, speed = course.arc_length, cfg.process.layup_speed_m_s

    def stages_of(grid: search.Grid) -> np.ndarray:
        return dp_stages(course, grid.psi, 3.0, speed, cfg.plan.min_band, even_end=grid.samples != M)

    sizes = search.levels(M, 90)
    assert sizes == [90, 180, 360]
    T = course_poses(course)
    grid, stages, found = search.coarse_to_fine(problem, T, s, speed, sizes, stages_of, 3)
    full = search.full_search(problem, T[stages], grid, np.diff(s[stages]) / speed)
    assert found is not None and full is not None and grid.samples == M
    assert found.cost == pytest.approx(full.cost, rel=1e-12)


def test_levels_double_up_to_the_grid() -> None:
    assert search.levels(720, 90) == [90, 180, 360, 720]
    assert search.levels(100, 90) == [100]
    assert search.levels(10000, 90)[-1] == 10000 and search.levels(10000, 90)[0] >= 90


def test_a_search_beyond_the_budgets_is_refused_before_it_starts(cfg: Config, machine: Machine, course) -> None:
    plan = dataclasses.replace(cfg.plan, psi_samples=10000, search="full", memory_budget_gb=0.05)
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=r"plan\.psi_samples = 10000 .*plan\.memory_budget_gb = 0\.05.*allowed: <= "):
        check_budget(dataclasses.replace(cfg, plan=plan), machine, course)
    assert time.perf_counter() - t0 < 1.0
    check_budget(cfg, machine, course)  # the default fits


def test_estimates_grow_with_the_grid_and_the_window() -> None:
    m1, t1 = search.estimate(1000, 300, 720, 4, "full", 3)
    m2, t2 = search.estimate(1000, 300, 1440, 4, "full", 3)
    m3, t3 = search.estimate(1000, 300, 1440, 4, "coarse_to_fine", 3)
    assert m2 > m1 and t2 > t1 and t3 < t2 and m3 < m2
    assert math.isfinite(m1 + t1)


_PEAK = """
import dataclasses, resource, sys, time
from afpsim.config import Config
from afpsim.errors import ConfigError
from afpsim.planning.planner import plan_course
cfg = Config()
cfg = dataclasses.replace(cfg, plan=dataclasses.replace(cfg.plan, psi_samples=10000, search=sys.argv[1]))
t0 = time.perf_counter()
try:
    plan_course(cfg)
    outcome = "ran"
except ConfigError as exc:
    outcome = "refused " + str(exc)
print(outcome, time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
"""


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["coarse_to_fine", "full"])
def test_psi_samples_10000_runs_within_the_memory_budget_or_is_refused_within_a_second(kind: str) -> None:
    """Issue 10: today's coarse-to-fine search runs (peak RSS well under the 4 GB default budget);
    the full grid would take minutes, so it is refused before any work."""
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-c", _PEAK, kind], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    *outcome, seconds, peak = res.stdout.split()
    budget = Config().plan.memory_budget_gb * 1e9
    assert int(peak) < budget
    if kind == "coarse_to_fine":
        assert outcome == ["ran"]
    else:
        assert outcome[0] == "refused" and "plan.time_budget_s" in " ".join(outcome)
        assert float(seconds) < 1.0


def test_the_old_route_is_one_setting_away(cfg: Config, machine: Machine, course) -> None:
    """plan.search = 'full', time_weight = 0, smoothing_m = 0.02: the in-memory banded DP's route
    and joints of earlier versions, node for node."""
    from afpsim.planning.planner import plan_course, pose_manifold, refine, take_poses

    old = dataclasses.replace(cfg, plan=dataclasses.replace(cfg.plan, search="full", time_weight=0.0, smoothing_m=0.02))
    plan = plan_course(old, machine, course)
    T = course_poses(course)
    sol, feasible = pose_manifold(old, machine, T)
    node = sel.node_costs(sol, feasible, cost_weights(old, machine))
    stages = _stages(course, old, old.plan.psi_samples)
    sub = take_poses(sol, stages)
    dt = np.diff(course.arc_length[stages]) / old.process.layup_speed_m_s
    route = sel.banded_dp(sub, node[:, stages], dt, machine.velocity_limits, machine.cost_weights)
    assert route is not None and plan.route is not None
    assert np.array_equal(plan.route.j, route.j) and np.array_equal(plan.route.slot, route.slot)
    assert plan.route.cost == route.cost
    ik = ClosedFormIK(machine)
    refined = refine(ik, T, course, stages, route, sel.route_joints(sub, route), 0.02, machine, 0.05)
    assert refined is not None
    assert np.max(np.abs(plan.q - refined[0])) <= 1e-12
