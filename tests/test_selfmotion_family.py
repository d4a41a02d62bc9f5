"""The self-motion family over r (the paper's Fig. 3 / Fig. 4) and the check of its printed end-effector form.

Each claim is checked against an independent computation: the curve points
against a D-H product built here from :func:`afpsim.kinematics.dh_transform`, the
elbow circle against the triangle S-O-P, the switch of the bisection against
the closed form and against the cone angle, the printed form against values
worked out by hand.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from afpsim.app.cli import main
from afpsim.contracts import SELFMOTION_FAMILY_FIGURE, SELFMOTION_FAMILY_JSON
from afpsim.errors import ConfigError
from afpsim.kinematics import dh_transform
from afpsim.machine import Machine, load_machine
from afpsim.planning.selfmotion_family import (
    FamilySettings,
    cone_angle,
    end_point_corrected,
    end_point_fk,
    end_point_printed,
    selfmotion_family,
    wrist_angles,
    wrist_rotation,
)

A0 = 0.1


def _with_a0(a0: float, a3: float | None = None) -> Machine:
    m = load_machine()
    joints = list(m.joints)
    joints[0] = dataclasses.replace(joints[0], a_prev=a0)
    if a3 is not None:
        joints[3] = dataclasses.replace(joints[3], a_prev=a3)
    return dataclasses.replace(m, joints=tuple(joints))


@pytest.fixture(scope="module")
def machine() -> Machine:
    return _with_a0(A0)


@pytest.fixture(scope="module")
def family(machine: Machine):  # noqa: ANN201 - the dataclass of the module under test
    return selfmotion_family(machine)


def _R47_by_hand(machine: Machine, th567: np.ndarray) -> np.ndarray:
    """R_47 as the product of the three D-H link transforms of Table 1's wrist."""
    R = np.eye(3)
    for k, i in enumerate((4, 5, 6)):
        j = machine.joints[i]
        R = R @ dh_transform(j.a_prev, j.alpha_prev, th567[k], 0.0)[:3, :3]
    return R


def test_range_of_r_is_a0_a3_triangle(family) -> None:  # noqa: ANN001
    assert family.a3_m == pytest.approx(0.2)
    assert family.r_min_m == pytest.approx(abs(A0 - 0.2))
    assert family.r_max_m == pytest.approx(A0 + 0.2)
    r = [c.r_m for c in family.curves]
    assert r[0] == pytest.approx(family.r_min_m) and r[-1] == pytest.approx(family.r_max_m)


def test_curve_points_hold_the_end_point_by_an_independent_dh_product(machine: Machine, family) -> None:  # noqa: ANN001
    u = np.array(family.sp_direction_frame4)
    for c in family.curves:
        t1 = math.radians(c.theta1_deg)
        # the elbow angle from the law of cosines, independently
        assert c.r_m**2 == pytest.approx(A0**2 + 0.04 + 2 * A0 * 0.2 * math.cos(t1), abs=1e-12)
        for k in range(0, len(c.psi_deg), 17):
            th = np.radians([c.theta5_deg[k], c.theta6_deg[k], c.theta7_deg[k]])
            R = _R47_by_hand(machine, th)
            p = R @ np.array([A0 + 0.2 * math.cos(t1), 0.2 * math.sin(t1), 0.0])
            np.testing.assert_allclose(p, c.r_m * u, atol=1e-12)
        assert c.fk_max_error_m < 1e-12


def test_elbow_sweeps_the_circle_of_the_triangle(machine: Machine, family) -> None:  # noqa: ANN001
    u = np.array(family.sp_direction_frame4)
    for c in family.curves[1:-1]:
        th = np.radians(np.column_stack([c.theta5_deg, c.theta6_deg, c.theta7_deg]))
        elbow = A0 * wrist_rotation(machine, th)[:, :, 0]
        P = c.r_m * u
        np.testing.assert_allclose(np.linalg.norm(elbow - P, axis=1), 0.2, atol=1e-12)
        cos_alpha = elbow @ u / A0
        np.testing.assert_allclose(cos_alpha, math.cos(math.radians(c.alpha_deg)), atol=1e-12)
        # psi spans a whole circle: the elbow positions are not all alike
        assert np.ptp(elbow, axis=0).max() > 0.5 * A0 * math.sin(math.radians(c.alpha_deg))


def test_switch_by_bisection_equals_the_closed_form(family) -> None:  # noqa: ANN001
    sw = family.switch
    assert len(sw.numerical_m) == len(sw.closed_form_m) == 1
    beta = math.radians(family.axis_angle_deg)
    expected = A0 * math.cos(beta) + math.sqrt(0.2**2 - (A0 * math.sin(beta)) ** 2)
    assert sw.closed_form_m[0] == pytest.approx(expected, abs=1e-15)
    assert abs(sw.numerical_m[0] - sw.closed_form_m[0]) < 1e-9
    assert sw.max_difference_m is not None and sw.max_difference_m < 1e-9
    assert math.degrees(cone_angle(A0, 0.2, sw.numerical_m[0])) == pytest.approx(family.axis_angle_deg, abs=1e-6)
    lo, hi = sw.brackets_m[0]
    assert lo < sw.numerical_m[0] < hi
    assert sw.direction == ["a->b"]
    # pattern a above the switch, b below it (the paper: a at r_max, b down to r_min)
    for c in family.curves:
        assert c.pattern == ("a" if c.r_m > sw.numerical_m[0] else "b")


