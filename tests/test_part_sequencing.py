"""Transits (synchronised time-optimal moves, clearance) and the chain DP of the sequencer."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from afpsim.machine import Machine
from afpsim.mandrel import SDuct
from afpsim.planning.sequencing import _chain_dp, _Pricer, chains, sequence_ply
from afpsim.planning.transit import PartEnvelope, TransitLimits, move_time, plan_transit, sample_move
from afpsim.sim.simulate import SurfaceLocator


def _limits(machine: Machine) -> TransitLimits:
    return TransitLimits(machine.velocity_limits, machine.acceleration_limits, 0.03, 0.5, 0.3, 0.01, True)


def test_synchronised_move_is_the_slowest_joints_time_optimal_move(machine: Machine) -> None:
    v, a = machine.velocity_limits, machine.acceleration_limits
    q0 = np.zeros(7)
    q1 = np.array([0.4, 1.2, 0.01, -0.3, 0.2, 0.1, -0.5])
    # time-optimal single-joint trapezoid / triangle
    d = np.abs(q1 - q0)
    single = np.where(d >= v * v / a, d / v + v / a, 2.0 * np.sqrt(d / a))
    T = float(move_time(q0, q1, v, a))
    assert math.isclose(T, float(single.max()), rel_tol=1e-12)
    t = np.linspace(0.0, T, 20001)
    q = sample_move(q0, q1, v, a, t)
    qd = np.diff(q, axis=0) / np.diff(t)[:, None]
    qdd = np.diff(qd, axis=0) / np.diff(t)[1:, None]
    assert np.allclose(q[0], q0) and np.allclose(q[-1], q1)
    assert np.all(np.abs(qd) <= v * (1 + 1e-6)) and np.all(np.abs(qdd) <= a * (1 + 1e-3))
    # synchronised: every joint is the same fraction of the way at every instant
    frac = (q - q0) / (q1 - q0)
    assert np.allclose(frac, frac[:, :1], atol=1e-12)


def test_part_distance_agrees_with_the_surface_projection(duct: SDuct) -> None:
    rng = np.random.default_rng(3)
    s = rng.uniform(0.1, duct.length_m - 0.1, 300)
    phi = rng.uniform(-math.pi, math.pi, 300)
    off = rng.uniform(-0.05, 0.15, 300)
    p = duct.point(s, phi) + off[:, None] * duct.normal(s, phi)
    got = PartEnvelope.of(duct).distance(p)
    want = SurfaceLocator(duct).signed_distance(p)
    assert np.max(np.abs(got - want)) < 1.5e-3  # the section circles, 400 of them: ample for a 10 mm clearance


def test_a_transit_that_would_hit_the_part_goes_by_the_safe_retract(machine: Machine, duct: SDuct) -> None:
    from afpsim.kinematics import T_mandrel_tcp

    env = PartEnvelope.of(duct)
    # two lay-up poses on opposite sides of the part: the straight joint move cuts through it
    q_from = np.array([-1.902, 0.602, -0.698, 0.361, -0.197, 0.99, 1.115])
    q_to = np.array([-3.581, 0.602, 0.459, 0.109, 0.857, -0.469, -2.729])
    for q in (q_from, q_to):
        assert abs(env.distance(T_mandrel_tcp(machine, q[None])[:, :3, 3])[0]) < 0.02  # on the part
    tr = plan_transit(machine.with_continuous_mandrel(), env, q_from, q_to, _limits(machine))
    assert tr.safe and tr.margin_m >= 0.0 and tr.body_clearances_m["roller"] >= 0.01
    assert len(tr.waypoints) == 4 and tr.duration > 2 * 0.5 + 0.3


@dataclass(frozen=True, eq=False)
class _FakeOption:
    """Just what the pricer reads of an option."""

    q_start: np.ndarray
    q_end: np.ndarray
    layup_time_s: float
    reverse: bool = False
    offset_rad: float = 0.0
    segments: tuple[()] = ()


def test_chain_dp_is_optimal_against_brute_force(machine: Machine, duct: SDuct) -> None:
    rng = np.random.default_rng(7)
    lim = _limits(machine)
    opts = [
        [_FakeOption(rng.uniform(-0.3, 0.3, 7), rng.uniform(-0.3, 0.3, 7), float(rng.uniform(2, 4))) for _ in range(3)]
        for _ in range(4)
    ]
    pricer = _Pricer(machine, PartEnvelope.of(duct), lim)
    for order in chains(4)[:3]:
        total, picks = _chain_dp(pricer, order, opts, None)  # type: ignore[arg-type]
        best = math.inf
        for combo in itertools.product(range(3), repeat=4):
            chosen = [opts[c][k] for c, k in zip(order, combo, strict=True)]
            cost = sum(o.layup_time_s for o in chosen)
            cost += sum(float(pricer.matrix([a], [b])[0, 0]) for a, b in zip(chosen[:-1], chosen[1:], strict=True))
            best = min(best, cost)
        assert math.isclose(total, best, rel_tol=1e-12)
        assert all(any(p is o for o in opts[c]) for p, c in zip(picks, order, strict=True))


def test_the_sequencer_is_never_slower_than_the_naive_order(machine: Machine, duct: SDuct) -> None:
    rng = np.random.default_rng(11)
    env, lim = PartEnvelope.of(duct), _limits(machine)
    base = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0])
    opts = []
    for c in range(5):
        fwd = _FakeOption(base + [0.3 * c, -0.5, 0, 0, 0, 0, 0], base + [0.3 * c, 0.5, 0, 0, 0, 0, 0], 3.0)
        rev = _FakeOption(fwd.q_end, fwd.q_start, 3.0, reverse=True)
        opts.append([fwd, rev] + [_FakeOption(fwd.q_start + rng.normal(0, 0.01, 7), fwd.q_end, 3.1)])
    seq = sequence_ply(machine, env, lim, 0, opts)  # type: ignore[arg-type]
    naive = sequence_ply(machine, env, lim, 0, opts, method="naive")  # type: ignore[arg-type]
    assert seq.total_time_s <= naive.total_time_s
    # boustrophedon: laying every other course backwards removes the long return moves
    assert seq.transit_time_s < 0.9 * naive.transit_time_s
    assert len({p.reverse for p in seq.picks}) == 2
