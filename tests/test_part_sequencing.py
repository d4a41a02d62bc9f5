"""Transits (synchronised time-optimal moves, clearance) and the chain DP of the sequencer."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import pytest

from afpsim.app.executors import executor
from afpsim.app.part_plan import CourseJob, first_courses, part_machine, plan_jobs, transit_limits
from afpsim.config import Config, CourseConfig, PartConfig
from afpsim.layup import build_plies
from afpsim.machine import Machine
from afpsim.mandrel import SDuct
from afpsim.planning.sequencing import _best_chain, _chain_dp, _Pricer, chains, sequence_ply
from afpsim.planning.transit import (
    MoveClearance,
    PartEnvelope,
    TransitLimits,
    move_clearance,
    move_time,
    plan_transit,
    sample_move,
)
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


def test_all_starts_at_once_give_the_best_chain_dp(machine: Machine, duct: SDuct) -> None:
    rng = np.random.default_rng(5)
    lim = _limits(machine)
    # unequal option lists (a course some offsets cannot lay), an entry from a previous ply
    opts = [
        [_FakeOption(rng.uniform(-0.4, 0.4, 7), rng.uniform(-0.4, 0.4, 7), float(rng.uniform(2, 4))) for _ in range(k)]
        for k in (3, 1, 4, 2, 3)
    ]
    before = _FakeOption(np.zeros(7), rng.uniform(-0.4, 0.4, 7), 3.0)
    for entry in (None, before):
        pricer = _Pricer(machine, PartEnvelope.of(duct), lim)
        want = min((_chain_dp(pricer, order, opts, entry) for order in chains(5)), key=lambda r: r[0])  # type: ignore[arg-type]
        got = _best_chain(pricer, opts, entry)  # type: ignore[arg-type]
        assert got[0] == want[0]
        assert all(p is q for p, q in zip(got[1], want[1], strict=True))


SMALL = Config(
    course=CourseConfig(s0_m=0.5, trim_start_m=0.5, trim_end_m=0.6),
    part=PartConfig(plies_deg=(0.0,), self_motion_offsets_deg=(0.0,)),
)


@pytest.mark.slow
def test_every_transit_the_sequencer_chooses_is_checked_with_every_body() -> None:
    """The roller screen and the lazy grades only rank candidates: what is chosen is the all-body optimum."""
    plies = [first_courses(p, 4) for p in build_plies(SMALL)]
    with executor("serial") as run:
        results = run(CourseJob(SMALL), plan_jobs(SMALL, plies), None)
    options = [[o for r in results if r.course == c for o in r.options] for c in range(4)]
    machine = part_machine(SMALL)
    env, lim = PartEnvelope.of(SDuct.from_config(SMALL.mandrel), machine=machine), transit_limits(SMALL, machine)
    seq = sequence_ply(machine, env, lim, 0, options)
    bodies = {"roller", "nose", "head_body", "wrist3_housing", "wrist2_housing", "wrist1_housing", "ram_housing"}
    for tr in seq.transits_all:
        assert set(tr.body_clearances_m) == bodies and tr.margin_m >= 0.0
        legs = [
            move_clearance(machine, env, p, n, lim.v_max, lim.a_max, lim.clearance_m)
            for p, n in zip(tr.waypoints[:-1], tr.waypoints[1:], strict=True)
        ]
        again = MoveClearance.worst(legs)
        assert again.clear and again.margin_m == tr.margin_m
        assert [tr.body_clearances_m[b] for b in again.bodies] == list(again.clearance_m)
        assert tr.duration == plan_transit(machine, env, tr.q_from, tr.q_to, lim).duration
    # against every candidate transit planned with the all-body check: the same optimum
    exact = _Pricer(machine, env, lim)
    for c in range(4):
        for d in (1, -1):
            for a in options[c]:
                exact.seams(a)
                for b in options[(c + d) % 4]:
                    exact.transit(a, b)
    total, picks = _best_chain(exact, options, None)
    assert math.isclose(seq.total_time_s, total, rel_tol=1e-12)
    assert all(p is q for p, q in zip(seq.picks, picks, strict=True))
    assert any(t.safe for t in exact.checked.values())  # the screen had safe retracts to rank
