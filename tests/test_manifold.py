"""Closed-form IK and the self-motion manifold against the FK and scalar references."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from afpsim import kinematics as kin
from afpsim.errors import MachineFileError
from afpsim.machine import Machine
from afpsim.planning.manifold import N_SLOTS, WRAPS, ClosedFormIK, feasible_intervals


@pytest.fixture(scope="module")
def ik(machine: Machine) -> ClosedFormIK:
    return ClosedFormIK(machine)


def test_ik_of_fk_contains_q_and_every_solution_reproduces_the_pose(machine: Machine, ik: ClosedFormIK) -> None:
    rng = np.random.default_rng(11)
    q = rng.uniform(machine.lower, machine.upper, (10_000, 7))
    T = kin.T_mandrel_tcp(machine, q)
    sol = ik.solve(T, q[:, :1])
    slots = sol.slot_q()[:, 0]  # (N, 6, 7)
    dist = np.abs(slots - q[:, None, :]).max(axis=-1)
    assert dist.min(axis=1).max() <= 1e-9
    feasible = np.moveaxis(sol.feasible()[:, :, 0], 0, 1)  # (N, 6)
    assert feasible[np.arange(len(q)), dist.argmin(axis=1)].all()
    dp, da = kin.pose_error(kin.T_mandrel_tcp(machine, slots.reshape(-1, 7)), np.repeat(T, N_SLOTS, axis=0))
    assert dp.max() <= 1e-9
    assert da.max() <= 1e-9


def test_self_motion_keeps_the_pose_for_every_mandrel_angle(machine: Machine, ik: ClosedFormIK) -> None:
    rng = np.random.default_rng(12)
    T = kin.T_mandrel_tcp(machine, rng.uniform(machine.lower, machine.upper, (5, 7)))
    psi = np.linspace(-math.pi, math.pi, 97)
    q = ik.solve(T, psi).slot_q()  # (5, 97, 6, 7)
    T_back = kin.T_mandrel_tcp(machine, q.reshape(-1, 7)).reshape(5, 97 * N_SLOTS, 4, 4)
    dp, da = kin.pose_error(T_back, T[:, None])
    assert dp.max() <= 1e-9 and da.max() <= 1e-9
    np.testing.assert_array_equal(q[..., 0], np.broadcast_to(psi[None, :, None], q.shape[:-1]))


def test_feasibility_equals_a_scalar_check_of_every_joint(machine: Machine, ik: ClosedFormIK) -> None:
    rng = np.random.default_rng(13)
    T = kin.T_mandrel_tcp(machine, rng.uniform(machine.lower, machine.upper, (40, 7)))
    psi = np.linspace(-math.pi, math.pi, 36, endpoint=False)
    sol = ik.solve(T, psi)
    q = sol.slot_q()
    feasible = sol.feasible()
    for n in range(40):
        for m in range(36):
            for s in range(N_SLOTS):
                inside = all(machine.lower[j] <= q[n, m, s, j] <= machine.upper[j] for j in range(7))
                assert feasible[s, n, m] == inside


def test_sin_theta6_is_the_wrist_singularity_distance(machine: Machine, ik: ClosedFormIK) -> None:
    rng = np.random.default_rng(14)
    T = kin.T_mandrel_tcp(machine, rng.uniform(machine.lower, machine.upper, (100, 7)))
    sol = ik.solve(T, np.linspace(-3, 3, 7))
    np.testing.assert_allclose(sol.sin_theta6, np.abs(np.sin(sol.wrist[1])), atol=1e-12)
    q = sol.slot_q()
    np.testing.assert_allclose(np.abs(np.sin(q[..., 5])), np.repeat(sol.sin_theta6[..., None], N_SLOTS, -1), atol=1e-12)


def test_branches_are_the_wrist_flip_and_the_wrist3_wraps(machine: Machine, ik: ClosedFormIK) -> None:
    rng = np.random.default_rng(15)
    T = kin.T_mandrel_tcp(machine, rng.uniform(machine.lower, machine.upper, (50, 7)))
    q = ik.solve(T, np.array([0.3])).slot_q()[:, 0]
    nw = len(WRAPS)
    np.testing.assert_allclose(q[:, nw, 5], -q[:, 0, 5], atol=1e-15)
    dw1 = (q[:, nw, 4] - q[:, 0, 4]) % (2 * math.pi)
    np.testing.assert_allclose(dw1, math.pi, atol=1e-12)
    for k in range(nw):
        np.testing.assert_allclose(q[:, k, 6] - q[:, 1, 6], 2 * math.pi * WRAPS[k], atol=1e-12)


def test_blocked_manifold_equals_solve_and_feasible(machine: Machine, ik: ClosedFormIK) -> None:
    rng = np.random.default_rng(16)
    T = kin.T_mandrel_tcp(machine, rng.uniform(machine.lower, machine.upper, (300, 7)))
    psi = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    sol, feasible = ik.manifold(T, psi)
    ref = ik.solve(T, psi)
    np.testing.assert_array_equal(sol.gantry, ref.gantry)
    np.testing.assert_array_equal(sol.wrist, ref.wrist)
    np.testing.assert_array_equal(feasible, ref.feasible())


def test_solve_slot_picks_the_branch_and_the_nearest_wrap(machine: Machine, ik: ClosedFormIK) -> None:
    rng = np.random.default_rng(17)
    q = rng.uniform(machine.lower, machine.upper, (500, 7))
    T = kin.T_mandrel_tcp(machine, q)
    branch = (q[:, 5] < 0).astype(int)
    out = ik.solve_slot(T, q[:, 0], branch, q[:, 6] + rng.uniform(-3, 3, 500))
    np.testing.assert_allclose(out[:, :6], q[:, :6], atol=1e-9)
    assert np.all(np.abs(out[:, 6] - q[:, 6]) % (2 * math.pi) < 1e-9)


def test_feasible_intervals_handle_the_wrap_round() -> None:
    psi = np.linspace(-math.pi, math.pi, 8, endpoint=False)
    step = 2 * math.pi / 8
    mask = np.array([1, 1, 0, 0, 1, 0, 1, 1], dtype=bool)
    runs = feasible_intervals(psi, mask)
    assert runs == sorted([(psi[4], psi[4]), (psi[6], psi[1] + 2 * math.pi)])
    assert feasible_intervals(psi, np.zeros(8, bool)) == []
    assert feasible_intervals(psi, np.ones(8, bool)) == [(psi[0], psi[-1])]
    assert runs[1][1] - runs[1][0] == pytest.approx(3 * step)


def test_non_table1_structure_is_refused(machine: Machine) -> None:
    bent = dataclasses.replace(machine.joints[5], alpha_prev=0.3)
    with pytest.raises(MachineFileError, match="Table 1"):
        ClosedFormIK(dataclasses.replace(machine, joints=(*machine.joints[:5], bent, machine.joints[6])))
