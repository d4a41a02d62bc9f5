"""TOPP-RA time parameterization: limits, the lay-up speed cap, a bang-bang special case, and the
numpy solver against toppra (same speeds on random paths in every regime and on the default plan)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from afpsim.errors import InfeasiblePathError
from afpsim.planning import timing
from afpsim.planning.planner import plan_course
from afpsim.planning.timing import SOLVERS, Trajectory, time_parameterize

V = np.full(7, 1.0)
A = np.full(7, 2.0)


def _straight(length: float, n: int = 201, joint: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """A straight joint path: joint ``joint`` moves by ``length`` along s in [0, length]."""
    s = np.linspace(0.0, length, n)
    q = np.zeros((n, 7))
    q[:, joint] = s
    return s, q


def test_rest_to_rest_move_is_bang_bang_when_the_speed_cap_is_loose() -> None:
    # one joint, q = s: fastest rest-to-rest time over L with a, v limits is 2 sqrt(L / a) when v is never reached
    s, q = _straight(0.2)
    traj = time_parameterize(s, q, V, A, path_speed=10.0, limit_fraction=1.0)
    assert traj.duration == pytest.approx(2.0 * np.sqrt(0.2 / 2.0), rel=2e-3)
    assert traj.sd[0] == pytest.approx(0.0, abs=1e-9) and traj.sd[-1] == pytest.approx(0.0, abs=1e-9)


def test_lay_up_speed_caps_the_path_speed() -> None:
    s, q = _straight(2.0)
    traj = time_parameterize(s, q, V * 10, A * 10, path_speed=0.5, limit_fraction=1.0)
    assert traj.sd.max() <= 0.5 + 1e-9
    assert traj.duration == pytest.approx(2.0 / 0.5 + 0.5 / (A[1] * 10), rel=1e-2)


def test_sampled_rates_stay_inside_the_used_share_of_the_limits() -> None:
    s = np.linspace(0.0, 1.0, 301)
    q = np.zeros((s.size, 7))
    q[:, 4] = 0.8 * np.sin(6.0 * s)
    q[:, 2] = 0.3 * s**2
    traj = time_parameterize(s, q, V, A, path_speed=0.5, limit_fraction=0.9)
    t, qs, qd, qdd = traj.sample_uniform(1000.0)
    assert t[-1] == pytest.approx(traj.duration)
    assert np.allclose(qs[0], q[0]) and np.allclose(qs[-1], q[-1], atol=1e-9)
    assert np.abs(qd).max(axis=0).max() <= 0.9 * V[0] * 1.02
    assert np.abs(qdd).max() <= 0.9 * A[0] * 1.10  # spline between gridpoints: a few % over
    # waypoint times: s(t_k) = s_k exactly
    s_at, _, _ = traj.path_state(traj.t_waypoints)
    assert np.allclose(s_at, s, atol=1e-12)


@pytest.mark.parametrize("solver", SOLVERS)
def test_the_trajectory_samples_the_spline_a_fresh_one_builds(solver: str) -> None:
    """The numpy solver hands its path spline's joint columns to the trajectory: every sample is the
    one a trajectory of the same waypoints and speeds gives with its own spline, bit for bit."""
    rng = np.random.default_rng(3)
    s = np.cumsum(rng.uniform(0.001, 0.003, 300))
    q = np.cumsum(rng.normal(scale=2e-3, size=(300, 7)), axis=0)
    traj = time_parameterize(s, q, V, A, path_speed=0.3, solver=solver)  # type: ignore[arg-type]
    fresh = Trajectory(traj.s, traj.q, traj.t_waypoints, traj.sd, traj.duration)
    t = np.linspace(-0.1, traj.duration + 0.1, 4001)
    for a, b in zip(traj.sample(t), fresh.sample(t), strict=True):
        assert np.array_equal(a, b)


def test_arc_lengths_must_increase() -> None:
    s, q = _straight(0.1, n=5)
    with pytest.raises(ValueError, match="increase"):
        time_parameterize(s[::-1], q, V, A, path_speed=0.5)


# --- the numpy solver against toppra (the reference) -------------------------------------------

RTOL = 1e-10
"""Agreement of the two solvers, relative, on sd at every waypoint and on the duration.

