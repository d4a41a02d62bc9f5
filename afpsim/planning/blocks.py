"""Row blocks of a (pose x angle) grid, run on every core.

The manifold and the node costs are computed in blocks of poses small enough
for every temporary to stay in cache; numpy releases the GIL inside its loops,
so the blocks run on a thread pool.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

BLOCK_ELEMENTS = 32_768
"""Grid points (poses x angles) per block: the float64 temporaries of a block stay in L2 cache."""

MAX_WORKERS = 8


def over_row_blocks(n_rows: int, row_length: int, fn: Callable[[int, int], None]) -> None:
    """Call ``fn(a, b)`` for consecutive row ranges ``[a, b)`` covering ``n_rows`` rows.

    Each block holds about :data:`BLOCK_ELEMENTS` grid points (rows of
    ``row_length``). Runs serially when there are too few blocks to share
    out; ``fn`` must write disjoint outputs per block.
    """
    rows = max(1, BLOCK_ELEMENTS // max(row_length, 1))
    starts = range(0, n_rows, rows)

    def block(a: int) -> None:
        fn(a, min(a + rows, n_rows))

    workers = min(os.cpu_count() or 1, MAX_WORKERS)
    if workers == 1 or len(starts) < 2 * workers:
        for a in starts:
            block(a)
        return
    with ThreadPoolExecutor(workers) as pool:
        list(pool.map(block, starts))
