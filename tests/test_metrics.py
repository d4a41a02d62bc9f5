"""Plan metrics: typed, measured the same way for every planner, serialised in one place."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from afpsim.config import Config
from afpsim.files import jsonable
from afpsim.machine import Machine
from afpsim.paths import course_for
from afpsim.planning.metrics import JointMargin, PlanMetrics, joint_path_metrics
from afpsim.planning.planner import Plan, plan_course

# report.json "plan" keys of a manifold plan (docs/DESIGN.md, section 5); additions are allowed
PLAN_REPORT_KEYS = {
    "band", "branch_switches", "branches_feasible", "cost_weights", "dp_stages", "dp_stride",
    "feasible_share_per_slot", "joint_travel", "layup_time_s", "limit_margins", "max_acceleration_fraction",
    "max_ang_err_deg", "max_pos_err_mm", "max_velocity_fraction", "method", "min_sin_theta6", "n_poses",
    "psi_samples", "rms_ang_err_deg", "rms_pos_err_mm", "route_branch", "route_cost", "slots", "tightest_pose",
    "timings", "trajectory_samples",
}  # fmt: skip


@pytest.fixture(scope="module")
def plan(short_cfg: Config) -> Plan:
    return plan_course(short_cfg)


def test_plan_report_keeps_every_documented_key(plan: Plan) -> None:
    assert isinstance(plan.metrics, PlanMetrics)
    report = json.loads(json.dumps(plan.report))
    assert PLAN_REPORT_KEYS <= set(report)
    assert set(report["tightest_pose"]) == {"index", "s_m", "feasible_psi_share"}
    assert set(report["limit_margins"]["x"]) == {"min_margin", "min_margin_fraction"}


def test_margins_and_travel_match_a_scalar_reference(plan: Plan, machine: Machine) -> None:
    m = joint_path_metrics(machine, plan.course, plan.q)
    for j, joint in enumerate(machine.joints):
        ref = min(min(q[j] - joint.lower, joint.upper - q[j]) for q in plan.q)
        got = m.limit_margins[joint.name]
        if math.isfinite(ref):
            assert got.min_margin == pytest.approx(ref, abs=1e-15)
            assert got.min_margin_fraction == pytest.approx(ref / (joint.upper - joint.lower))
        else:
            assert got == JointMargin(None, None)
        travel = sum(abs(b[j] - a[j]) for a, b in zip(plan.q[:-1], plan.q[1:], strict=True))
        assert m.joint_travel[joint.name] == pytest.approx(travel, rel=1e-12)
    assert m.min_sin_theta6 == pytest.approx(min(abs(math.sin(q[5] + machine.joints[5].theta)) for q in plan.q))


def test_metrics_measure_against_the_desired_poses(plan: Plan, machine: Machine, short_cfg: Config) -> None:
    course = course_for(short_cfg)
    exact = joint_path_metrics(machine, course, plan.q)
    assert exact.max_pos_err_mm < 1e-9
    off = plan.q.copy()
    off[:, 1] += 1e-4  # 0.1 mm along x
    assert joint_path_metrics(machine, course, off).max_pos_err_mm == pytest.approx(0.1, rel=1e-6)


def test_jsonable_turns_dataclasses_numpy_and_infinities_into_json() -> None:
    data = {
        "a": JointMargin(None, 0.5),
        "b": np.arange(3),
        "c": np.float32(1.5),
        "d": (math.inf, 1),
        "e": [np.int64(2)],
    }
    assert jsonable(data) == {"a": {"min_margin": None, "min_margin_fraction": 0.5}, "b": [0, 1, 2], "c": 1.5,
                              "d": [None, 1], "e": [2]}  # fmt: skip