def test_two_switches_and_none_where_the_geometry_says_so() -> None:
    two = selfmotion_family(_with_a0(0.3), FamilySettings(axis_angle_deg=20.0, n_r=3, n_psi=16))
    assert len(two.switch.numerical_m) == len(two.switch.closed_form_m) == 2
    np.testing.assert_allclose(two.switch.numerical_m, two.switch.closed_form_m, atol=1e-9)
    assert two.switch.direction == ["b->a", "a->b"]
    none = selfmotion_family(_with_a0(0.5), FamilySettings(axis_angle_deg=60.0, n_r=3, n_psi=16))
    assert none.switch.numerical_m == none.switch.closed_form_m == []
    assert none.switch.no_closed_form_reason is not None and "a3" in none.switch.no_closed_form_reason


def test_wrist_angles_invert_the_fk(machine: Machine) -> None:
    rng = np.random.default_rng(3)
    th = rng.uniform(-math.pi, math.pi, (500, 3))
    th[:, 1] = rng.uniform(0.01, math.pi - 0.01, 500)
    back = wrist_angles(wrist_rotation(machine, th))
    np.testing.assert_allclose(np.angle(np.exp(1j * (back - th))), 0.0, atol=1e-10)


def test_printed_form_by_hand_values() -> None:
    a0, a3 = 0.1, 0.2
    np.testing.assert_allclose(end_point_printed(a0, a3, np.zeros(4)), [a0, 0.0, -a3], atol=1e-15)
    np.testing.assert_allclose(end_point_printed(a0, a3, np.radians([90.0, 0, 0, 0])), [0.0, -a0, -a3], atol=1e-15)
    np.testing.assert_allclose(end_point_printed(a0, a3, np.radians([0.0, 0, 90, 0])), [-a3, -a0, 0.0], atol=1e-15)


def test_printed_form_fails_and_the_corrected_form_holds(machine: Machine, family) -> None:  # noqa: ANN001
    chk = family.printed_form
    assert chk.samples == 10_000
    assert chk.theta2_deg == 0.0 and chk.theta3_deg == -90.0
    assert chk.max_corrected_minus_fk_m < 1e-12
    assert chk.max_printed_minus_fk_m > 0.1 and chk.max_printed_minus_fk_best_frame_m > 0.1
    assert chk.r1_norm_over_a3 == pytest.approx([1.0, 1.0], abs=1e-12)
    assert chk.r2_norm_over_a0[1] - chk.r2_norm_over_a0[0] > 0.5  # not a link of fixed length
    assert chk.printed_r_range_m[1] > family.r_max_m
    # the corrected form against the FK on fresh angles, and against the hand-built D-H product
    th = np.random.default_rng(11).uniform(-math.pi, math.pi, (200, 4))
    np.testing.assert_allclose(end_point_corrected(A0, 0.2, th), end_point_fk(machine, A0, 0.2, th), atol=1e-14)
    p = _R47_by_hand(machine, th[0, 1:]) @ np.array([A0 + 0.2 * math.cos(th[0, 0]), 0.2 * math.sin(th[0, 0]), 0.0])
    np.testing.assert_allclose(end_point_corrected(A0, 0.2, th[:1])[0], p, atol=1e-14)


def test_a0_zero_is_refused() -> None:
    with pytest.raises(ConfigError, match="a0"):
        selfmotion_family(load_machine())


def test_cli_a0_zero_exits_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["selfmotion", "--family", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a0" in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "o" / SELFMOTION_FAMILY_JSON).exists()


def test_cli_family_writes_figure_and_json(tmp_path: Path) -> None:
    out = tmp_path / "fam"
    assert main(["selfmotion", "--family", "--a0", "0.1", "--curves", "5", "--out", str(out), "--quiet"]) == 0
    assert (out / SELFMOTION_FAMILY_FIGURE).stat().st_size > 10_000
    data = json.loads((out / SELFMOTION_FAMILY_JSON).read_text())
    assert data["a0_m"] == 0.1 and len(data["curves"]) == 5
    assert abs(data["switch"]["numerical_m"][0] - data["switch"]["closed_form_m"][0]) < 1e-6
    assert "does not hold" in data["printed_form"]["verdict"]


def test_a0_through_the_machine_file(tmp_path: Path) -> None:
    from afpsim.machine import default_machine_path

    text = default_machine_path().read_text(encoding="utf-8")
    head, sep, rest = text.partition("[[joint]]")
    machine_file = tmp_path / "machine_a0.toml"
    machine_file.write_text(head + sep + rest.replace("a_prev_m = 0.0", "a_prev_m = 0.1", 1), encoding="utf-8")
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(f'[machine]\nfile = "{machine_file.as_posix()}"\n', encoding="utf-8")
    out = tmp_path / "fam"
    args = ["selfmotion", "--family", "--config", str(cfg), "--curves", "3", "--out", str(out), "--quiet"]
    assert main(args) == 0
    data = json.loads((out / SELFMOTION_FAMILY_JSON).read_text())
    assert data["a0_m"] == 0.1 and data["r_min_m"] == pytest.approx(0.1)


def test_family_options_need_family(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["selfmotion", "--a0", "0.1", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--family" in err[0]
