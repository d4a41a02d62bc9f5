"""TOPP-RA time parameterization: limits, the lay-up speed cap, and a bang-bang special case."""

from __future__ import annotations

import numpy as np
import pytest

from afpsim.planning.timing import time_parameterize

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


def test_arc_lengths_must_increase() -> None:
    s, q = _straight(0.1, n=5)
    with pytest.raises(ValueError, match="increase"):
        time_parameterize(s[::-1], q, V, A, path_speed=0.5)
