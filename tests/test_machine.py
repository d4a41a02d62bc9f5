"""The machine file: parsing, derived limits, and theta6 as the D-H value."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from afpsim.config import Config, MachineConfig
from afpsim.errors import MachineFileError
from afpsim.kinematics import T_mandrel_tcp, dh_variables
from afpsim.machine import Machine, default_machine_path, load_machine
from afpsim.planning.planner import course_poses, plan_course


def test_default_machine_has_table1_joints(machine: Machine) -> None:
    assert [j.name for j in machine.joints] == ["mandrel", "x", "y", "z", "wrist1", "wrist2", "wrist3"]
    assert machine.lower.shape == machine.upper.shape == (7,)
    assert np.all(machine.lower < machine.upper)
    assert np.all(machine.velocity_limits > 0) and np.all(machine.acceleration_limits > 0)


def test_continuous_mandrel_lifts_only_the_mandrel_range(machine: Machine) -> None:
    free = machine.with_continuous_mandrel()
    assert free.lower[0] == -math.inf and free.upper[0] == math.inf
    assert np.array_equal(free.lower[1:], machine.lower[1:])


def test_theta6_is_the_dh_value(machine: Machine) -> None:
    q = np.random.default_rng(0).uniform(machine.lower, machine.upper, size=(50, 7))
    theta, _ = dh_variables(machine, q)
    assert np.allclose(machine.theta6(q), theta[:, 5], atol=0.0)


def _offset_machine_file(tmp_path: Path, offset_deg: float) -> Path:
    """The default machine with wrist2's D-H theta offset by ``offset_deg`` and its joint range shifted back.

    The arm is physically the same: the D-H theta6 = theta_deg + q6 covers the
    same interval, so every pose, margin and route must be the same as the
    default's with q6 shifted by -offset.
    """
    text = default_machine_path().read_text(encoding="utf-8")
    block = re.search(r'name = "wrist2"\n(?:.*\n)*?servo_dampratio.*\n', text)
    assert block is not None
    old = block.group(0)
    lo, hi = -110.0 - offset_deg, 110.0 - offset_deg
    new = old.replace("theta_deg = 0.0", f"theta_deg = {offset_deg}").replace(
        "range_deg = [-110.0, 110.0]", f"range_deg = [{lo}, {hi}]"
    )
    assert new != old
    path = tmp_path / "machine.toml"
    path.write_text(text.replace(old, new), encoding="utf-8")
    return path


def test_a_wrist2_theta_offset_gives_the_same_plan(tmp_path: Path, short_cfg: Config) -> None:
    offset = 30.0
    shifted = load_machine(_offset_machine_file(tmp_path, offset))
    assert shifted.joints[5].theta == pytest.approx(math.radians(offset))
    cfg_shifted = Config(
        course=short_cfg.course, machine=MachineConfig(file=str(_offset_machine_file(tmp_path, offset)))
    )
    base = plan_course(short_cfg)
    other = plan_course(cfg_shifted)
    # exact poses with the offset machine
    err = np.abs(T_mandrel_tcp(shifted, other.q) - course_poses(other.course)).max()
    assert err < 1e-9
    # the same route: psi, branch and every other joint; q6 shifted by the offset
    assert np.array_equal(base.route.branch, other.route.branch)
    assert np.array_equal(base.route.j, other.route.j)
    expected = base.q.copy()
    expected[:, 5] -= math.radians(offset)
    assert np.allclose(other.q, expected, atol=1e-9)
    # singularity distance from the D-H theta6, not from the joint value
    assert other.metrics.min_sin_theta6 == pytest.approx(base.metrics.min_sin_theta6, abs=1e-12)
    assert np.allclose(other.sin_theta6, base.sin_theta6, atol=1e-12)
    assert other.metrics.route_branch == base.metrics.route_branch


def test_bad_machine_file_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "m.toml"
    path.write_text(default_machine_path().read_text().replace("velocity_limit = 3.0", "velocity_limit = -3.0", 1))
    with pytest.raises(MachineFileError) as info:
        load_machine(path)
    assert "velocity_limit" in str(info.value) and "\n" not in str(info.value)
