"""The manifold planner: course -> self-motion manifold -> global route -> smooth plan.

``plan_course`` is a pure function (configuration in, :class:`Plan` out) so a
batch of courses can run on a process pool:

1. the desired course (tool poses in M) from :mod:`afpsim.paths`;
2. the closed-form self-motion manifold of every pose over M mandrel angles
   (:mod:`afpsim.planning.manifold`) and its node penalties;
3. the banded dynamic program for the globally cheapest feasible route
   (:mod:`afpsim.planning.search`: coarse to fine by default, the nodes
   streamed by blocks of stages; the cost of :mod:`afpsim.planning.selection`
   plus a time term);
4. refinement: a smooth psi(s) inside the corridor the route found, joints
   recomputed exactly from the closed form (so the planned tool pose is exact
   whatever psi(s) is), then psi(s) reshaped for a shorter lay-up under the
   acceleration limits too (:mod:`afpsim.planning.pace`; kept only where the
   time parameterization confirms it);
5. time parameterization under the joint limits with the lay-up speed as the
   cap on ds/dt (:mod:`afpsim.planning.timing`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from afpsim.budgets import Budget, check_scaling
from afpsim.config import Config
from afpsim.contracts import TRAJECTORY_HEADER
from afpsim.files import jsonable, write_csv
from afpsim.machine import Machine, machine_for
from afpsim.paths import Course, course_for
from afpsim.planning.clearance import ClearancePlan, RouteClearance
from afpsim.planning.diagnose import diagnose
from afpsim.planning.manifold import N_SLOTS, TWO_PI, closed_form
from afpsim.planning.maps import (
    MAP_CELLS,
    MAP_ROWS,
    ManifoldMap,
    NodeMap,
    PoseManifold,
    feasible_share,
    manifold_map,
    map_index,
    map_topology,
    pose_manifold,
    pose_manifold_of,
    psi_grid,
    tightest_pose,
    tightest_pose_manifold,
)
from afpsim.planning.metrics import (
    MinkMetrics,
    PlanMetrics,
    TightestPose,
    TimedPathMetrics,
    course_poses,
    path_metrics,
    per_joint,
)
from afpsim.planning.pace import faster_route
from afpsim.planning.refine import BranchPath, dp_stages, refine, route_q, sample_branch, take_poses
from afpsim.planning.search import Found, Grid, Problem, coarse_to_fine, estimate, full_search, levels
from afpsim.planning.selection import CostWeights, Route, band_width, node_costs
from afpsim.planning.timing import Trajectory, time_parameterize
from afpsim.planning.topology import CourseTopology

__all__ = [
    "MAP_CELLS",
    "MAP_ROWS",
    "ManifoldMap",
    "NodeMap",
    "Plan",
    "PoseManifold",
    "course_poses",
    "dp_stages",
    "feasible_share",
    "manifold_map",
    "map_topology",
    "parameterize",
    "plan_course",
    "plan_metrics",
    "pose_manifold",
    "pose_manifold_of",
    "psi_grid",
    "refine",
    "route_q",
    "take_poses",
    "tightest_pose",
    "tightest_pose_manifold",
    "with_analysis",
    "write_trajectory_csv",
]
"""The planner's API; the maps and the refinement live in :mod:`~afpsim.planning.maps` and
:mod:`~afpsim.planning.refine` and are re-exported here."""

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Plan:
    """A planned course.

    Attributes:
        course: The desired course.
        q: Joint vector at every course sample (exact closed form), ``(N, 7)``.
        sin_theta6: Distance to the wrist singularity at every sample, ``(N,)``.
        route: The DP route on the (pose x psi) grid (None for a numerical plan).
        route_index: The course samples the DP stages sit on, ``(n_stages,)``.
        psi_grid: The mandrel-angle grid [rad], ``(M,)`` (None for a numerical plan).
        trajectory: The time parameterization.
        metrics: What the plan is judged by (:class:`PlanMetrics`, :class:`MinkMetrics`, or
            another planner's :class:`TimedPathMetrics`, e.g. the ladder's).
        manifold_map: The course's manifold map for figures (None for a numerical plan).
        tightest: The manifold of the tightest pose, for the Fig. 4 panels.
        topology: Disjoint feasible self-motion components per pose (None for a numerical plan).
        clearance: Machine-part clearance along the plan and the blocked nodes (None for a numerical plan).
    """

    course: Course
    q: FloatArray
    sin_theta6: FloatArray
    route: Route | None
    route_index: NDArray[np.int64] | None
    psi_grid: FloatArray | None
    trajectory: Trajectory
    metrics: PlanMetrics | MinkMetrics | TimedPathMetrics
    manifold_map: ManifoldMap | None = None
    tightest: PoseManifold | None = None
    topology: CourseTopology | None = None
    clearance: RouteClearance | None = None

    @property
    def report(self) -> dict[str, Any]:
        """The metrics as JSON data (``report.json`` ``plan``)."""
        out: dict[str, Any] = jsonable(self.metrics)
        return out


def cost_weights(cfg: Config, machine: Machine) -> CostWeights:
    """The route cost of a configuration."""
    p = cfg.plan
    return CostWeights(
        machine.cost_weights, p.margin_weight, p.margin_threshold, p.singularity_weight, p.singularity_threshold
    )


def step_times(course: Course, layup_speed: float) -> FloatArray:
    """Time between consecutive samples at lay-up speed [s], ``(N - 1,)``."""
    out: FloatArray = np.diff(course.arc_length) / layup_speed
    return out


def search_problem(cfg: Config, machine: Machine) -> Problem:
    """The route search's weights and limits for a configuration."""
    return Problem(
        closed_form(machine),
        cost_weights(cfg, machine),
        machine.velocity_limits,
        machine.cost_weights,
        cfg.plan.time_weight,
        cfg.plan.min_sin_theta6,
        not machine.joints[0].limited,
    )


