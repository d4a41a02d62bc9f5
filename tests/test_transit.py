"""The transit clearance: every body of the head and arm (afpsim.proxies), not the roller alone."""

from __future__ import annotations

import numpy as np

from afpsim.machine import Machine
from afpsim.mandrel import SDuct
from afpsim.planning.transit import (
    CHECK_SAMPLES,
    MoveClearance,
    PartEnvelope,
    TransitLimits,
    _ends,
    _heights,
    move_clearance,
    move_time,
    plan_transit,
    pose_clearance,
    roller_blocked,
    roller_centres,
    roller_reach,
    sample_move,
    standoff_pose,
    transit_bound,
)

Q_ON = np.array([-1.902, 0.602, -0.698, 0.361, -0.197, 0.99, 1.115])
"""A lay-up pose on the default part."""


def _limits(machine: Machine) -> TransitLimits:
    # stand-off 0: the transit's joint move runs between the given poses themselves
    return TransitLimits(machine.velocity_limits, machine.acceleration_limits, 0.0, 0.5, 0.3, 0.01, True)


def _roller_only(machine: Machine, env: PartEnvelope, q_from: np.ndarray, q_to: np.ndarray) -> float:
    """The old check: the least roller-sphere gap over the move [m]."""
    v, a = machine.velocity_limits, machine.acceleration_limits
    q = sample_move(q_from, q_to, v, a, np.linspace(0.0, float(move_time(q_from, q_to, v, a)), CHECK_SAMPLES))
    return float(np.min(env.distance(roller_centres(machine, q)))) - roller_reach(machine)


def test_the_transit_reports_the_head_body_when_it_is_the_nearest(machine: Machine, duct: SDuct) -> None:
    m = machine.with_continuous_mandrel()
    env = PartEnvelope.of(duct, machine=m)
    # the wrist swung off a lay-up pose: the roller points away from the part and the head body's lower face
    # leans towards it; the mandrel turns under it
    q_ret = np.array([-1.902, 0.69, -0.76, 0.328, -0.178, 1.711, 0.546])
    assert np.linalg.norm(q_ret - standoff_pose(m, Q_ON, 0.03)) < 1.0
    q_to = q_ret + np.array([-0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    tr = plan_transit(m, env, q_ret, q_to, _limits(m))
    assert not tr.safe and tr.margin_m >= 0.0
    assert tr.clearance_body == "head_body"
    c = tr.body_clearances_m
    assert tr.clearance_m == c["head_body"] == min(c.values()) < c["roller"]
    assert set(c) == {
        "roller",
        "nose",
        "head_body",
        "wrist3_housing",
        "wrist2_housing",
        "wrist1_housing",
        "ram_housing",
    }
    # the move's figures are the per-sample ones, vectorised over the samples
    v, a = m.velocity_limits, m.acceleration_limits
    q = sample_move(q_ret, q_to, v, a, np.linspace(0.0, float(move_time(q_ret, q_to, v, a)), CHECK_SAMPLES))
    per = pose_clearance(m, env, q, 0.01)
    assert per.clearance_m.shape == (7, CHECK_SAMPLES)
    assert np.allclose(per.clearance_m.min(axis=1), move_clearance(m, env, q_ret, q_to, v, a, 0.01).clearance_m)


def test_a_nose_swing_the_roller_check_passes_goes_by_the_safe_retract(machine: Machine, duct: SDuct) -> None:
    m = machine.with_continuous_mandrel()
    env = PartEnvelope.of(duct, machine=m)
    # two poses above the part, every body clear at both; the wrist swing between them drags the nose through it
    q_a = np.array([-1.902, 0.537, -0.731, 0.377, -0.096, 1.423, 0.417])
    q_b = np.array([-1.902, 0.511, -0.627, 0.366, 0.448, 1.577, 1.585])
    for q in (q_a, q_b):
        c = pose_clearance(m, env, q[None], 0.01)
        assert np.all(c.clearance_m[:, 0] >= c.minimum_m)
    assert _roller_only(m, env, q_a, q_b) >= 0.01 + 0.02  # the roller-only check let this move go direct
    v, a = m.velocity_limits, m.acceleration_limits
    direct = move_clearance(m, env, q_a, q_b, v, a, 0.01)
    assert not direct.clear and direct.critical == "nose"
    tr = plan_transit(m, env, q_a, q_b, _limits(m))
    assert tr.safe and len(tr.waypoints) == 4
    assert tr.margin_m >= 0.0  # every body above its own minimum on every leg of the detour
    assert tr.body_clearances_m["nose"] >= m.head.nose_min_clearance
    assert tr.body_clearances_m["roller"] >= 0.01


def test_the_roller_screen_keeps_the_all_body_choice_and_bounds_the_transit(machine: Machine, duct: SDuct) -> None:
    """Screened by the roller first, the safe retract takes the height the all-body check alone would take."""
    m = machine.with_continuous_mandrel()
    env = PartEnvelope.of(duct, machine=m)
    lim = TransitLimits(m.velocity_limits, m.acceleration_limits, 0.03, 0.5, 0.3, 0.01, True)
    v, a = lim.v_max, lim.a_max
    q_opposite = np.array([-3.581, 0.602, 0.459, 0.109, 0.857, -0.469, -2.729])  # the part between it and Q_ON
    q_a = np.array([-1.902, 0.537, -0.731, 0.377, -0.096, 1.423, 0.417])
    q_b = np.array([-1.902, 0.511, -0.627, 0.366, 0.448, 1.577, 1.585])
    pairs = [(Q_ON, q_opposite), (q_opposite, Q_ON), (q_a, q_b)]
    safe = 0
    for q_from, q_to in pairs:
        tr = plan_transit(m, env, q_from, q_to, lim)
        assert transit_bound(m, env, q_from, q_to, lim) <= tr.duration
        e = _ends(m, q_from, q_to, lim)
        direct = move_clearance(m, env, e.q_ret, e.q_app, v, a, 0.01)
        assert tr.safe == (not direct.clear)
        if roller_blocked(m, env, e.q_ret, e.q_app, v, a, 0.01):
            assert not direct.clear  # the screen refuses only what the all-body check refuses
        if not tr.safe:
            continue
        safe += 1
        # brute force: every height, every body, the first one clear on all legs
        for corners in _heights(m, env, e, 0.01):
            legs = zip(corners[:-1], corners[1:], strict=True)
            if MoveClearance.worst([move_clearance(m, env, p, n, v, a, 0.01) for p, n in legs]).clear:
                break
        else:
            raise AssertionError("no clear height")
        assert np.array_equal(np.array(corners), tr.waypoints)
    assert safe >= 2
