"""Runs of true samples and angle wrapping: the two small helpers every layer needs."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray


def true_runs(mask: ArrayLike) -> list[tuple[int, int]]:
    """Index intervals ``(first, last)`` (both inclusive) where a 1-D ``mask`` is true, in order."""
    flags = np.concatenate([[0], np.asarray(mask, dtype=bool).astype(np.int8), [0]])
    edges = np.diff(flags)
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1) - 1
    return [(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


def wrap_angle(angle: ArrayLike) -> NDArray[np.float64]:
    """Angles [rad] wrapped to [-pi, pi)."""
    out: NDArray[np.float64] = (np.asarray(angle, dtype=float) + math.pi) % (2.0 * math.pi) - math.pi
    return out
