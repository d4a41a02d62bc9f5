"""Shared fixtures: the default configuration, machine, mandrel and model."""

from __future__ import annotations

import pytest

from afpsim.config import Config
from afpsim.machine import Machine, load_machine
from afpsim.mandrel import SDuct


@pytest.fixture(scope="session")
def cfg() -> Config:
    return Config()


@pytest.fixture(scope="session")
def machine() -> Machine:
    return load_machine()


@pytest.fixture(scope="session")
def duct(cfg: Config) -> SDuct:
    return SDuct.from_config(cfg.mandrel)


@pytest.fixture(scope="session")
def default_book(cfg: Config) -> dict[int, tuple[object, object]]:
    """The default ply book built and analysed once (layup tests share it)."""
    from afpsim.layup import analyse_coverage, build_ply

    out = {}
    for i in range(len(cfg.part.plies_deg)):
        layout = build_ply(cfg, i)
        out[i] = (layout, analyse_coverage(cfg, layout))
    return out


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "slow: a test of more than ~10 s (still runs by default)")