Both solve the same LPs exactly (toppra's Seidel LP ends on a vertex, the numpy solver's closed
form is that vertex), so they differ by rounding only: the largest measured on these tests and
benchmarks/bench_timing.py is 1.1e-14 (sd) and 4.4e-16 (duration).
"""
V_CELL = np.array([3.0, 1.5, 1.0, 1.0, 3.0, 3.0, 3.0])
A_CELL = np.array([6.0, 3.0, 3.0, 3.0, 10.0, 10.0, 10.0])


def _smooth_path(seed: int, n: int = 700, length: float = 1.5) -> tuple[np.ndarray, np.ndarray]:
    """Seven joints, each a sum of three sines of s, on unevenly spaced waypoints."""
    rng = np.random.default_rng(seed)
    s = np.concatenate([[0.0], np.cumsum(rng.uniform(0.5, 1.5, n - 1))])
    s *= length / s[-1]
    f = rng.uniform(0.5, 8.0, (3, 7))
    amp = rng.uniform(0.0, 0.5, (3, 7)) / (1.0 + f / 4.0)
    q = np.sum(amp * np.sin(f * s[:, None, None] + rng.uniform(0.0, 6.3, (3, 7))), axis=1)
    return s, q


def _both(monkeypatch: pytest.MonkeyPatch, s, q, v, a, speed):  # type: ignore[no-untyped-def]
    """The toppra and numpy trajectories; the numpy one must not hand the case to toppra."""
    ref = time_parameterize(s, q, v, a, speed, solver="toppra")
    with monkeypatch.context() as m:
        m.setattr(timing, "_speeds_toppra", lambda *args: pytest.fail("the numpy solver deferred to toppra"))
        new = time_parameterize(s, q, v, a, speed, solver="numpy")
    return ref, new


def _assert_same(ref: Trajectory, new: Trajectory) -> None:
    np.testing.assert_allclose(new.sd, ref.sd, rtol=RTOL, atol=0.0)
    np.testing.assert_allclose(new.t_waypoints, ref.t_waypoints, rtol=RTOL, atol=0.0)
    assert new.duration == pytest.approx(ref.duration, rel=RTOL, abs=0.0)


def _binding(s: np.ndarray, q: np.ndarray, traj: Trajectory, v: np.ndarray, speed: float) -> tuple[float, float]:
    """Largest share of the used velocity limits (0.95 v) and of the speed cap over the waypoints."""
    dq = CubicSpline(s, q, bc_type="not-a-knot")(s, 1)
    return float(np.max(np.abs(dq) * traj.sd[:, None] / (0.95 * v))), float(traj.sd.max() / speed)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize(
    ("regime", "v_scale", "a_scale", "speed"),
    [
        ("cell", 1.0, 1.0, 0.5),
        ("velocity", 0.1, 10.0, 5.0),
        ("acceleration", 10.0, 0.05, 5.0),
        ("speed", 10.0, 10.0, 0.2),
    ],
)
def test_numpy_solver_gives_toppras_speeds_on_random_paths(monkeypatch, seed, regime, v_scale, a_scale, speed) -> None:  # type: ignore[no-untyped-def]
    s, q = _smooth_path(seed)
    v, a = V_CELL * v_scale, A_CELL * a_scale
    ref, new = _both(monkeypatch, s, q, v, a, speed)
    _assert_same(ref, new)
    velocity_share, speed_share = _binding(s, q, ref, v, speed)
    if regime == "velocity":  # a joint's velocity limit binds, the speed cap does not
        assert velocity_share == pytest.approx(1.0, abs=1e-6) and speed_share < 0.9
    elif regime == "acceleration":  # neither velocity limit nor speed cap is reached
        assert velocity_share < 0.9 and speed_share < 0.9
    elif regime == "speed":  # the lay-up speed caps it, no joint at its velocity limit
        assert speed_share == pytest.approx(1.0, abs=1e-6) and velocity_share < 0.9


def test_numpy_solver_gives_toppras_speeds_on_the_default_course_plan(monkeypatch, cfg, machine) -> None:  # type: ignore[no-untyped-def]
    plan = plan_course(cfg, machine)
    s, q = plan.course.arc_length, plan.q
    ref, new = _both(
        monkeypatch, s, q, machine.velocity_limits, machine.acceleration_limits, cfg.process.layup_speed_m_s
    )
    _assert_same(ref, new)
    assert plan.trajectory.duration == pytest.approx(ref.duration, rel=RTOL)


def test_a_path_below_toppras_resolution_is_infeasible_with_both_solvers() -> None:
    # a 1e-10 rad/s^2 limit on a curving joint: speeds ~1e-7 m/s, below toppra's LP tolerances, where
    # toppra fails; the numpy solver hands such paths to toppra, so both raise the same error
    s = np.linspace(0.0, 0.2, 41)
    q = np.zeros((41, 7))
    q[:, 3] = 0.1 * np.sin(40.0 * s)
    for solver in SOLVERS:
        with pytest.raises(InfeasiblePathError, match="no velocity profile"):
            time_parameterize(s, q, V, np.full(7, 1e-10), path_speed=0.5, solver=solver)


def test_a_path_at_rest_by_its_limits_gets_toppras_answer() -> None:
    # a zero acceleration limit on the moving joint: no speed is feasible inside the path (x = 0, below
    # toppra's resolution), the numpy solver hands it to toppra, which returns speed 0 and a huge duration
    s, q = _straight(0.2)
    a = A.copy()
    a[1] = 0.0
    ref, new = (time_parameterize(s, q, V, a, path_speed=0.5, solver=solver) for solver in ("toppra", "numpy"))
    np.testing.assert_array_equal(new.sd, ref.sd)
    assert new.duration == ref.duration > 1e10


def test_an_unknown_solver_is_refused() -> None:
    s, q = _straight(0.1, n=5)
    with pytest.raises(ValueError, match="toppra"):
        time_parameterize(s, q, V, A, path_speed=0.5, solver="seidel")  # type: ignore[arg-type]


def test_numpy_solver_reads_toppras_spline_derivatives_and_velocity_cap_bit_for_bit() -> None:
    import toppra
    from toppra._CythonUtils import _create_velocity_constraint

    s, q = _smooth_path(5, n=300)
    path_q = np.column_stack([q, s])
    dq, ddq = timing._path_derivatives(s, path_q)
    path = toppra.SplineInterpolator(s, path_q)
    np.testing.assert_array_equal(dq, path(s, 1))
    np.testing.assert_array_equal(ddq, path(s, 2))
    vlim = np.append(0.95 * V_CELL, 0.5)
    _, _, c = _create_velocity_constraint(dq, np.column_stack([-vlim, vlim]))
    np.testing.assert_array_equal(timing._velocity_cap(dq.T, vlim), -c[:, 0])  # toppra rounds it to float32


def test_controllable_sets_are_each_stages_lp_optimum() -> None:
    # every K_i against HiGHS on toppra's stage LP: max x s.t. |q'(s_i) u + q''(s_i) x| <= a,
    # |(q'(s_i+1) + 2 ds q''(s_i+1)) u + q''(s_i+1) x| <= a, 0 <= x + 2 ds u <= K_i+1, 0 <= x <= x_cap
    from scipy.optimize import linprog

    s, q = _smooth_path(7, n=60, length=0.6)
    path_q = np.column_stack([q, s])
    vlim, alim = np.append(0.95 * V_CELL, 0.5), np.append(0.95 * A_CELL * 0.1, timing.S_ACCELERATION_LIMIT)
    dq, ddq = timing._path_derivatives(s, path_q)
    delta = np.diff(s)
    x_cap = timing._velocity_cap(dq.T[:, :-1], vlim)
    stage_rows = timing._stage_rows(delta, dq.T, ddq.T, alim)
    k_up = timing._controllable_sets(*timing._stage_bounds(delta, *stage_rows, x_cap))
    assert np.sum(k_up[:-1] < x_cap) > 10  # acceleration binds on many stages
    for i in range(delta.size):
        a = np.concatenate([dq[i], dq[i + 1] + 2.0 * delta[i] * ddq[i + 1]])
        b = np.concatenate([ddq[i], ddq[i + 1]])
        rows = np.vstack([np.column_stack([a, b]), -np.column_stack([a, b]), [[2.0 * delta[i], 1.0]]])
        limits = np.concatenate([alim, alim, alim, alim, [k_up[i + 1]]])
        lp = linprog(
            [0.0, -1.0],
            A_ub=np.vstack([rows, [[-2.0 * delta[i], -1.0]]]),
            b_ub=np.append(limits, 0.0),
            bounds=[(None, None), (0.0, x_cap[i])],
            method="highs",
        )
        assert lp.status == 0
        assert k_up[i] == pytest.approx(lp.x[1], rel=1e-9)