def plan_course(
    cfg: Config, machine: Machine | None = None, course: Course | None = None, *, analysis: bool = True
) -> Plan:
    """Plan one course with the parameterized self-motion manifold.

    Args:
        cfg: Validated configuration.
        machine: The cell; default: the one ``cfg`` names.
        course: The desired course; default: generated from ``cfg``.
        analysis: Also the report's analysis of the course's manifold (:func:`with_analysis`: the
            manifold map, the tightest pose, the topology), which the route does not need; without
            it the plan's map fields are None and its metrics' map fields empty.

    Raises:
        ConfigError: the search would exceed ``plan.memory_budget_gb`` or
            ``plan.time_budget_s`` (estimated before it starts).
        InfeasiblePathError: no route meets the limits; the message names the
            arc-length interval and the joint that blocks it.
    """
    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    machine = machine or machine_for(cfg)
    if course is None:
        t0 = time.perf_counter()
        course = course_for(cfg)
        timings["course_s"] = time.perf_counter() - t0
    check_budget(cfg, machine, course)
    T = course_poses(course)
    problem = search_problem(cfg, machine)
    grid = psi_grid(cfg.plan.psi_samples)

    t0 = time.perf_counter()
    guard = ClearancePlan(cfg, machine, course, T, grid)  # refuses a pose where the head hits the part
    timings["clearance_s"] = time.perf_counter() - t0
    C = problem.ik.coefficients(T)  # the closed form's per-pose coefficients: the search's and the refinement's

    def route_on(every_sample: bool) -> tuple[Route | None, NDArray[np.int64], Refined | None, Timed | None]:
        """The route, its stages, the refined path and, where the pace check made it, the path's trajectory."""
        t0 = time.perf_counter()
        route, stages = search_route(cfg, machine, course, problem, T, every_sample, guard, C)
        timings["dp_s"] = timings.get("dp_s", 0.0) + time.perf_counter() - t0
        if route is None:
            return None, stages, None, None
        t0 = time.perf_counter()
        q_route = route_q(problem.ik, T[stages], route.psi(grid), route.slot)
        path = BranchPath.of(problem.ik, machine, T, sample_branch(route, stages, len(T)), np.zeros(len(T)), C)
        p = cfg.plan
        refined = refine(
            problem.ik, T, course, stages, route, q_route, p.smoothing_m, machine, p.min_sin_theta6, path=path
        )
        timings["refine_s"] = timings.get("refine_s", 0.0) + time.perf_counter() - t0
        if refined is not None and p.pace_iterations > 0 and p.time_weight > 0.0:
            t0 = time.perf_counter()
            paced = faster_route(cfg, machine, course, path, refined, guard)
            timings["pace_s"] = timings.get("pace_s", 0.0) + time.perf_counter() - t0
            if paced is not refined:
                refined, timed = _faster(cfg, machine, course, refined, paced, timings)
                return route, stages, refined, timed
        return route, stages, refined, None

    # Spaced stages keep the mandrel's speed quantum small; should the joints between
    # them leave the limits, every sample becomes a stage (feasible wherever the DP is).
    for every_sample in (False, True):
        route, stages, refined, timed = route_on(every_sample)
        if route is None or refined is not None:
            break
    if route is None or refined is None:
        check_diagnosis_budget(cfg, course)
        sol, feasible = pose_manifold(cfg, machine, T)
        node = node_costs(sol, feasible, problem.cost)
        dt = step_times(course, cfg.process.layup_speed_m_s)
        raise diagnose(cfg, machine, course, sol, feasible, node, dt, problem.continuous)
    q, sin6 = refined

    # the one shared time parameterization (the pace check's of the kept path, where it made one)
    traj, timings["timing_s"] = timed if timed is not None else _timed(cfg, machine, course, q)
    timings["total_s"] = time.perf_counter() - t_start

    t0 = time.perf_counter()
    clearance = guard.along(q)
    timings["clearance_s"] += time.perf_counter() - t0
    metrics = plan_metrics(cfg, machine, course, None, route, stages, grid, q, traj, problem.cost, timings)
    if clearance is not None:
        metrics = dataclasses.replace(metrics, clearance=clearance.report())
    plan = Plan(course, q, sin6, route, stages, grid, traj, metrics, clearance=clearance)
    return with_analysis(cfg, machine, plan) if analysis else plan


