"""The closed-form self-motion curves are 2 pi periodic in psi (the paper's conclusion).

Periodic across wrist3's +-2 pi slots: over one turn of the mandrel every
gantry joint, wrist1 and wrist2 come back to their values, and the
continuous wrist3 curve of slot (b, k) comes back on slot (b, k + W_b), W_b
the integer winding number of wrist3 (+-1 for Table 1's cell: the ram is
normal to the mandrel axis).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from afpsim import kinematics as kin
from afpsim.config import Config
from afpsim.machine import Machine
from afpsim.paths import course_for
from afpsim.planning.manifold import WRAPS, ClosedFormIK
from afpsim.planning.planner import course_poses, pose_manifold
from afpsim.planning.topology import lifted_curves

TWO_PI = 2.0 * math.pi


def _poses(cfg: Config, machine: Machine) -> np.ndarray:
    course = course_poses(course_for(cfg))
    rng = np.random.default_rng(41)
    random = kin.T_mandrel_tcp(machine, rng.uniform(machine.lower, machine.upper, (60, 7)))
    return np.concatenate([course[::50], random])


def test_every_slot_repeats_after_one_turn(cfg: Config, machine: Machine) -> None:
    T = _poses(cfg, machine)
    ik = ClosedFormIK(machine)
    psi = np.linspace(-math.pi, math.pi, 181)
    a, b = ik.solve(T, psi), ik.solve(T, psi + TWO_PI)
    np.testing.assert_allclose(b.gantry, a.gantry, atol=1e-12)
    np.testing.assert_allclose(b.sin_theta6, a.sin_theta6, atol=1e-12)
    dw = (b.wrist - a.wrist + math.pi) % TWO_PI - math.pi
    assert np.abs(dw).max() <= 1e-12
    # and q1 + 2 pi with the same other joints is the same tool pose
    q = b.slot_q().reshape(-1, 7)
    q_back = a.slot_q().reshape(-1, 7)
    np.testing.assert_allclose(q[:, 0] - q_back[:, 0], TWO_PI, atol=1e-12)
    dp, da = kin.pose_error(kin.T_mandrel_tcp(machine, q), kin.T_mandrel_tcp(machine, q_back))
    assert dp.max() <= 1e-9 and da.max() <= 1e-9


def _closed_turn(ik: ClosedFormIK, T: np.ndarray, samples: int = 2048) -> tuple[np.ndarray, np.ndarray]:
    """Joints of every slot over psi0 .. psi0 + 2 pi (endpoint included), continued: ``(N, samples + 1, S, 7)``."""
    psi = -math.pi + 0.123 + np.linspace(0.0, TWO_PI, samples + 1)
    q = ik.solve(T, psi).slot_q()
    q[..., 4:] = np.unwrap(q[..., 4:], axis=1)  # follow each curve continuously, started on its slot
    return psi, q


@pytest.mark.parametrize("skewed", [False, True])
def test_each_curve_comes_back_on_its_slot_shifted_by_the_winding(cfg: Config, machine: Machine, skewed: bool) -> None:
    """Table 1's cell (W = +-1) and one with a skewed cross-slide (W = 0 occurs too)."""
    if skewed:
        j = list(machine.joints)
        j[2] = dataclasses.replace(j[2], theta=math.radians(-40.0))
        machine = dataclasses.replace(machine, joints=tuple(j))
    T = _poses(cfg, machine)
    ik = ClosedFormIK(machine)
    psi, q = _closed_turn(ik, T)
    s6 = np.abs(np.sin(q[..., 5])).min(axis=(1, 2))
    T, q = T[s6 > 0.05], q[s6 > 0.05]  # the continuation is unique away from the wrist singularity
    start, end = q[:, 0], q[:, -1]  # (N, S, 7)
    np.testing.assert_allclose(end[..., 1:4], start[..., 1:4], atol=1e-12)  # gantry: periodic
    turns = (end[..., 4:] - start[..., 4:]) / TWO_PI
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-9)  # wrist: whole turns
    turns = np.round(turns).astype(int)
    assert np.all(turns[..., 1] == 0)  # wrist2 never winds (atan2 of |sin theta6| >= 0)
    # SO(3): one mandrel turn is the non-contractible loop, so wrist1 + wrist3 wind an odd number of times
    assert np.all((turns[..., 0] + turns[..., 2]) % 2 == 1)
    nw = len(WRAPS)
    for bi in range(2):
        w = turns[:, bi * nw, 2]
        assert np.all(turns[:, bi * nw : (bi + 1) * nw, 2] == w[:, None])  # the same W for every wrap
        # the curve from slot (b, k) ends on slot (b, k + W): its value at psi0 shifted by 2 pi W
        for ki in range(nw):
            np.testing.assert_allclose(end[:, bi * nw + ki, 6], start[:, bi * nw + ki, 6] + TWO_PI * w, atol=1e-9)
    if skewed:
        assert (turns[..., 2] == 0).any() and (np.abs(turns[..., 2]) == 1).any()
    else:
        assert np.all(np.abs(turns[..., 2]) == 1) and np.all(turns[..., 0] == 0)
    # the topology's winding number is the same W
    sol, feasible = pose_manifold(cfg, machine, T)
    winding = lifted_curves(sol, feasible).winding  # (2, N)
    np.testing.assert_array_equal(winding.T, turns[:, [0, nw], 2])
