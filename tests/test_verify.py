"""afpsim.sim.verify and afpsim.sim.course_errors: plans checked against the course, errors measured against it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from afpsim.config import Config, CourseConfig
from afpsim.errors import PlanFileError
from afpsim.kinematics import matrix_to_quat_wxyz
from afpsim.machine import Machine, load_machine
from afpsim.planning.planner import Plan, plan_course
from afpsim.sim.course_errors import measure_against_course
from afpsim.sim.program import COURSE
from afpsim.sim.simulate import SimResult
from afpsim.sim.verify import PlanTolerance, match_course, verify_trajectory

SHORT = Config(course=CourseConfig(alpha_deg=45.0, s0_m=0.6, phi0_deg=-30.0, trim_end_m=0.6216))


@pytest.fixture(scope="module")
def plan() -> Plan:
    return plan_course(SHORT, load_machine())


def _rows(plan: Plan) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0.0, plan.trajectory.duration, 1e-3)
    t = np.append(t, plan.trajectory.duration)
    return t, plan.trajectory.sample(t)[0]


def test_the_planners_own_plan_passes(plan: Plan) -> None:
    t, q = _rows(plan)
    verify_trajectory(t, q, plan.course, load_machine())


def test_an_offset_plan_names_row_quantity_value_and_allowed(plan: Plan) -> None:
    machine = load_machine()
    t, q = _rows(plan)
    q = q.copy()
    q[:, 1] += 2.0e-5  # the carriage 0.02 mm off: twice the default tolerance
    with pytest.raises(PlanFileError) as info:
        verify_trajectory(t, q, plan.course, machine, source="p.csv")
    err = info.value
    assert err.line == 2 and err.value == pytest.approx(0.02, rel=1e-3) and "0.01 mm" in err.allowed
    assert "course pose 0" in err.key and err.path == "p.csv"
    # a caller with its own tolerance (a machine program rounded to 0.001 mm, say) lets it through
    verify_trajectory(t, q, plan.course, machine, PlanTolerance(position_m=5.0e-5, angle_rad=math.radians(0.01)))


def test_a_plan_that_lays_the_course_out_of_order_is_refused(plan: Plan) -> None:
    t, q = _rows(plan)
    a, b, c = (t.size * k // 4 for k in (1, 2, 3))
    swapped = np.concatenate([q[:a], q[b:c], q[a:b], q[c:]])  # sections A C B D of the course
    with pytest.raises(PlanFileError) as info:
        verify_trajectory(t, swapped, plan.course, load_machine(), PlanTolerance(limit_share=1e9))
    assert "nearest approach to course pose" in info.value.key and info.value.value > 0.01
    assert "in order" in info.value.allowed


def test_match_course_is_in_order() -> None:
    path = np.column_stack([np.linspace(0.0, 1.0, 11), np.zeros(11), np.zeros(11)])
    course = np.array([[0.0, 0, 0], [0.55, 0, 0], [1.0, 0, 0]])
    segment, u, failed, _ = match_course(path, course, 1e-9)
    assert failed == -1 and list(segment) == [0, 5, 9] and u[1] == pytest.approx(0.5)
    _, _, failed, distance = match_course(path, course[::-1], 1e-9)
    assert failed == 1 and distance == pytest.approx(0.35)  # after pose 0 matched at the far end


def test_match_course_finds_the_nearest_point_of_a_long_run_within_tolerance() -> None:
    # a plan coming to rest: 400 rows 0.2 um apart, all within the 50 um tolerance of the pose 20 um
    # beside its 30 um mark, so the run of hits outgrows the first search window (64 segments)
    x = np.linspace(0.0, 8.0e-5, 401)
    path = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    course = np.array([[0.0, 0.0, 0.0], [3.0e-5, 2.0e-5, 0.0]])
    segment, u, failed, _ = match_course(path, course, 5.0e-5)
    assert failed == -1
    assert x[segment[1]] + u[1] * (x[1] - x[0]) == pytest.approx(3.0e-5, abs=1e-12)


def _result(plan: Plan, machine: Machine, offset_m: float) -> SimResult:
    """A simulation whose tool followed a reference ``offset_m`` beside the course exactly."""
    from afpsim.kinematics import T_mandrel_tcp

    t, q = _rows(plan)
    T = T_mandrel_tcp(machine, q)
    p = T[:, :3, 3] + offset_m * T[:, :3, 1]  # along y_T: in the plane of the surface
    n = t.size
    zeros = np.zeros(n)
    return SimResult(
        t=t, phase=np.full(n, COURSE, dtype=np.int8), q_ref=q, q=q, slide=zeros, p_mandrel_tcp=p,
        quat_mandrel_tcp=matrix_to_quat_wxyz(T[:, :3, :3]), p_desired=p, R_desired=T[:, :3, :3], force=zeros,
        in_contact=np.ones(n, dtype=bool), in_plane_error=zeros, normal_offset=zeros, tool_axis_error=zeros,
        orientation_error=zeros, force_set_n=300.0, standoffs=(0.0, 0.0), warnings={}, wall_time_s=1.0,
    )  # fmt: skip


@pytest.mark.parametrize("offset_m", [0.0, 0.29])
def test_errors_are_measured_against_the_course_not_the_plan(plan: Plan, offset_m: float) -> None:
    machine = load_machine()
    measured = measure_against_course(_result(plan, machine, offset_m), plan.course)
    assert np.max(measured.in_plane_error) == pytest.approx(offset_m, abs=1e-6)
    assert np.max(np.degrees(measured.tool_axis_error)) < (1e-4 if offset_m == 0.0 else 0.05)


def test_a_course_that_ends_beside_its_start_is_measured_where_the_tool_is() -> None:
    """A hoop of 1.035 turns ends 0.56 mm beside its own start: each point is matched along the course."""
    from afpsim.paths import course_for
    from afpsim.sim.course_errors import course_poses_at

    cfg = Config(
        course=CourseConfig(
            kind="constant_angle", s0_m=1.2303426060296991, phi0_deg=-62.29037064897791, alpha_deg=90.0,
            turns=1.0353898607190624,
        )
    )  # fmt: skip
    course = course_for(cfg)
    c = course.p_mandrel_tcp
    ends = np.linalg.norm(c[-40:, None] - c[None, :40], axis=2).min()
    assert ends < 1e-3  # the end really passes within a millimetre of the start
    mid = 0.5 * (c[:-1] + c[1:])  # the tool's path, in time order: every segment's midpoint
    found, _ = course_poses_at(course, mid)
    assert np.max(np.linalg.norm(found - mid, axis=1)) < 1e-9
