"""Row blocks: every row exactly once, the same result serially and on threads."""

from __future__ import annotations

import numpy as np
import pytest

from afpsim.planning import blocks


@pytest.mark.parametrize(("n_rows", "row_length"), [(1, 10), (7, 100_000), (957, 720), (5000, 3)])
def test_blocks_cover_every_row_once(n_rows: int, row_length: int) -> None:
    hits = np.zeros(n_rows, dtype=int)
    spans: list[tuple[int, int]] = []

    def fn(a: int, b: int) -> None:
        spans.append((a, b))
        hits[a:b] += 1

    blocks.over_row_blocks(n_rows, row_length, fn)
    assert np.all(hits == 1)
    assert all(0 < (b - a) * row_length <= max(blocks.BLOCK_ELEMENTS, row_length) for a, b in spans)


def test_threads_and_serial_agree(monkeypatch: pytest.MonkeyPatch) -> None:
    x = np.random.default_rng(1).normal(size=(3000, 50))

    def run() -> np.ndarray:
        out = np.empty(x.shape)

        def fn(a: int, b: int) -> None:
            out[a:b] = np.sin(x[a:b]) * 2.0

        blocks.over_row_blocks(x.shape[0], x.shape[1], fn)
        return out

    threaded = run()
    monkeypatch.setattr(blocks.os, "cpu_count", lambda: 1)
    assert np.array_equal(threaded, run())
