"""Why a course cannot be planned: the interval, the blocking joints and a hint.

When the dynamic program finds no route, :func:`diagnose` relaxes one joint's
range (or velocity limit) at a time and reports which relaxation gets the
route furthest, as an :class:`~afpsim.errors.InfeasiblePathError` whose
fields (interval, samples, blockers, hint) callers read directly.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from afpsim.config import Config
from afpsim.contracts import JOINT_NAMES
from afpsim.errors import InfeasiblePathError
from afpsim.machine import Machine
from afpsim.paths import Course
from afpsim.planning.manifold import IKSolutions
from afpsim.planning.selection import band_width, reachable_until

FloatArray = NDArray[np.float64]


def feasible_nodes(sol: IKSolutions, feasible: NDArray[np.bool_], min_sin_theta6: float) -> NDArray[np.bool_]:
    """Joint-limit feasibility with the singularity floor applied, ``(N_SLOTS, N, M)``."""
    out: NDArray[np.bool_] = feasible & (sol.sin_theta6 >= min_sin_theta6)[None]
    return out


def infeasible(
    what: str, course: Course, i0: int, i1: int, blockers: list[str], cause: str, hint: str = ""
) -> InfeasiblePathError:
    """The error for course samples ``i0..i1``."""
    s = course.arc_length
    return InfeasiblePathError(
        what,
        interval_m=(float(s[i0]), float(s[min(i1, len(s) - 1)])),
        samples=(i0, i1),
        blockers=blockers,
        cause=cause,
        hint=hint,
    )


def _relaxed(sol: IKSolutions, j: int) -> IKSolutions:
    """The solutions with joint ``j``'s range lifted."""
    lo, hi = sol.lower.copy(), sol.upper.copy()
    lo[j], hi[j] = -math.inf, math.inf
    return dataclasses.replace(sol, lower=lo, upper=hi)


def _no_solution(cfg: Config, course: Course, sol: IKSolutions, empty: NDArray[np.bool_]) -> InfeasiblePathError:
    """Some poses have no feasible node at all: which joint's range frees them."""
    i0 = int(np.argmax(empty))
    i1 = i0
    while i1 + 1 < empty.size and empty[i1 + 1]:
        i1 += 1
    blockers = []
    for j in range(7):
        relaxed_sol = _relaxed(sol, j)
        relaxed = relaxed_sol.feasible()[:, i0 : i1 + 1]
        relaxed &= (sol.sin_theta6[i0 : i1 + 1] >= cfg.plan.min_sin_theta6)[None]
        if relaxed.any(axis=(0, 2)).all():
            blockers.append(JOINT_NAMES[j])
    cause = (
        f"the range of joint {' or '.join(repr(b) for b in blockers)} blocks it"
        if blockers
        else "no single joint's range frees it (outside the workspace or at the wrist singularity)"
    )
    return infeasible("no joint solution at any mandrel angle for", course, i0, i1, blockers, cause)


def diagnose(
    cfg: Config,
    machine: Machine,
    course: Course,
    sol: IKSolutions,
    feasible: NDArray[np.bool_],
    node: FloatArray,
    dt: FloatArray,
    continuous: bool,
) -> InfeasiblePathError:
    """Where the course cannot be followed and which joint blocks it."""
    empty = np.asarray(~feasible.any(axis=(0, 2)), dtype=bool)
    if empty.any():
        return _no_solution(cfg, course, sol, empty)
    dead = reachable_until(sol, node, dt, machine.velocity_limits, continuous)
    reach: dict[tuple[str, str], int] = {}
    for j, name in enumerate(JOINT_NAMES):
        relaxed_sol = _relaxed(sol, j)
        relaxed = feasible_nodes(relaxed_sol, relaxed_sol.feasible(), cfg.plan.min_sin_theta6)
        relaxed_node = np.where(relaxed, 0.0, np.inf)
        reach[(f"the range of joint {name!r}", name)] = reachable_until(
            relaxed_sol, relaxed_node, dt, machine.velocity_limits, continuous
        )
    for j, name in enumerate(JOINT_NAMES):
        v = machine.velocity_limits.copy()
        v[j] *= 10.0
        if band_width(float(sol.psi[1] - sol.psi[0]), dt, v[0]) < sol.psi.size // 2:
            reach[(f"the velocity limit of joint {name!r}", name)] = reachable_until(sol, node, dt, v, continuous)
    furthest = max(reach.values())
    blocking = [k for k, v in reach.items() if v == furthest and v > dead]
    hints = []
    if any(text == "the range of joint 'mandrel'" for text, _ in blocking):
        hints.append("set machine.continuous_mandrel = true")
    if any(text.startswith("the velocity limit") for text, _ in blocking):
        hints.append(f"lower process.layup_speed_m_s = {cfg.process.layup_speed_m_s:g}")
    what = " or ".join(text for text, _ in blocking) if blocking else "the joint ranges and velocity limits together"
    blockers = list(dict.fromkeys(name for _, name in blocking))
    return infeasible(
        "no feasible route beyond", course, max(dead - 1, 0), dead, blockers, f"{what} blocks it", "; ".join(hints)
    )
