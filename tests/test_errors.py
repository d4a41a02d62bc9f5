"""Errors carry their facts as fields and build one line from them."""

from __future__ import annotations

import numpy as np
import pytest

from afpsim.config import config_from_dict
from afpsim.errors import ConfigError, InfeasiblePathError, PlanFileError, plain


def test_config_error_builds_its_message_from_the_fields() -> None:
    exc = ConfigError(key="plan.psi_samples", value=np.int64(5), allowed="8 <= value <= 100000")
    assert str(exc) == "plan.psi_samples = 5 is out of range; allowed: 8 <= value <= 100000"
    assert (exc.key, exc.value, exc.allowed) == ("plan.psi_samples", 5, "8 <= value <= 100000")


def test_validation_errors_carry_key_value_and_range() -> None:
    with pytest.raises(ConfigError) as info:
        config_from_dict({"course": {"alpha_deg": 91.0}})
    assert info.value.key == "course.alpha_deg" and info.value.value == 91.0
    assert info.value.allowed == "-90 <= value <= 90"


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (np.float64(5.0), "5.0"),
        (np.int32(3), "3"),
        (0.25, "0.25"),
        ("a", "'a'"),
        (True, "true"),
        ([1.0, 2], "[1.0, 2]"),
    ],
)
def test_values_are_printed_plainly(value: object, text: str) -> None:
    assert plain(value) == text


def test_infeasible_path_error_fields_and_line() -> None:
    exc = InfeasiblePathError(
        "no feasible route beyond",
        interval_m=(1.3021, 1.5762),
        samples=(651, 788),
        blockers=("mandrel",),
        cause="the range of joint 'mandrel' blocks it",
        hint="set machine.continuous_mandrel = true",
    )
    assert str(exc) == (
        "no feasible route beyond s = 1.302..1.576 m (samples 651..788): the range of joint 'mandrel' blocks it "
        "(set machine.continuous_mandrel = true)"
    )
    assert exc.blockers == ("mandrel",) and exc.samples == (651, 788) and "\n" not in exc.summary


def test_plan_file_error_names_the_file_and_line() -> None:
    exc = PlanFileError("plan.csv", "t is not increasing", line=7, key="t", value=0.5)
    assert str(exc) == "plan.csv: line 7: t is not increasing"
    assert isinstance(exc, ConfigError) and exc.line == 7 and exc.key == "t"
