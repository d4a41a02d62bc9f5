"""Run the suite: every course with every planner, in one process, on the same course object.

Each planner is called through :mod:`afpsim.planning.registry`; all plans go
through the same time parameterization (:func:`afpsim.planning.planner.parameterize`,
called inside each planner) and are judged by one yardstick
(:func:`afpsim.app.bench.records.path_metrics`).
"""

from __future__ import annotations

import dataclasses
import gc
import sys
import time
import warnings
from collections.abc import Callable
from importlib import import_module
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from afpsim.app.bench import report
from afpsim.app.bench import suite as suite_mod
from afpsim.app.bench.records import (
    SIM_FIELDS,
    BenchRecord,
    CaseInfo,
    LadderDetails,
    MinkDetails,
    SimFields,
    path_metrics,
    to_json,
)
from afpsim.config import Config
from afpsim.contracts import BENCH_FIGURE, BENCH_JSON, BENCH_MARKDOWN, JOINT_NAMES
from afpsim.errors import AfpsimError, InfeasiblePathError
from afpsim.files import OutputDir, write_json, write_text
from afpsim.machine import Machine, machine_for
from afpsim.output.bench_figure import plot_bench
from afpsim.paths import Course, SteeringRadiusWarning, course_for
from afpsim.planning.ladder import LadderMetrics
from afpsim.planning.metrics import MinkMetrics, PlanMetrics
from afpsim.planning.planner import Plan, plan_course, with_analysis
from afpsim.planning.registry import METHODS, plan_with

Simulator = Callable[[Config, Machine, Any, Plan], dict[str, Any]]
"""A simulation step: ``(cfg, machine, model, plan) -> {field in SIM_FIELDS: value}``."""

REPEAT_BUDGET_S = 2.0
"""A method's timed repeats stop once they have taken this long (the slow baselines run once)."""

MINK_METHODS = ("mink", "mink-multistart", "mink-seeded")


def find_simulator() -> tuple[Simulator | None, str]:
    """The simulation step of :mod:`afpsim.sim.simulate`, or None and why not."""
    try:
        module = import_module("afpsim.sim.simulate")
    except ImportError as exc:
        return None, f"skipped: afpsim.sim.simulate is not importable ({exc})"
    sim, metrics = getattr(module, "simulate", None), getattr(module, "sim_metrics", None)
    if not (callable(sim) and callable(metrics)):
        return None, "skipped: afpsim.sim.simulate has no simulate() and sim_metrics()"

    def run(cfg: Config, machine: Machine, model: Any, plan: Plan) -> dict[str, Any]:
        from afpsim.sim.course_errors import measure_against_course  # errors against the course (DESIGN.md 5)

        m = metrics(measure_against_course(sim(model, machine, plan.trajectory, cfg), plan.course))
        return {
            "sim_max_in_plane_err_mm": m.get("max_in_plane_err_mm"),
            "sim_rms_in_plane_err_mm": m.get("rms_in_plane_err_mm"),
            "sim_max_normal_offset_mm": m.get("max_normal_offset_mm"),
            "sim_max_orientation_err_deg": m.get("max_orientation_err_deg"),
            "sim_mean_force_n": (m.get("force_n") or {}).get("mean"),
            "sim_unplanned_contacts": (m.get("unplanned_contacts") or {}).get("count"),
        }

    return run, "afpsim.sim.simulate (MuJoCo, course phase)"


def _timed(run: Callable[[], Plan], repeats: int, rec: BenchRecord) -> tuple[Plan | None, str | None]:
    """Call a (deterministic) planner up to ``repeats`` times; record the best wall time and planner work.

    Planner work is the wall time less the shared time parameterization (``timings['timing_s']``).
    The manifold planner is called without its report analysis (``plan_course(analysis=False)``: the
    manifold map, tightest pose and topology of report.json and the figures, which the route does not
    need and no other method makes); :func:`run_method` adds it after the timed calls.
    """
    plan: Plan | None = None
    error: str | None = None
    works: list[float] = []
    t_all = time.perf_counter()
    for _ in range(repeats):
        gc.collect()
        t0 = time.perf_counter()
        try:
            plan = run()
        except InfeasiblePathError as exc:
            plan, error = None, exc.summary
            rec.failure_blockers = list(exc.blockers)
            rec.failure_interval_m = list(exc.interval_m) if exc.interval_m else None
        wall = time.perf_counter() - t0
        rec.plan_times_s.append(wall)
        if plan is not None:
            t = _timings(plan)
            works.append(wall - t.get("timing_s", 0.0))
        if time.perf_counter() - t_all > REPEAT_BUDGET_S:
            break
    rec.plan_time_s = min(rec.plan_times_s)
    rec.planner_work_s = min(works) if works else None
    return plan, error


def _timings(plan: Plan) -> dict[str, float]:
    """The stage timings every planner's metrics carry (the plain path metrics of a plan file have none)."""
    timings: dict[str, float] = getattr(plan.metrics, "timings", {})
    return dict(timings)