Refined = tuple[FloatArray, FloatArray]
"""A refined path: joints ``(N, 7)`` and ``|sin theta6|`` ``(N,)``."""
Timed = tuple[Trajectory, float]
"""A trajectory and the seconds its time parameterization took."""


def _timed(cfg: Config, machine: Machine, course: Course, q: FloatArray) -> Timed:
    t0 = time.perf_counter()
    traj = parameterize(cfg, machine, course, q)
    return traj, time.perf_counter() - t0


def _faster(
    cfg: Config, machine: Machine, course: Course, refined: Refined, paced: Refined, timings: dict[str, float]
) -> tuple[Refined, Timed]:
    """The paced path if its exact lay-up (:func:`parameterize`) is shorter than the refined one's, else the
    refined, and its trajectory.

    The pace refinement accepts a change on its estimate, which can rank two close paths wrongly; the time
    parameterization decides. The kept path's trajectory is the plan's (its time the shared ``timing_s``);
    the other's time is the check's, counted in ``pace_s``.
    """
    both = [_timed(cfg, machine, course, path[0]) for path in (refined, paced)]
    keep = 1 if both[1][0].duration < both[0][0].duration else 0
    timings["pace_s"] = timings.get("pace_s", 0.0) + both[1 - keep][1]
    return (refined, paced)[keep], both[keep]


