"""numba's ``njit`` as afpsim's compiled loops use it (cached where it can be, else per process), and their inputs.

``cache=True`` keeps the machine code beside the module, or in numba's user
cache where the package is read-only; where neither is writable (a read-only
install and no writable home) numba refuses to cache at import, so the loop is
compiled in each process instead (a few seconds once per process) rather than
making afpsim unimportable.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np
from numba import njit
from numpy.typing import NDArray

F = TypeVar("F", bound=Callable[..., Any])


def compiled(fn: F) -> F:
    """``fn`` compiled by numba (no Python objects, the GIL released), cached when a cache can be written."""
    try:
        return cast(F, njit(cache=True, nogil=True)(fn))
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return cast(F, njit(cache=False, nogil=True)(fn))


def plain(a: NDArray[np.generic], dtype: type | None = None) -> NDArray[np.generic]:
    """``a`` C-contiguous and writable, as ``dtype`` if given (a copy only where it is not): what a compiled
    function is handed, so that it is compiled once (numba types read-only and strided arrays apart)."""
    return np.require(a, dtype, ["C", "W"])
