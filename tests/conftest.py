"""Shared fixtures: the default configuration, machine, mandrel and model."""

from __future__ import annotations

import pytest

from afpsim.config import Config
from afpsim.machine import Machine, machine_for
from afpsim.mandrel import SDuct


@pytest.fixture(scope="session")
def cfg() -> Config:
    return Config()


@pytest.fixture(scope="session")
def machine() -> Machine:
    return machine_for(Config())


@pytest.fixture(scope="session")
def duct(cfg: Config) -> SDuct:
    return SDuct.from_config(cfg.mandrel)
