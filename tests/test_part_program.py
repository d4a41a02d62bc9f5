"""The part program: lay-up rows on the analytic course, every row inside the joint limits, tow events."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from afpsim.app.executors import executor
from afpsim.app.part_plan import PartPlan, first_courses, part_machine, plan_part, transit_limits
from afpsim.config import Config, CourseConfig, PartConfig
from afpsim.kinematics import T_mandrel_tcp
from afpsim.layup import build_plies
from afpsim.mandrel import SDuct
from afpsim.paths import generate_course
from afpsim.planning.part_program import LAYUP, PartProgram, build_part_program, desired_poses, tow_events

SHORT = Config(
    course=CourseConfig(s0_m=0.5, trim_start_m=0.5, trim_end_m=0.6),
    part=PartConfig(plies_deg=(45.0, 90.0), executor="serial", self_motion_offsets_deg=(0.0, 15.0)),
)


@pytest.fixture(scope="module")
def small_part() -> tuple[Config, PartPlan, PartProgram]:
    plies = [first_courses(p, 2) for p in build_plies(SHORT)]
    with executor("serial") as run:
        plan = plan_part(SHORT, plies, run)
    machine = part_machine(SHORT)
    program = build_part_program(
        machine, SDuct.from_config(SHORT.mandrel), plan.sequences, transit_limits(SHORT, machine), 1e-3
    )
    return SHORT, plan, program


def test_desired_poses_between_samples_match_the_course_ode(duct: SDuct) -> None:
    course = generate_course(duct, SHORT.course, SHORT.process)
    fine = generate_course(duct, dataclasses.replace(SHORT.course, spacing_m=0.0007), SHORT.process)
    T = desired_poses(duct, course, fine.arc_length[fine.arc_length <= course.arc_length[-1]])
    n = len(T)
    assert np.max(np.linalg.norm(T[:, :3, 3] - fine.p_mandrel_tcp[:n], axis=1)) < 1e-9
    assert np.max(np.abs(T[:, :3, :3] - fine.R_mandrel_tcp[:n])) < 1e-8


def test_layup_rows_reach_the_course_poses_at_their_arc_length(
    small_part: tuple[Config, PartPlan, PartProgram],
) -> None:
    cfg, plan, program = small_part
    machine = part_machine(cfg)
    duct = SDuct.from_config(cfg.mandrel)
    worst = 0.0
    for span in program.layups:
        rows = slice(span.row0, span.row1)
        course = plan.plies[span.ply].courses[span.course]
        T_des = desired_poses(duct, course, program.s[rows])
        T_fk = T_mandrel_tcp(machine, program.q[rows])
        worst = max(worst, float(np.max(np.linalg.norm(T_fk[:, :3, 3] - T_des[:, :3, 3], axis=1))))
        # the tool axis is the course's; laid backwards the feed direction is reversed
        assert np.max(np.abs(T_fk[:, :3, 2] - T_des[:, :3, 2])) < 1e-9
        sign = -1.0 if span.reverse else 1.0
        assert np.max(np.abs(T_fk[:, :3, 0] - sign * T_des[:, :3, 0])) < 1e-9
    assert worst < 1e-9  # 1e-6 mm


def test_every_row_is_inside_the_joint_ranges_and_rate_limits(small_part: tuple[Config, PartPlan, PartProgram]) -> None:
    cfg, _, program = small_part
    machine = part_machine(cfg)
    q, h = program.q, program.timestep
    assert np.all(q >= machine.lower - 1e-12) and np.all(q <= machine.upper + 1e-12)
    v = np.diff(q, axis=0) / h
    a = np.diff(v, axis=0) / h
    assert np.all(np.abs(v) <= machine.velocity_limits * 1.0001)
    assert np.all(np.abs(a) <= machine.acceleration_limits * 1.0001)
    assert set(np.unique(program.phase)) == {0, 1, 2, 3, 4}
    assert np.all(np.isnan(program.s[program.phase != LAYUP])) and np.all(
        np.isfinite(program.s[program.phase == LAYUP])
    )


def test_tow_events_fall_where_the_nip_passes_the_cut(small_part: tuple[Config, PartPlan, PartProgram]) -> None:
    _, plan, program = small_part
    ev = tow_events(program, [p.tows for p in plan.plies])
    # every tow segment is laid once per lay-up segment of its course that it overlaps (a seam splits it)
    expected = 0
    for seq in plan.sequences:
        tows = plan.plies[seq.ply].tows
        for pick in seq.picks:
            mine = tows.course == pick.course
            for seg in pick.segments:
                lo, hi = seg.s_range
                expected += int(np.count_nonzero(mine & (tows.s_start < hi) & (tows.s_end > lo)))
    assert expected >= len(tows.tow)
    assert len(ev.laid) == expected
    assert np.count_nonzero(ev.add) == np.count_nonzero(~ev.add) == len(ev.laid)
    assert np.all(np.diff(ev.t) >= 0.0)
    layup = program.phase == LAYUP
    for t, s, ply, course in zip(ev.t, ev.s, ev.ply, ev.course, strict=True):
        k = int(np.argmin(np.abs(program.t - t) + 1e9 * ~(layup & (program.ply == ply) & (program.course == course))))
        assert abs(program.s[k] - s) <= 0.5 * SHORT.process.layup_speed_m_s * program.timestep + 1e-9
