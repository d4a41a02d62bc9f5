"""The part's per-course shortcuts give what the long way gives: the branch cover and the self-motion offsets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from afpsim.app.part_plan import part_machine
from afpsim.config import Config
from afpsim.machine import Machine
from afpsim.paths import Course
from afpsim.planning.manifold import ClosedFormIK
from afpsim.planning.planner import course_poses, plan_course, pose_manifold
from afpsim.planning.segments import branch_runs, greedy_runs, reversed_course, route_branch, shifted


def _runs_on_the_whole_grid(cfg: Config, machine: Machine, course: Course) -> list[tuple[int, int]]:
    """branch_runs as it was: the cover from the whole psi grid, then the greedy runs."""
    _, feasible = pose_manifold(cfg, machine, course_poses(course))
    return greedy_runs(np.stack([feasible[0:3].any(axis=(0, 2)), feasible[3:6].any(axis=(0, 2))]))


@pytest.mark.slow
def test_the_branch_cover_from_a_subset_of_the_grid_is_the_whole_grids(default_book: dict) -> None:
    cfg = Config()
    machine = part_machine(cfg)
    split = 0
    for ply in (default_book[1][0], default_book[3][0]):  # -45 deg and the hoops: seams in some courses
        for course in (ply.courses[0], reversed_course(ply.courses[len(ply.courses) // 2])):
            runs = branch_runs(cfg, machine, course)
            assert runs == _runs_on_the_whole_grid(cfg, machine, course)
            split += len(runs) > 1
    assert split >= 1  # a course with a seam went the long way too


def test_an_offset_route_keeps_each_samples_branch_and_is_what_four_solves_gave(short_cfg: Config) -> None:
    machine = part_machine(short_cfg)
    plan = plan_course(short_cfg, machine)
    ik, T = ClosedFormIK(machine), course_poses(plan.course)
    # the branch of every sample, the old way: the one whose wrist reproduces the plan's at its own psi
    same = [ik.solve_slot(T, plan.q[:, 0], np.full(len(plan.q), b), plan.q[:, 6]) for b in range(2)]
    err = np.stack([np.abs(s[:, 4:7] - plan.q[:, 4:7]).max(axis=1) for s in same])
    assert np.array_equal(np.argmin(err, axis=0), route_branch(plan))
    for deg in (-10.0, 10.0):
        moved = shifted(short_cfg, machine, plan, math.radians(deg))
        assert moved is not None
        psi = plan.q[:, 0] + math.radians(deg)
        both = [ik.solve_slot(T, psi, np.full(len(psi), b), plan.q[:, 6]) for b in range(2)]
        want = np.where((np.argmin(err, axis=0) == 0)[:, None], both[0], both[1])
        assert np.array_equal(moved.q, want)
        assert np.allclose(moved.q[:, 0], psi)
