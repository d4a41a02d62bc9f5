"""The planners by name: the one place ``manifold``, ``mink``, ... are dispatched.

Every planner is called as ``planner(cfg, machine=None, course=None, **options)``
and returns a :class:`afpsim.planning.planner.Plan`. Options a planner does
not use are ignored: ``model`` (the cell's MuJoCo model, built once by the
caller), ``strict`` (mink: raise when the course is not tracked) and
``seed`` (mink-seeded: the start configuration ``(7,)``).

The numerical planners import mink lazily, so the manifold planner works
without it.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib import import_module
from typing import Any

from afpsim.errors import ConfigError

PLANNERS: dict[str, tuple[str, str]] = {
    "manifold": ("afpsim.planning.planner", "plan_course"),
    "mink": ("afpsim.planning.baseline", "plan_course_mink"),
    "mink-multistart": ("afpsim.planning.multistart", "plan_course_mink_multistart"),
    "mink-seeded": ("afpsim.planning.multistart", "plan_course_mink_seeded"),
    "ladder": ("afpsim.planning.ladder", "plan_course_ladder"),
}
"""Planner name -> (module, function)."""

METHODS: tuple[str, ...] = tuple(PLANNERS)
"""Every planner name, the manifold planner first."""

Planner = Callable[..., Any]


def get_planner(name: str, *, key: str = "method") -> Planner:
    """The planner called ``name``.

    Raises:
        ConfigError: an unknown name (the message lists the valid ones), or
            the planner's dependency (mink) is not installed.
    """
    if name not in PLANNERS:
        raise ConfigError(f"{key} = {name!r} is not a planner; allowed: {', '.join(map(repr, METHODS))}")
    module, function = PLANNERS[name]
    try:
        planner: Planner = getattr(import_module(module), function)
    except ImportError as exc:
        raise ConfigError(f"{key} = {name!r} is not available: {exc}") from None
    return planner


def plan_with(name: str, cfg: Any, machine: Any = None, course: Any = None, **options: Any) -> Any:
    """Plan with the planner called ``name``; options as in the module docstring."""
    planner = get_planner(name)
    if name == "manifold":
        return planner(cfg, machine, course)
    return planner(cfg, machine, course, **options)
