"""Shared fixtures: the default configuration, machine, mandrel, and the short course.

The short course is a +45 deg course over the middle of the default duct
(s = 0.6 .. L - 0.75 m, about 0.24 m long): long enough to cross the bend,
short enough that planning and simulating it takes seconds.
"""

from __future__ import annotations

import dataclasses

import pytest

from afpsim.config import Config, CourseConfig, MandrelConfig
from afpsim.machine import Machine, machine_for
from afpsim.mandrel import SDuct

SHORT_S0_M = 0.6
SHORT_STOP_BEFORE_END_M = 0.75


def short_course(mandrel: MandrelConfig | None = None, **changes: float) -> CourseConfig:
    """The short +45 deg course on ``mandrel`` (default: the default mandrel), with ``changes`` applied."""
    length = SDuct.from_config(mandrel or MandrelConfig()).length_m
    course = CourseConfig(alpha_deg=45.0, s0_m=SHORT_S0_M, phi0_deg=-30.0, trim_end_m=length - SHORT_STOP_BEFORE_END_M)
    return dataclasses.replace(course, **changes)


def short_course_toml() -> str:
    """The short course as a ``[course]`` TOML table (what a user's config file holds)."""
    c = short_course()
    keys = {"alpha_deg": c.alpha_deg, "s0_m": c.s0_m, "phi0_deg": c.phi0_deg, "trim_end_m": c.trim_end_m}
    return "[course]\n" + "".join(f"{k} = {v!r}\n" for k, v in keys.items())


@pytest.fixture(scope="session")
def cfg() -> Config:
    return Config()


@pytest.fixture(scope="session")
def machine() -> Machine:
    return machine_for(Config())


@pytest.fixture(scope="session")
def duct(cfg: Config) -> SDuct:
    return SDuct.from_config(cfg.mandrel)


@pytest.fixture(scope="session")
def short_cfg() -> Config:
    """The default configuration with the short course."""
    return Config(course=short_course())


@pytest.fixture(scope="session")
def default_book(cfg: Config) -> dict[int, tuple[object, object]]:
    """The default ply book built and analysed once (layup tests share it)."""
    from afpsim.layup import analyse_coverage, build_ply

    out = {}
    for i in range(len(cfg.part.plies_deg)):
        layout = build_ply(cfg, i)
        out[i] = (layout, analyse_coverage(cfg, layout))
    return out
