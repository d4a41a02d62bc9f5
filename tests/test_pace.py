"""The acceleration-aware refinement of psi(s) (afpsim.planning.pace): exact, inside the limits, faster."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from afpsim import kinematics as kin
from afpsim.app.bench.suite import suite
from afpsim.config import Config
from afpsim.machine import Machine, machine_for
from afpsim.planning.clearance import ClearancePlan
from afpsim.planning.manifold import ClosedFormIK
from afpsim.planning.pace import Pace, faster_route, pace_refine
from afpsim.planning.planner import Plan, course_poses, parameterize, plan_course
from afpsim.planning.refine import BranchPath, sample_branch

COURSE = "k2.5 -30 phi+0"
"""A bench course whose DP route the acceleration limits slow most (+2.4 % over the ladder's before)."""


def _off(cfg: Config) -> Config:
    return dataclasses.replace(cfg, plan=dataclasses.replace(cfg.plan, pace_iterations=0))


@pytest.fixture(scope="module")
def bench_cfg(cfg: Config) -> Config:
    return next(c for c in suite(cfg) if c.name == COURSE).config(cfg)


@pytest.fixture(scope="module")
def bench_machine(bench_cfg: Config) -> Machine:
    return machine_for(bench_cfg)


@pytest.fixture(scope="module")
def route_plan(bench_cfg: Config, bench_machine: Machine) -> Plan:
    """The plan without the refinement: the smoothed DP route."""
    return plan_course(_off(bench_cfg), bench_machine)


def _pace(cfg: Config, machine: Machine) -> Pace:
    f = cfg.plan.limit_fraction
    return Pace(cfg.process.layup_speed_m_s, f * machine.velocity_limits, f * machine.acceleration_limits)


@pytest.mark.parametrize("branch", [0, 1])
def test_branch_path_is_the_closed_form_and_its_derivative(
    route_plan: Plan, bench_machine: Machine, branch: int
) -> None:
    ik = ClosedFormIK(bench_machine)
    T = course_poses(route_plan.course)
    rng = np.random.default_rng(1)
    psi = route_plan.q[:, 0] + rng.uniform(-0.3, 0.3, len(T))
    br = np.full(len(T), branch)
    path = BranchPath.of(ik, bench_machine, T, br, route_plan.q[:, 6])
    q, dq = path.joints_and_slope(psi)
    np.testing.assert_allclose(q, ik.solve_slot(T, psi, br, route_plan.q[:, 6]), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(path.joints(psi), q)
    eps = 1e-7
    fd = (path.joints(psi + eps) - path.joints(psi - eps)) / (2 * eps)
    fd[:, 4:] = np.where(np.abs(fd[:, 4:]) > 1e5, dq[:, 4:], fd[:, 4:])  # a wrist angle crossing +-pi
    np.testing.assert_allclose(dq, fd, rtol=0, atol=1e-5)


def test_time_estimate_gradient_matches_finite_differences(
    route_plan: Plan, bench_cfg: Config, bench_machine: Machine
) -> None:
    pace = _pace(bench_cfg, bench_machine)
    s, q = route_plan.course.arc_length[::8], route_plan.q[::8].copy()
    q[:, 0] += 0.05 * np.sin(np.arange(len(s)) / 3.0)  # wiggles bring curvature terms into play
    J, g = pace.estimate(s, q)
    rng = np.random.default_rng(2)
    for _ in range(5):
        i, j = int(rng.integers(len(s))), int(rng.integers(7))
        h = 1e-7
        qp, qm = q.copy(), q.copy()
        qp[i, j] += h
        qm[i, j] -= h
        fd = (pace.estimate(s, qp)[0] - pace.estimate(s, qm)[0]) / (2 * h)
        assert fd == pytest.approx(g[i, j], rel=1e-4, abs=1e-6)
    assert J > 0.0


def _vectorised_objective(
    part: BranchPath,
    pace: Pace,
    s: np.ndarray,
    psi0: np.ndarray,
    B: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    theta: float,
    floor: float,
):
    """The reference of pace_objective: the time estimate (Pace.at) of the closed-form joints
    (BranchPath.joints_and_slope) plus the limit and singularity penalties, and the chain rule, in numpy."""
    from afpsim.planning.pace import PENALTY

    estimate = pace.at(s)

    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        qq, dq = part.joints_and_slope(psi0 + B @ x)
        J, gq = estimate(qq)
        sn = np.sin(qq[:, 5] + theta)
        over = np.maximum(qq - hi, 0.0) - np.maximum(lo - qq, 0.0)
        under = np.maximum(floor - np.abs(sn), 0.0)
        J += PENALTY * float(np.vdot(over, over) + under @ under)
        gq += (2.0 * PENALTY) * over
        gq[:, 5] -= (2.0 * PENALTY) * under * np.sign(sn) * np.cos(qq[:, 5] + theta)
        return J, B.T @ np.einsum("ij,ij->i", gq, dq)

    return fun


@pytest.mark.parametrize("branch", [0, 1])
@pytest.mark.parametrize("push", [0.0, 0.6])
def test_the_compiled_objective_is_the_vectorised_one(
    route_plan: Plan, bench_cfg: Config, bench_machine: Machine, branch: int, push: float
) -> None:
    """pace_kernel.objective against the vectorised objective on every 8th sample of a course, both wrist
    branches, at the route (``push`` 0) and far enough off it (0.6 rad knots) that the joint-limit and
    singularity penalties bite: the value and gradient to rounding. Wrist offsets exercise the wraps."""
    import afpsim.planning.pace as pace_mod

    machine = bench_machine
    ik = ClosedFormIK(machine)
    sub = np.unique(np.append(np.arange(0, route_plan.course.n_samples, 8), route_plan.course.n_samples - 1))
    T = course_poses(route_plan.course)[sub]
    path = BranchPath.of(ik, machine, T, np.full(len(sub), branch), route_plan.q[sub, 6])
    path = dataclasses.replace(path, offset=np.array([0.0, 0.3, -0.2]))
    s = route_plan.course.arc_length[sub]
    basis = pace_mod._change_basis(route_plan.course.arc_length, bench_cfg.plan.pace_knot_m)
    B = np.ascontiguousarray(basis(s))
    lo, hi = machine.lower.copy(), machine.upper.copy()
    lo[4:6], hi[4:6] = -1.0, 1.0  # tight wrist limits: the penalties are not all zero
    pace = _pace(bench_cfg, machine)
    args = (path, pace, s, route_plan.q[sub, 0], B, lo, hi, machine.joints[5].theta, 0.3)
    fast, slow = pace_mod.pace_objective(*args), _vectorised_objective(*args)
    rng = np.random.default_rng(branch)
    for _ in range(4):
        x = push * rng.uniform(-1.0, 1.0, B.shape[1])
        (J, g), (J0, g0) = fast(x), slow(x)
        assert J == pytest.approx(J0, rel=1e-12)
        np.testing.assert_allclose(g, g0, rtol=1e-9, atol=1e-9 * np.abs(g0).max())
        assert J > 0.0 and np.abs(g0).max() > 0.0
    free = _vectorised_objective(
        path, pace, s, route_plan.q[sub, 0], B, np.full(7, -np.inf), np.full(7, np.inf), 0.0, 0.0
    )
    assert fast(x)[0] > free(x)[0] + 1.0 or push == 0.0  # with the push the penalties bite


def test_refined_path_is_exact_inside_the_limits_and_faster(
    route_plan: Plan, bench_cfg: Config, bench_machine: Machine
) -> None:
    ik = ClosedFormIK(bench_machine)
    T = course_poses(route_plan.course)
    s = route_plan.course.arc_length
    branch = sample_branch(route_plan.route, route_plan.route_index, len(T))
    pace = _pace(bench_cfg, bench_machine)
    path = BranchPath.of(ik, bench_machine, T, branch, route_plan.q[:, 6])
    q = pace_refine(path, s, route_plan.q, bench_machine, pace, bench_cfg.plan.min_sin_theta6)
    assert q is not None
    dp, da = kin.pose_error(kin.T_mandrel_tcp(bench_machine, q), T)
    assert dp.max() <= 1e-9 and da.max() <= 1e-9
    assert np.all(q >= bench_machine.lower) and np.all(q <= bench_machine.upper)
    assert np.abs(np.sin(bench_machine.theta6(q))).min() >= bench_cfg.plan.min_sin_theta6
    np.testing.assert_array_equal(q[[0, -1]], route_plan.q[[0, -1]])  # the route's end nodes are kept
    assert np.abs(q[:, 0] - route_plan.q[:, 0]).max() > 0.01  # it does move the mandrel
    assert pace.estimate(s, q)[0] < pace.estimate(s, route_plan.q)[0]
    # the exact, shared time parameterization agrees: at least 2 % shorter on this course
    before = route_plan.trajectory.duration
    after = parameterize(bench_cfg, bench_machine, route_plan.course, q).duration
    assert after <= 0.98 * before


def test_planner_lays_the_course_faster_with_the_refinement(
    route_plan: Plan, bench_cfg: Config, bench_machine: Machine
) -> None:
    paced = plan_course(bench_cfg, bench_machine)
    assert paced.metrics.timings["pace_s"] > 0.0
    assert paced.trajectory.duration <= 0.98 * route_plan.trajectory.duration
    assert paced.clearance is not None and not paced.clearance.report()["below_minimum"]
    dp, da = kin.pose_error(kin.T_mandrel_tcp(bench_machine, paced.q), course_poses(paced.course))
    assert dp.max() <= 1e-9 and da.max() <= 1e-9


def test_refinement_off_leaves_the_smoothed_route(route_plan: Plan) -> None:
    assert "pace_s" not in route_plan.metrics.timings


def test_free_end_slopes_shorten_the_ramps_and_keep_the_end_nodes(cfg: Config, monkeypatch: pytest.MonkeyPatch) -> None:
    """On a course whose ramps from and to rest bind (mink turns the mandrel slowly near its ends and
    lays it 0.2 % faster than a refinement that keeps the route's end slopes), freeing the end slopes
    changes the mandrel's slope at the ends, keeps the end nodes and shortens the lay-up."""
    import afpsim.planning.pace as pace_module

    ends_cfg = next(c for c in suite(cfg) if c.name == "k2.5 +0 phi+0").config(cfg)
    machine = machine_for(ends_cfg)
    free = plan_course(ends_cfg, machine)
    monkeypatch.setattr(pace_module, "END_ITERATIONS", 0)
    held = plan_course(ends_cfg, machine)
    np.testing.assert_array_equal(free.q[[0, -1]], held.q[[0, -1]])
    s = free.course.arc_length
    slope = [np.diff(p.q[[0, 1, -2, -1], 0])[[0, 2]] / np.diff(s[[0, 1, -2, -1]])[[0, 2]] for p in (free, held)]
    assert np.abs(slope[0] - slope[1]).max() > 0.05  # [rad/m]
    assert free.trajectory.duration <= 0.999 * held.trajectory.duration  # 2.348 vs 2.353 s


def test_change_basis_keeps_the_end_values_and_frees_only_the_end_slopes() -> None:
    from afpsim.planning.pace import _change_basis

    s = np.linspace(0.3, 1.1, 401)
    basis = _change_basis(s, 0.08)
    K = basis.c.shape[2]
    knots = np.linspace(s[0], s[-1], K)
    values, slopes = basis(knots), basis(knots[[0, -1]], 1)
    expected = np.zeros((K, K))
    expected[1 : K - 1, : K - 2] = np.eye(K - 2)  # knot columns: 1 at their knot; slope columns: 0 at every knot
    np.testing.assert_allclose(values, expected, atol=1e-12)
    np.testing.assert_allclose(slopes[:, : K - 2], 0.0, atol=1e-9)  # knot columns level at both ends
    assert slopes[0, K - 2] != 0.0 and slopes[1, K - 2] == pytest.approx(0.0, abs=1e-9)
    assert slopes[1, K - 1] != 0.0 and slopes[0, K - 1] == pytest.approx(0.0, abs=1e-9)
    assert np.abs(basis(s)[:, K - 2 :]).max(axis=0) == pytest.approx([1.0, 1.0])


def test_the_planner_keeps_a_paced_path_only_where_the_time_parameterization_confirms_it(cfg: Config) -> None:
    """On the quick suite's short k2.5 +30 course the estimate prefers a reshaped psi(s) that TOPP lays 0.2 %
    slower; the plan keeps the refined route there, and on every quick course it is no slower than with the
    refinement off (and faster on the hoop, where the refinement helps)."""
    from afpsim.planning import planner

    for case in suite(cfg, quick=True):
        on_cfg = case.config(cfg)
        machine = machine_for(on_cfg)
        on, off = plan_course(on_cfg, machine, analysis=False), plan_course(_off(on_cfg), machine, analysis=False)
        assert on.trajectory.duration <= off.trajectory.duration
        assert on.metrics.timings["timing_s"] > 0.0
        if case.name == "k2.5 +30 phi-90":
            # the refinement alone would have made it slower
            T = course_poses(off.course)
            path = BranchPath.of(
                ClosedFormIK(machine), machine, T, sample_branch(off.route, off.route_index, len(T)), off.q[:, 6]
            )
            guard = ClearancePlan(on_cfg, machine, off.course, T, planner.psi_grid(on_cfg.plan.psi_samples))
            refined = (off.q, np.abs(np.sin(machine.theta6(off.q))))
            paced = faster_route(on_cfg, machine, off.course, path, refined, guard)
            assert paced is not refined
            slower = planner.parameterize(on_cfg, machine, off.course, paced[0]).duration
            assert slower > 1.001 * off.trajectory.duration
            np.testing.assert_array_equal(on.q, off.q)
        if "hoop" in case.name:
            assert on.trajectory.duration < 0.95 * off.trajectory.duration