def _mink_details(m: MinkMetrics, build_s: float) -> MinkDetails:
    it = m.iterations
    return MinkDetails(
        iterations_mean=it["mean"],
        iterations_max=int(it["max"]),
        iterations_first_pose=int(it["first_pose"]),
        non_converged_poses=m.non_converged_poses,
        stalled_poses=m.stalled_poses,
        capped_poses=m.capped_poses,
        non_converged_intervals_m=m.non_converged_intervals_m,
        pressed_at_first_failure=m.pressed_at_first_failure,
        speed_bound_at_first_failure=m.speed_bound_at_first_failure,
        soft_steps=m.soft_steps,
        mink_failure=m.failure,
        model_build_s=build_s,
        seeds=m.seeds,
    )


def _ladder_details(m: LadderMetrics) -> LadderDetails:
    return LadderDetails(
        ladder_psi_samples=m.psi_samples,
        ladder_dp_stages=m.dp_stages,
        ladder_nodes_per_stage=m.nodes_per_stage,
        ladder_ik_solves=m.ik_solves,
        ladder_edges=m.edges,
        ladder_extrapolated=m.extrapolated,
    )


def run_method(
    method: str,
    cfg: Config,
    machine: Machine,
    course: Course,
    case: CaseInfo,
    model: tuple[Any, float],
    repeats: int,
    seed: NDArray[np.float64] | None,
) -> tuple[BenchRecord, Plan | None]:
    """Plan one course with one method and fill its record (metrics, success, failure)."""
    rec = BenchRecord(case, method)
    if method == "mink-seeded" and seed is None:
        rec.failure = "no manifold route to take the start from"
        return rec, None
    options: dict[str, Any] = {"model": model[0], "strict": False, "seed": seed}
    if method == "manifold":
        plan, error = _timed(lambda: plan_course(cfg, machine, course, analysis=False), repeats, rec)
        plan = with_analysis(cfg, machine, plan) if plan is not None else None  # report.json's, untimed
    else:
        plan, error = _timed(lambda: plan_with(method, cfg, machine, course, **options), repeats, rec)
    if plan is None:
        rec.failure = f"infeasible: {error}"
        return rec, None
    m = plan.metrics
    rec.timings = _timings(plan)
    if isinstance(m, MinkMetrics):
        rec.ik_time_s = m.timings["track_s"]
        rec.mink = _mink_details(m, model[1])
    else:
        rec.ik_time_s = rec.planner_work_s
    if isinstance(m, PlanMetrics):
        rec.route_branch_switches = m.branch_switches
    if isinstance(m, LadderMetrics):
        rec.ladder = _ladder_details(m)
    rec.metrics = path_metrics(machine, course, plan.q)
    rec.layup_time_s = float(plan.trajectory.duration)
    vel = m.max_velocity_fraction
    rec.max_velocity_fraction = max(vel.values()) if vel else None
    rec.plan_time_per_pose_ms = rec.plan_time_s / course.n_samples * 1e3
    failed = []
    if rec.mink is not None and rec.mink.non_converged_poses:
        mk = rec.mink
        failed.append(
            f"did not converge at {mk.non_converged_poses} poses ({mk.stalled_poses} stalled, "
            f"{mk.capped_poses} at the iteration cap)"
        )
    if rec.metrics.limit_violations:
        failed.append(f"left the limits at {rec.metrics.limit_violations} poses")
    rec.failure = "; ".join(failed) or None
    rec.success = rec.failure is None
    return rec, plan


def _joints_at(machine: Machine, q: NDArray[np.float64], pressed: list[str]) -> dict[str, float]:
    """Values of the pressed joints in ``q`` ``(7,)``, in deg for revolute and m for prismatic joints."""
    out = {}
    for p in pressed:
        name = p.split()[0]
        j = JOINT_NAMES.index(name)
        out[name] = float(np.degrees(q[j])) if machine.joints[j].revolute else float(q[j])
    return out


def _where_mink_lost(mk: BenchRecord, course: Course, machine: Machine, man: Plan, plan: Plan) -> None:
    """Both plans' pressed joints where mink first lost the course."""
    m = mk.mink
    if m is None or not m.non_converged_intervals_m:
        return
    i0 = int(np.searchsorted(course.arc_length, m.non_converged_intervals_m[0][0] - 1e-12))
    i0 = min(i0, course.n_samples - 1)
    mk.mink = dataclasses.replace(
        m,
        first_failure_index=i0,
        manifold_at_first_failure=_joints_at(machine, man.q[i0], m.pressed_at_first_failure),
        mink_at_first_failure=_joints_at(machine, plan.q[i0], m.pressed_at_first_failure),
    )


def _warm_up(base: Config) -> None:
    """Run the planners once on a short course so imports and first-call costs stay out of the timings."""
    case = suite_mod.make_case(base.course, 3.0, 0.0, 0.0, s0_m=0.5, trim_end_m=base.mandrel.base_length_m * 3 - 0.55)
    cfg = case.config(base)
    machine = machine_for(cfg)
    course = course_for(cfg)
    for method in ("manifold", "mink", "ladder"):
        plan_with(method, cfg, machine, course, strict=False)


