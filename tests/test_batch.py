"""Batches of courses on a process pool give exactly the serial plans."""

from __future__ import annotations

import dataclasses

from afpsim.app.batch import plan_batch, plan_one
from afpsim.config import Config, CourseConfig, ProcessConfig


def _short(alpha: float, phi0: float) -> Config:
    return Config(course=CourseConfig(alpha_deg=alpha, phi0_deg=phi0, s0_m=0.5, trim_end_m=0.6))


def test_process_pool_batch_equals_serial_planning() -> None:
    configs = [_short(0.0, 0.0), _short(30.0, -60.0), _short(-30.0, 60.0)]
    pooled = plan_batch(configs, workers=2)
    serial = [plan_one(c) for c in configs]
    assert [r.ok for r in pooled] == [True, True, True]
    for a, b in zip(pooled, serial, strict=True):
        assert a.report is not None and b.report is not None
        assert a.report["route_cost"] == b.report["route_cost"]
        assert a.report["layup_time_s"] == b.report["layup_time_s"]
        assert a.report["joint_travel"] == b.report["joint_travel"]


def test_an_infeasible_course_is_a_result_not_a_crash() -> None:
    # at 2 m/s the mandrel cannot follow a 30 deg course's winding
    bad = dataclasses.replace(_short(30.0, -60.0), process=ProcessConfig(layup_speed_m_s=2.0))
    results = plan_batch([bad, _short(0.0, 0.0)], map_fn=map)
    assert not results[0].ok and results[0].error and "blocks it" in results[0].error
    assert results[1].ok
