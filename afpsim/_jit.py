"""numba's ``njit`` as afpsim's compiled loops use it: machine code cached where it can be, else per process.

``cache=True`` keeps the machine code beside the module, or in numba's user
cache where the package is read-only; where neither is writable (a read-only
install and no writable home) numba refuses to cache at import, so the loop is
compiled in each process instead (a few seconds once per process) rather than
making afpsim unimportable.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

from numba import njit

F = TypeVar("F", bound=Callable[..., Any])


def compiled(fn: F) -> F:
    """``fn`` compiled by numba (no Python objects, the GIL released), cached when a cache can be written."""
    try:
        return cast(F, njit(cache=True, nogil=True)(fn))
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return cast(F, njit(cache=False, nogil=True)(fn))