def _simulate(
    rec: BenchRecord, simulator: Simulator | None, cfg: Config, machine: Machine, model: Any, plan: Any
) -> None:
    if simulator is None or plan is None or not rec.success:
        return
    try:
        rec.sim = SimFields(**{k: v for k, v in simulator(cfg, machine, model, plan).items() if k in SIM_FIELDS})
        rec.simulated = True
    except AfpsimError as exc:
        rec.sim_failure = str(exc).splitlines()[0]


def bench_case(
    case: suite_mod.BenchCase,
    cfg: Config,
    models: dict[tuple[float, bool], tuple[Any, float]],
    repeats: int,
    simulator: Simulator | None,
    methods: tuple[str, ...] = METHODS,
) -> list[BenchRecord]:
    """Every method on one course of the suite."""
    from afpsim.scene import build_model

    ccfg = case.config(cfg)
    machine = machine_for(ccfg)
    course = course_for(ccfg)
    key = (case.scale, case.continuous_mandrel)
    if key not in models:
        t0 = time.perf_counter()
        models[key] = (build_model(ccfg, machine)[0], time.perf_counter() - t0)
    c = case.course
    info = CaseInfo(
        case.name,
        c.alpha_deg,
        c.phi0_deg,
        c.s0_m,
        c.turns,
        case.scale,
        case.continuous_mandrel,
        int(course.n_samples),
        float(course.length_m),
    )
    records: list[BenchRecord] = []
    plans: dict[str, Plan | None] = {}
    for method in methods:
        man = plans.get("manifold")
        seed = man.q[0] if man is not None else None
        rec, plan = run_method(method, ccfg, machine, course, info, models[key], repeats, seed)
        _simulate(rec, simulator, ccfg, machine, models[key][0], plan)
        if method in MINK_METHODS and man is not None and plan is not None:
            _where_mink_lost(rec, course, machine, man, plan)
        records.append(rec)
        plans[method] = plan
    by = {r.method: r for r in records}
    if "manifold" in by and "mink" in by:
        ratio = by["mink"].plan_time_s / by["manifold"].plan_time_s if by["manifold"].plan_time_s > 0 else None
        mink_work = by["mink"].planner_work_s
        for rec in records:
            rec.plan_time_ratio_mink_over_manifold = ratio
            if mink_work is not None and rec.planner_work_s:
                rec.planner_work_ratio_mink_over_method = mink_work / rec.planner_work_s
    return records


def run_bench(
    cfg: Config,
    out_dir: str | Path,
    *,
    quick: bool = False,
    quiet: bool = True,
    simulate: bool | Simulator = False,
    repeats: int | None = None,
    cases: list[suite_mod.BenchCase] | None = None,
) -> list[dict[str, Any]]:
    """Plan every course of the suite with every method; write bench.json, bench.md, bench.png.

    Args:
        cfg: Base configuration; each case replaces the mandrel scale, the
            machine's continuous-mandrel option and the course.
        out_dir: Output folder.
        quick: The tiny suite the tests run.
        quiet: No progress lines on stderr.
        simulate: Also simulate every successful plan: ``True`` uses
            :func:`find_simulator`, or pass a :data:`Simulator`.
        repeats: Timed runs of each planner per course, the best is the plan
            time (default 3, 1 for ``quick``); a method stops repeating after
            :data:`REPEAT_BUDGET_S`.
        cases: The courses (default: :func:`afpsim.app.bench.suite.suite`).

    Returns:
        The records written to ``bench.json``.
    """
    simulator: Simulator | None = None
    sim_note = "not requested"
    if callable(simulate):
        simulator, sim_note = simulate, "caller's simulator"
    elif simulate:
        simulator, sim_note = find_simulator()
    cases = cases if cases is not None else suite_mod.suite(cfg, quick)
    repeats = repeats if repeats is not None else (1 if quick else 3)
    if repeats < 1:
        raise ValueError(f"repeats = {repeats} must be >= 1")
    info = suite_mod.machine_info()
    records: list[BenchRecord] = []
    models: dict[tuple[float, bool], tuple[Any, float]] = {}
    t_bench = time.perf_counter()
    with warnings.catch_warnings():
        # steering-radius warnings are a property of the course, the same for every method
        warnings.simplefilter("ignore", SteeringRadiusWarning)
        _warm_up(cfg)
        for n, case in enumerate(cases, start=1):
            recs = bench_case(case, cfg, models, repeats, simulator)
            records += recs
            if not quiet:
                line = ", ".join(f"{r.method} {'ok' if r.success else 'FAIL'} {r.plan_time_s:.2f} s" for r in recs)
                print(f"[{n}/{len(cases)}] {case.name}: {line}", file=sys.stderr, flush=True)
    info["bench_wall_s"] = time.perf_counter() - t_bench
    info["load_average_end"] = suite_mod.load_average()
    info["repeats"] = repeats
    info["simulation"] = sim_note
    out = [to_json(r) for r in records]
    with OutputDir(out_dir) as folder:
        write_json(folder.path(BENCH_JSON), out)
        write_text(folder.path(BENCH_MARKDOWN), report.bench_markdown(out, info, quick))
        plot_bench(out, folder.path(BENCH_FIGURE))
    return out