def with_analysis(cfg: Config, machine: Machine, plan: Plan) -> Plan:
    """A manifold plan with the report's analysis of its course: manifold map, tightest pose, topology.

    What ``report.json`` and the figures show and the route does not need: the
    node map of (at most :data:`MAP_ROWS`) course samples on the coarse grid,
    the manifold of its tightest pose on the full grid, and the disjoint
    feasible components of every pose (eq. 4). Its times go to the metrics'
    ``timings`` (``manifold_s``, ``topology_s``).
    """
    assert isinstance(plan.metrics, PlanMetrics) and plan.psi_grid is not None
    course, timings = plan.course, dict(plan.metrics.timings)
    T = course_poses(course)
    problem = search_problem(cfg, machine)
    t0 = time.perf_counter()
    node_map = manifold_map(cfg, problem, T)
    timings["manifold_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    topology = map_topology(cfg, problem, T, course, problem.continuous)
    timings["topology_s"] = time.perf_counter() - t0
    metrics = dataclasses.replace(plan.metrics, **_map_fields(node_map, course), timings=timings)
    metrics = dataclasses.replace(metrics, topology=topology.report())
    tight = metrics.tightest_pose.index
    one, one_feasible = pose_manifold(cfg, machine, T[tight : tight + 1])
    return dataclasses.replace(
        plan,
        metrics=metrics,
        manifold_map=ManifoldMap(course.arc_length[node_map.index], node_map.psi, node_map.cost.astype(np.float32)),
        tightest=PoseManifold(tight, float(course.arc_length[tight]), plan.psi_grid, one, one_feasible),
        topology=topology,
    )


def _map_fields(node_map: NodeMap | None, course: Course) -> dict[str, Any]:
    """The metrics that come from the node map (empty without one)."""
    if node_map is None:
        return {"feasible_share_per_slot": [], "branches_feasible": 0, "tightest_pose": TightestPose(-1, math.nan, 0.0)}
    width = feasible_share(node_map.feasible)
    tight_row = int(np.argmin(width))
    tight = int(node_map.index[tight_row])
    slot_share = node_map.feasible.mean(axis=(1, 2))
    return {
        "feasible_share_per_slot": [float(v) for v in slot_share],
        "branches_feasible": int(sum(1 for b in range(2) if slot_share[3 * b : 3 * b + 3].sum() > 0)),
        "tightest_pose": TightestPose(tight, float(course.arc_length[tight]), float(width[tight_row])),
    }


def search_route(
    cfg: Config,
    machine: Machine,
    course: Course,
    problem: Problem,
    T: FloatArray,
    every_sample: bool,
    guard: ClearancePlan,
    C: FloatArray | None = None,
) -> tuple[Route | None, NDArray[np.int64]]:
    """The DP route (``plan.search``) with the clearance ``guard``'s penalty, and its stages' course samples.

    ``every_sample`` puts a stage on every sample of the finest level. The
    guard's penalty lives on the finest stages and grid; a coarser level reads
    it at the nearest finest stage and angle. ``C``: ``problem.ik.coefficients(T)`` if known.
    """
    M = cfg.plan.psi_samples
    final = _stages_of(cfg, machine, course, every_sample)(Grid(M))
    step = TWO_PI / M

    def dp(extra: FloatArray) -> Route | None:
        penalty = None
        if np.any(extra):
            table = extra[0]

            def penalty(samples: NDArray[np.int64], psi: FloatArray) -> FloatArray:
                rows = np.clip(np.searchsorted(final, samples), 0, final.size - 1)
                cols = np.rint((psi + math.pi) / step).astype(np.int64) % M
                out: FloatArray = table[rows[:, None], cols]
                return out

        return _search(cfg, machine, course, dataclasses.replace(problem, penalty=penalty), T, every_sample, C)

    return guard.route(final, dp), final


def _stages_of(
    cfg: Config, machine: Machine, course: Course, every_sample: bool
) -> Callable[[Grid], NDArray[np.int64]]:
    speed, v0, M = cfg.process.layup_speed_m_s, float(machine.velocity_limits[0]), cfg.plan.psi_samples

    def stages_of(grid: Grid) -> NDArray[np.int64]:
        if every_sample and grid.samples == M:
            return np.arange(course.n_samples)
        return dp_stages(course, grid.psi, v0, speed, cfg.plan.min_band, even_end=grid.samples != M)

    return stages_of


def _search(
    cfg: Config,
    machine: Machine,
    course: Course,
    problem: Problem,
    T: FloatArray,
    every_sample: bool,
    C: FloatArray | None = None,
) -> Route | None:
    """The DP route of ``plan.search``; a coarse-to-fine search that loses the route falls back to the full grid."""
    speed, M = cfg.process.layup_speed_m_s, cfg.plan.psi_samples
    stages_of = _stages_of(cfg, machine, course, every_sample)
    s = course.arc_length
    found: Found | None = None
    if cfg.plan.search == "coarse_to_fine":
        sizes = levels(M, cfg.plan.coarse_psi_samples)
        grid, stages, found = coarse_to_fine(problem, T, s, speed, sizes, stages_of, cfg.plan.search_window, C)
    if found is None:
        if cfg.plan.search != "full":
            check_budget(cfg, machine, course, "full")
        grid = Grid(M)
        stages = stages_of(grid)
        found = full_search(problem, T[stages], grid, np.diff(s[stages]) / speed, stages)
    if found is None:
        return None
    turns, j = np.divmod(found.j, M)
    return Route(j, found.slot, turns, found.cost)


DIAGNOSIS_BYTES_PER_NODE = 600.0
"""Peak memory of the diagnosis of an infeasible course per node of the whole grid (poses x ``plan.psi_samples``)
[bytes]: the manifold's 8 slots x 7 joints of float64 (448), the feasibility and node costs, and temporaries."""


def _refuse_over(cfg: Config, course: Course, cost: Callable[[float], tuple[float, float]], what: str) -> None:
    """Refuse the work ``cost(psi_samples)`` beyond the budgets (:mod:`afpsim.budgets`), naming the key that scales it.

    A course of ``course.turns`` turns is named by that key where fewer turns
    fit at the configured grid (the work grows with the course's samples), else
    ``plan.psi_samples``.
    """
    p = cfg.plan
    budget = Budget.of(cfg)
    detail = f"{what} on {course.n_samples} course samples"
    turns = cfg.course.turns
    if turns > 0.0 and not budget.fits(cost(p.psi_samples)):

        def per_turns(n: float) -> tuple[float, float]:
            m, t = cost(p.psi_samples)
            return m * n / turns, t * n / turns

        if budget.fits(per_turns(min(1.0, turns))):
            check_scaling("course.turns", turns, per_turns, budget, 0.0, integer=False, detail=detail)
    check_scaling("plan.psi_samples", p.psi_samples, cost, budget, 8, detail=detail)


def check_budget(cfg: Config, machine: Machine, course: Course, search: str | None = None) -> None:
    """Refuse, before any work, a search whose estimated memory or time exceeds the budgets.

    The budgets are :class:`afpsim.budgets.Budget`'s: ``plan.memory_budget_gb``
    (never beyond the machine's memory) and ``plan.time_budget_s``.

    Args:
        search: The search estimated (default ``plan.search``); ``full`` for the
            fallback when a coarse-to-fine search finds no route.

    Raises:
        BudgetError: naming ``plan.psi_samples`` (or ``course.turns``), the
            estimates, the budget and the largest value that fits.
    """
    p = cfg.plan

    def cost(samples: float) -> tuple[float, float]:
        grid = psi_grid(int(samples))
        v0, speed = float(machine.velocity_limits[0]), cfg.process.layup_speed_m_s
        stages = dp_stages(course, grid, v0, speed, p.min_band)
        dt = np.diff(course.arc_length[stages]) / speed
        band = min(band_width(float(grid[1] - grid[0]), dt, v0), int(samples) // 2) if len(stages) > 1 else 0
        return estimate(course.n_samples, len(stages), int(samples), band, search or p.search, p.search_window)

    what = (
        "for the search"
        if search in (None, p.search)
        else f"for the {search} search after the coarse one found no route"
    )
    _refuse_over(cfg, course, cost, what)


def check_diagnosis_budget(cfg: Config, course: Course) -> None:
    """Refuse the diagnosis of an infeasible course (the manifold on the whole grid) beyond the memory budget.

    Raises:
        BudgetError: as :func:`check_budget`, with the diagnosis's estimate.
    """
    _refuse_over(
        cfg,
        course,
        lambda samples: (course.n_samples * samples * DIAGNOSIS_BYTES_PER_NODE, 0.0),
        "for the diagnosis of the infeasible course (no route)",
    )


def parameterize(cfg: Config, machine: Machine, course: Course, q: FloatArray) -> Trajectory:
    """The one time parameterization both planners use: joint limits, lay-up speed cap."""
    return time_parameterize(
        course.arc_length,
        q,
        machine.velocity_limits,
        machine.acceleration_limits,
        cfg.process.layup_speed_m_s,
        limit_fraction=cfg.plan.limit_fraction,
    )


def plan_metrics(
    cfg: Config,
    machine: Machine,
    course: Course,
    node_map: NodeMap | None,
    route: Route,
    stages: NDArray[np.int64],
    grid: FloatArray,
    q: FloatArray,
    traj: Trajectory,
    weights: CostWeights,
    timings: dict[str, float],
    topology: CourseTopology | None = None,
) -> PlanMetrics:
    """Metrics of a manifold plan for ``report.json``; the feasible shares from the node map's grid (if given)."""
    timed = path_metrics(machine, course, q, traj, cfg.plan.control_rate_hz)
    return PlanMetrics(
        **{f: getattr(timed, f) for f in TimedPathMetrics.__dataclass_fields__},
        method="manifold",
        n_poses=int(course.n_samples),
        psi_samples=int(grid.size),
        dp_stages=int(len(stages)),
        dp_stride=int(stages[1] - stages[0]) if len(stages) > 1 else 1,
        band=band_width(
            float(grid[1] - grid[0]),
            np.diff(course.arc_length[stages]) / cfg.process.layup_speed_m_s,
            float(machine.velocity_limits[0]),
        ),
        slots=int(N_SLOTS),
        **_map_fields(node_map, course),
        route_branch="b=+1" if int(route.branch[0]) == 0 else "b=-1",
        branch_switches=int(np.count_nonzero(np.diff(route.branch))),
        route_cost=float(route.cost),
        cost_weights={
            "joint": per_joint(weights.joint),
            "margin": weights.margin,
            "margin_threshold": weights.margin_threshold,
            "singularity": weights.singularity,
            "singularity_threshold": weights.singularity_threshold,
        },
        timings=timings,
        search={
            "kind": cfg.plan.search,
            "levels": levels(grid.size, cfg.plan.coarse_psi_samples) if cfg.plan.search == "coarse_to_fine" else [],
            "window": cfg.plan.search_window,
            "time_weight": cfg.plan.time_weight,
            "map_psi_samples": int(levels(grid.size, cfg.plan.coarse_psi_samples)[0]),
            "map_rows": int(map_index(course.n_samples).size),
        },
        topology=topology.report() if topology is not None else None,
    )


def write_trajectory_csv(path: str | Path, traj: Trajectory, rate_hz: float) -> None:
    """``joint_trajectory.csv``: header ``t,mandrel,x,y,z,wrist1,wrist2,wrist3`` at the control rate."""
    t, q, _, _ = traj.sample_uniform(rate_hz)
    write_csv(path, TRAJECTORY_HEADER, np.column_stack([t, q]))
