"""Runs of true samples and angle wrapping, against scalar references."""

from __future__ import annotations

import math

import numpy as np
import pytest

from afpsim.intervals import true_runs, wrap_angle


def _runs_reference(mask: list[bool]) -> list[tuple[int, int]]:
    runs, start = [], None
    for i, v in enumerate(mask):
        if v and start is None:
            start = i
        if not v and start is not None:
            runs.append((start, i - 1))
            start = None
    if start is not None:
        runs.append((start, len(mask) - 1))
    return runs


@pytest.mark.parametrize("seed", range(20))
def test_true_runs_match_a_scalar_scan(seed: int) -> None:
    mask = (np.random.default_rng(seed).random(int(seed) * 7 + 1) < 0.5).tolist()
    assert true_runs(mask) == _runs_reference(mask)


def test_true_runs_edge_cases() -> None:
    assert true_runs([]) == [] and true_runs([False, False]) == []
    assert true_runs([True]) == [(0, 0)] and true_runs([True, True, False, True]) == [(0, 1), (3, 3)]


def test_wrap_angle_is_in_range_and_equivalent() -> None:
    a = np.linspace(-20.0, 20.0, 4001)
    w = wrap_angle(a)
    assert np.all(w >= -math.pi) and np.all(w < math.pi)
    assert np.allclose(np.cos(w), np.cos(a)) and np.allclose(np.sin(w), np.sin(a))
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)
