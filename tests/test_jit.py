"""The compiled loops where numba cannot write a cache: afpsim still imports and computes (compiled per process)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

_NO_LOCATOR = """
class Nowhere:
    @classmethod
    def from_function(cls, py_func, py_file):
        return None  # as numba's locators do when no cache directory is writable
"""

_USE = """
import numpy as np
import numba.core.caching as caching
from afpsim import distance_kernel
from afpsim.planning import dp_kernel, pace_kernel
assert distance_kernel.distance._cache.__class__ is caching.NullCache  # not cached
shape = np.array([1.0, 0.1, 0.2, 0.15, 0.0, 0.05, 0.15, 0.0, -0.05, 0.2])
out, axle = np.empty(2), np.array([0.6, 0.7, 0.05, 0.0])
distance_kernel.distance(shape, axle, np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 0.0]]), out)
print(out[0] > 0.0 > out[1])
"""


def test_the_compiled_loops_work_where_no_cache_can_be_written(tmp_path: Path) -> None:
    """numba raises at import when no cache location is writable (a read-only install, no writable home);
    afpsim._jit then compiles per process instead. Simulated with a cache locator that never locates."""
    (tmp_path / "nowhere.py").write_text(_NO_LOCATOR)
    env = dict(os.environ, NUMBA_CACHE_LOCATOR_CLASSES="nowhere.Nowhere")
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), env.get("PYTHONPATH", "")])
    res = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(_USE)], env=env, capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip() == "True"
