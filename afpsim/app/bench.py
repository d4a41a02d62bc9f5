"""``afpsim bench``: the parameterized self-motion manifold against mink differential IK.

Every course of a suite is planned by both methods in one process, one after
the other, on the same course object and the same machine, and both plans go
through the same time parameterization (:func:`afpsim.planning.timing.time_parameterize`,
called inside each planner). Both are judged by one yardstick: the analytic
forward kinematics (:func:`afpsim.kinematics.T_mandrel_tcp`) of the planned
joints against the desired poses, and the machine file's joint ranges.

Outputs (all or nothing, through :class:`afpsim.files.OutputDir`):

- ``bench.json``: one record per (course, method), ``method`` ``manifold`` or
  ``mink``, with ``course, method, success, plan_time_s, max_pos_err_mm,
  max_ang_err_deg, limit_violations, layup_time_s`` and more;
- ``bench.md``: the table, the machine it ran on, the suite's rationale, the
  targets met or missed, and a diagnosis of every course where a method fails
  or does worse;
- ``bench.png``: plan time, pose error and lay-up time per course and method.
"""

from __future__ import annotations

import dataclasses
import gc
import math
import os
import platform
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from importlib import import_module, metadata
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from afpsim.config import Config, CourseConfig
from afpsim.contracts import BENCH_FIGURE, BENCH_JSON, BENCH_MARKDOWN, JOINT_NAMES
from afpsim.errors import AfpsimError, InfeasiblePathError
from afpsim.files import OutputDir, atomic_path, write_json, write_text
from afpsim.machine import Machine, machine_for
from afpsim.paths import Course, SteeringRadiusWarning, course_for
from afpsim.planning.baseline import LIMIT_TOLERANCE, plan_course_mink
from afpsim.planning.metrics import joint_path_metrics
from afpsim.planning.planner import Plan, plan_course

FloatArray = NDArray[np.float64]

METHODS = ("manifold", "mink")
REQUIRED_FIELDS = (
    "course",
    "method",
    "success",
    "plan_time_s",
    "max_pos_err_mm",
    "max_ang_err_deg",
    "limit_violations",
    "layup_time_s",
)
"""Fields every ``bench.json`` record has (DESIGN.md section 5)."""

SIM_FIELDS = (
    "sim_max_in_plane_err_mm",
    "sim_rms_in_plane_err_mm",
    "sim_max_normal_offset_mm",
    "sim_max_orientation_err_deg",
    "sim_mean_force_n",
    "sim_unplanned_contacts",
)
"""Simulated-error fields (course phase); null when the simulation step did not run."""

Simulator = Callable[[Config, Machine, Any, Plan], dict[str, Any]]
"""A simulation step: ``(cfg, machine, model, plan) -> {field in SIM_FIELDS: value}``."""

SCALES = (3.0, 2.5)
LAYUP_TIE = 1e-3
"""Lay-up times within this relative difference are equal: both are then set by the lay-up speed, and
TOPP-RA's grid puts ~1e-4 relative noise on them."""
HOOP_INSET_M = 0.2
"""Hoops sit this far from the entry or the engine face, where the centreline is nearly parallel to the axis."""

RATIONALE = """\
- Fiber angles 0, +-30, +-45, 60 and 90 deg (hoop) on the S-inlet at two scales
  (k = 3.0, L = 1.372 m and k = 2.5, L = 1.143 m), full length between the trim
  limits (hoops: one turn).
- Start angles: 0 and +-30 deg courses wind at most ~210 deg round the part, so
  three start angles each (mirrored for -30: 175, 90, 0; -90 deg lets the -30
  course run the mandrel past its -180 deg stop, so it is not used).
- A 45 deg course winds ~360 deg round the part between the trims: with the
  Table 1 mandrel range of +-180 deg it can only be laid when it starts about
  +-175 deg, so the +-45 deg courses use phi0 = -175 and +175 deg.
- 60 deg courses wind ~600 deg and hoops 360 deg: they need the continuous
  mandrel option (`machine.continuous_mandrel`), which is what a cell laying
  them has.
- Hoops sit 0.2 m from the entry or the engine face. At mid-duct the section is
  tilted 25 deg to the axis, so a hoop there crosses the head's wrist1 seam
  (fiber angle 112.5 deg for the 157.5 deg head mount) and cannot be laid by
  this cell with either method.
"""


@dataclass(frozen=True)
class BenchCase:
    """One course of the suite.

    Attributes:
        name: Label in the table, e.g. ``k3 +45 phi-175``.
        scale: Mandrel scale factor k.
        course: The course configuration.
        continuous_mandrel: Whether the mandrel axis is unlimited.
    """

    name: str
    scale: float
    course: CourseConfig
    continuous_mandrel: bool = False

    def config(self, base: Config) -> Config:
        """``base`` with this case's mandrel scale, machine option and course."""
        return dataclasses.replace(
            base,
            mandrel=dataclasses.replace(base.mandrel, scale=self.scale),
            machine=dataclasses.replace(base.machine, continuous_mandrel=self.continuous_mandrel),
            course=self.course,
        )


def _case(base: CourseConfig, scale: float, alpha: float, phi0: float, **course: Any) -> BenchCase:
    continuous = abs(alpha) >= 60.0
    hoop = abs(alpha) == 90.0
    kind = "hoop" if hoop else f"{alpha:+g}"
    where = f" s0={course['s0_m']:.2f}" if hoop else ""
    name = f"k{scale:g} {kind}{where} phi{phi0:+g}{' cont' if continuous else ''}"
    fields: dict[str, Any] = {"kind": "constant_angle", "alpha_deg": alpha, "phi0_deg": phi0, "turns": 0.0}
    fields.setdefault("s0_m", base.trim_start_m)
    fields.update(course)
    return BenchCase(name, scale, dataclasses.replace(base, **fields), continuous)


def suite(base: Config, quick: bool = False) -> list[BenchCase]:
    """The benchmark's courses (see :data:`RATIONALE`); ``quick`` is a tiny suite of short ones."""
    c = base.course
    if quick:
        L3 = base.mandrel.base_length_m * 3.0
        L25 = base.mandrel.base_length_m * 2.5
        return [
            _case(c, 3.0, 0.0, 0.0, s0_m=0.5, trim_end_m=L3 - 0.7),
            _case(c, 2.5, 30.0, -90.0, s0_m=0.3, trim_end_m=L25 - 0.45),
            _case(c, 3.0, 90.0, -175.0, s0_m=HOOP_INSET_M, turns=0.1),
        ]
    cases: list[BenchCase] = []
    for k in SCALES:
        L = base.mandrel.base_length_m * k
        for phi0 in (-175.0, -90.0, 0.0):
            cases.append(_case(c, k, 0.0, phi0))
        for phi0 in (-175.0, -90.0, 0.0):
            cases.append(_case(c, k, 30.0, phi0))
        for phi0 in (175.0, 90.0, 0.0):
            cases.append(_case(c, k, -30.0, phi0))
        for alpha in (45.0, -45.0):
            for phi0 in (-175.0, 175.0):
                cases.append(_case(c, k, alpha, phi0))
        for phi0 in (-175.0, -90.0, 0.0):
            cases.append(_case(c, k, 60.0, phi0))
        cases.append(_case(c, k, 90.0, -175.0, s0_m=HOOP_INSET_M, turns=1.0))
        cases.append(_case(c, k, 90.0, 0.0, s0_m=L - HOOP_INSET_M, turns=1.0))
    return cases


def machine_info() -> dict[str, Any]:
    """Where the benchmark ran: platform, CPU and the versions that decide the timings."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    versions = {}
    for pkg in ("numpy", "scipy", "mujoco", "mink", "daqp", "qpsolvers", "toppra"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = "missing"
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "platform": platform.platform(),
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "cpus_available": affinity,
        "python": platform.python_version(),
        "versions": versions,
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "load_average_start": _load(),
    }


def _load() -> list[float] | None:
    """1, 5 and 15 minute load averages (other work on the machine skews the timings)."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def find_simulator() -> tuple[Simulator | None, str]:
    """The simulation step of :mod:`afpsim.sim.simulate`, or None and why not.

    Uses ``simulate(model, machine, trajectory, cfg)`` and ``sim_metrics(result)``.
    """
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


def _finite(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def plan_metrics(machine: Machine, course: Course, q: FloatArray) -> dict[str, Any]:
    """Metrics of a joint path ``(N, 7)`` that both methods are judged by.

    Errors from the analytic forward kinematics against the desired poses,
    limit violations against the machine file's ranges (beyond
    :data:`LIMIT_TOLERANCE`), joint travel per axis, the distance to the wrist
    singularity and the wrist branch.
    """
    shared = joint_path_metrics(machine, course, q)
    outside = (q < machine.lower - LIMIT_TOLERANCE) | (q > machine.upper + LIMIT_TOLERANCE)
    travel = np.sum(np.abs(np.diff(q, axis=0)), axis=0)
    branch = np.where(machine.theta6(q) < 0.0, -1, 1)
    return {
        **{k: getattr(shared, k) for k in ("max_pos_err_mm", "rms_pos_err_mm", "max_ang_err_deg", "rms_ang_err_deg")},
        "limit_violations": int(np.any(outside, axis=1).sum()),
        "limit_violations_by_joint": {
            n: int(outside[:, j].sum()) for j, n in enumerate(JOINT_NAMES) if outside[:, j].any()
        },
        "joint_travel": shared.joint_travel,
        "weighted_travel": float(travel @ machine.cost_weights),
        "min_sin_theta6": shared.min_sin_theta6,
        "branch_start": f"b={int(branch[0]):+d}",
        "branch_switches": int(np.count_nonzero(np.diff(branch))),
        "mandrel_range_deg": [float(np.degrees(q[:, 0].min())), float(np.degrees(q[:, 0].max()))],
        "mandrel_start_deg": float(np.degrees(q[0, 0])),
    }


def _empty_metrics() -> dict[str, Any]:
    return {
        "max_pos_err_mm": None,
        "rms_pos_err_mm": None,
        "max_ang_err_deg": None,
        "rms_ang_err_deg": None,
        "limit_violations": None,
        "limit_violations_by_joint": {},
        "joint_travel": None,
        "weighted_travel": None,
        "min_sin_theta6": None,
        "branch_start": None,
        "branch_switches": None,
        "mandrel_range_deg": None,
        "mandrel_start_deg": None,
    }


def _record(case: BenchCase, course: Course, method: str) -> dict[str, Any]:
    c = case.course
    return {
        "course": case.name,
        "method": method,
        "success": False,
        "failure": None,
        "alpha_deg": c.alpha_deg,
        "phi0_deg": c.phi0_deg,
        "s0_m": c.s0_m,
        "turns": c.turns,
        "scale": case.scale,
        "continuous_mandrel": case.continuous_mandrel,
        "n_poses": int(course.n_samples),
        "length_m": float(course.length_m),
    }


def _timed(run: Callable[[], Plan], repeats: int, rec: dict[str, Any]) -> tuple[Plan | None, str | None]:
    """Call a (deterministic) planner ``repeats`` times; record the best and all wall times."""
    times: list[float] = []
    plan: Plan | None = None
    error: str | None = None
    for _ in range(repeats):
        gc.collect()
        t0 = time.perf_counter()
        try:
            plan = run()
        except InfeasiblePathError as exc:
            plan, error = None, exc.summary
            rec["failure_blockers"] = list(exc.blockers)
            rec["failure_interval_m"] = list(exc.interval_m) if exc.interval_m else None
        times.append(time.perf_counter() - t0)
    rec["plan_time_s"] = min(times)
    rec["plan_times_s"] = times
    return plan, error


def _run_manifold(cfg: Config, machine: Machine, course: Course, rec: dict[str, Any], repeats: int) -> Plan | None:
    plan, error = _timed(lambda: plan_course(cfg, machine, course), repeats, rec)
    if plan is None:
        rec["failure"] = f"infeasible: {error}"
        rec.update(_empty_metrics())
        rec["layup_time_s"] = None
        return None
    t = plan.report["timings"]
    rec["ik_time_s"] = t["total_s"] - t.get("timing_s", 0.0) - t.get("course_s", 0.0)
    rec["timings"] = t
    rec["route_branch_switches"] = plan.report.get("branch_switches")
    return plan


def _run_mink(
    cfg: Config, machine: Machine, course: Course, model: Any, rec: dict[str, Any], repeats: int
) -> Plan | None:
    plan, error = _timed(lambda: plan_course_mink(cfg, machine, course, model=model, strict=False), repeats, rec)
    if plan is None:
        # with strict=False only the time parameterization raises
        rec["failure"] = f"time parameterization: {error}"
        rec.update(_empty_metrics())
        rec["layup_time_s"] = None
        return None
    r = plan.report
    rec["ik_time_s"] = r["timings"]["track_s"]
    rec["timings"] = r["timings"]
    rec["iterations_mean"] = r["iterations"]["mean"]
    rec["iterations_max"] = r["iterations"]["max"]
    rec["iterations_first_pose"] = r["iterations"]["first_pose"]
    rec["non_converged_poses"] = r["non_converged_poses"]
    rec["stalled_poses"] = r["stalled_poses"]
    rec["capped_poses"] = r["capped_poses"]
    rec["non_converged_intervals_m"] = r["non_converged_intervals_m"]
    rec["pressed_at_first_failure"] = r["pressed_at_first_failure"]
    rec["speed_bound_at_first_failure"] = r["speed_bound_at_first_failure"]
    rec["soft_steps"] = r["soft_steps"]
    rec["mink_failure"] = r.get("failure")
    return plan


def _finish(rec: dict[str, Any], machine: Machine, course: Course, plan: Plan | None) -> None:
    if plan is None:
        return
    rec.update(plan_metrics(machine, course, plan.q))
    rec["layup_time_s"] = float(plan.trajectory.duration)
    vel = plan.report.get("max_velocity_fraction") or {}
    rec["max_velocity_fraction"] = max(vel.values()) if vel else None
    rec["plan_time_per_pose_ms"] = rec["plan_time_s"] / course.n_samples * 1e3
    if rec["method"] == "mink":
        failed = []
        if rec["non_converged_poses"]:
            n, st = rec["non_converged_poses"], rec["stalled_poses"]
            failed.append(f"did not converge at {n} poses ({st} stalled, {rec['capped_poses']} at the iteration cap)")
        if rec["limit_violations"]:
            failed.append(f"left the limits at {rec['limit_violations']} poses")
        rec["failure"] = "; ".join(failed) or None
    elif rec["limit_violations"]:
        rec["failure"] = f"left the limits at {rec['limit_violations']} poses"
    rec["success"] = rec["failure"] is None


def _warm_up(base: Config) -> None:
    """Run both planners once on a short course so imports and first-call costs stay out of the timings."""
    case = _case(base.course, 3.0, 0.0, 0.0, s0_m=0.5, trim_end_m=base.mandrel.base_length_m * 3.0 - 0.55)
    cfg = case.config(base)
    machine = machine_for(cfg)
    course = course_for(cfg)
    plan_course(cfg, machine, course)
    plan_course_mink(cfg, machine, course, strict=False)


def run_bench(
    cfg: Config,
    out_dir: str | Path,
    *,
    quick: bool = False,
    quiet: bool = True,
    simulate: bool | Simulator = False,
    repeats: int | None = None,
) -> list[dict[str, Any]]:
    """Plan every course of the suite with both methods; write bench.json, bench.md, bench.png.

    Args:
        cfg: Base configuration; each case replaces the mandrel scale, the
            machine's continuous-mandrel option and the course.
        out_dir: Output folder.
        quick: The tiny suite the tests run (a few seconds).
        quiet: No progress lines on stderr.
        simulate: Also simulate every successful plan: ``True`` uses
            :func:`find_simulator` (skipped, fields null, when there is none),
            or pass a :data:`Simulator`.
        repeats: Timed runs of each planner per course, the best is the plan
            time (default 3, 1 for ``quick``).

    Returns:
        The records written to ``bench.json``.
    """
    from afpsim.scene import build_model

    simulator: Simulator | None = None
    sim_note = "not requested"
    if callable(simulate):
        simulator, sim_note = simulate, "caller's simulator"
    elif simulate:
        simulator, sim_note = find_simulator()
    cases = suite(cfg, quick)
    repeats = repeats if repeats is not None else (1 if quick else 3)
    if repeats < 1:
        raise ValueError(f"repeats = {repeats} must be >= 1")
    info = machine_info()
    records: list[dict[str, Any]] = []
    models: dict[tuple[float, bool], tuple[Any, float]] = {}
    t_bench = time.perf_counter()
    with warnings.catch_warnings():
        # steering-radius warnings are a property of the course, the same for both methods
        warnings.simplefilter("ignore", SteeringRadiusWarning)
        _warm_up(cfg)
        for n, case in enumerate(cases, start=1):
            ccfg = case.config(cfg)
            machine = machine_for(ccfg)
            course = course_for(ccfg)
            key = (case.scale, case.continuous_mandrel)
            if key not in models:
                t0 = time.perf_counter()
                model, _ = build_model(ccfg, machine)
                models[key] = (model, time.perf_counter() - t0)
            model, build_s = models[key]
            pair = []
            plans: list[Plan | None] = []
            for method in METHODS:
                rec = _record(case, course, method)
                if method == "manifold":
                    plan = _run_manifold(ccfg, machine, course, rec, repeats)
                else:
                    plan = _run_mink(ccfg, machine, course, model, rec, repeats)
                    rec["model_build_s"] = build_s
                _finish(rec, machine, course, plan)
                for f in SIM_FIELDS:
                    rec[f] = None
                rec["simulated"] = False
                rec["sim_failure"] = None
                if simulator is not None and plan is not None and rec["success"]:
                    try:
                        rec.update(simulator(ccfg, machine, model, plan))
                        rec["simulated"] = True
                    except AfpsimError as exc:
                        rec["sim_failure"] = str(exc).splitlines()[0]
                pair.append(rec)
                plans.append(plan)
            man, mk = pair
            if plans[0] is not None and plans[1] is not None and mk.get("non_converged_intervals_m"):
                i0 = int(np.searchsorted(course.arc_length, mk["non_converged_intervals_m"][0][0] - 1e-12))
                i0 = min(i0, course.n_samples - 1)
                mk["first_failure_index"] = i0
                mk["manifold_at_first_failure"] = _joints_at(machine, plans[0].q[i0], mk["pressed_at_first_failure"])
                mk["mink_at_first_failure"] = _joints_at(machine, plans[1].q[i0], mk["pressed_at_first_failure"])
            ratio = mk["plan_time_s"] / man["plan_time_s"] if man["plan_time_s"] > 0 else None
            for rec in pair:
                rec["plan_time_ratio_mink_over_manifold"] = ratio
            records += pair
            if not quiet:
                print(
                    f"[{n}/{len(cases)}] {case.name}: manifold {_ok(man)} {man['plan_time_s']:.2f} s, "
                    f"mink {_ok(mk)} {mk['plan_time_s']:.2f} s",
                    file=sys.stderr,
                    flush=True,
                )
    info["bench_wall_s"] = time.perf_counter() - t_bench
    info["load_average_end"] = _load()
    info["repeats"] = repeats
    info["simulation"] = sim_note
    records = [_clean(r) for r in records]
    with OutputDir(out_dir) as out:
        write_json(out.path(BENCH_JSON), records)
        write_text(out.path(BENCH_MARKDOWN), bench_markdown(records, info, quick))
        plot_bench(records, out.path(BENCH_FIGURE))
    return records


def _joints_at(machine: Machine, q: FloatArray, pressed: list[str]) -> dict[str, float]:
    """Values of the pressed joints in ``q`` ``(7,)``, in deg for revolute and m for prismatic joints."""
    out = {}
    for p in pressed:
        name = p.split()[0]
        j = JOINT_NAMES.index(name)
        out[name] = float(np.degrees(q[j])) if machine.joints[j].revolute else float(q[j])
    return out


def _clean(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return _finite(float(value))
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _longer(a: float, b: float) -> bool:
    """Whether lay-up time ``a`` is longer than ``b`` beyond :data:`LAYUP_TIE`."""
    return a > b * (1.0 + LAYUP_TIE)


def _ok(rec: dict[str, Any]) -> str:
    return "ok" if rec["success"] else "FAIL"


def _fmt(value: Any, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def _pairs(records: list[dict[str, Any]]) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    by_course: dict[str, dict[str, dict[str, Any]]] = {}
    for r in records:
        by_course.setdefault(r["course"], {})[r["method"]] = r
    return [(m["manifold"], m["mink"]) for m in by_course.values() if "manifold" in m and "mink" in m]


def bench_table(records: list[dict[str, Any]]) -> str:
    """The records as a markdown table, one row per (course, method)."""
    head = (
        "| course | method | ok | poses | plan [s] | per pose [ms] | mink/manifold time | max pos err [mm] "
        "| RMS pos err [mm] | max ang err [deg] | limit viol. | not conv. | min sin th6 | mandrel travel [deg] "
        "| weighted travel | lay-up [s] | sim in-plane err [mm] |"
    )
    rule = "|" + "---|" * (head.count("|") - 1)
    rows = [head, rule]
    for r in records:
        travel = r.get("joint_travel") or {}
        mandrel = math.degrees(travel["mandrel"]) if "mandrel" in travel else None
        ratio = r.get("plan_time_ratio_mink_over_manifold") if r["method"] == "mink" else None
        rows.append(
            f"| {r['course']} | {r['method']} | {'yes' if r['success'] else 'NO'} | {r['n_poses']} "
            f"| {_fmt(r['plan_time_s'], '.3f')} | {_fmt(r.get('plan_time_per_pose_ms'), '.3f')} "
            f"| {_fmt(ratio, '.2f')} | {_fmt(r['max_pos_err_mm'], '.2e')} | {_fmt(r.get('rms_pos_err_mm'), '.2e')} "
            f"| {_fmt(r['max_ang_err_deg'], '.2e')} | {_fmt(r['limit_violations'], 'd')} "
            f"| {_fmt(r.get('non_converged_poses'), 'd')} | {_fmt(r.get('min_sin_theta6'), '.3f')} "
            f"| {_fmt(mandrel, '.1f')} | {_fmt(r.get('weighted_travel'), '.2f')} | {_fmt(r['layup_time_s'], '.3f')} "
            f"| {_fmt(r.get('sim_max_in_plane_err_mm'), '.3g')} |"
        )
    return "\n".join(rows)


def summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Success rates, total plan times and their ratio, and the four targets of the benchmark."""
    pairs = _pairs(records)
    out: dict[str, Any] = {"courses": len(pairs)}
    for i, method in enumerate(METHODS):
        ok = sum(1 for p in pairs if p[i]["success"])
        out[f"{method}_success"] = ok
        out[f"{method}_plan_time_total_s"] = sum(p[i]["plan_time_s"] for p in pairs)
        out[f"{method}_poses"] = sum(p[i]["n_poses"] for p in pairs)
    out["plan_time_ratio_total"] = (
        out["mink_plan_time_total_s"] / out["manifold_plan_time_total_s"] if out["manifold_plan_time_total_s"] else None
    )
    ratios = [p[1]["plan_time_s"] / p[0]["plan_time_s"] for p in pairs if p[0]["plan_time_s"] > 0]
    out["plan_time_ratio_geomean"] = float(np.exp(np.mean(np.log(ratios)))) if ratios else None
    out["plan_time_ratio_min"] = min(ratios) if ratios else None
    out["plan_time_ratio_max"] = max(ratios) if ratios else None
    both_ok = [p for p in pairs if p[0]["success"] and p[1]["success"]]
    ok_man = sum(p[0]["plan_time_s"] for p in both_ok)
    out["both_success"] = len(both_ok)
    out["plan_time_ratio_both_success"] = sum(p[1]["plan_time_s"] for p in both_ok) / ok_man if ok_man else None
    out["manifold_faster_both_success"] = sum(1 for p in both_ok if p[0]["plan_time_s"] < p[1]["plan_time_s"])
    both = [p for p in pairs if p[0]["max_pos_err_mm"] is not None and p[1]["max_pos_err_mm"] is not None]
    err_ratios = [p[1]["max_pos_err_mm"] / max(p[0]["max_pos_err_mm"], 1e-300) for p in both]
    out["pos_err_ratio_min"] = min(err_ratios) if err_ratios else None
    out["manifold_max_pos_err_mm"] = max((p[0]["max_pos_err_mm"] for p in both), default=None)
    out["mink_max_pos_err_mm_converged"] = max((p[1]["max_pos_err_mm"] for p in both if p[1]["success"]), default=None)
    faster = sum(1 for p in pairs if p[0]["plan_time_s"] < p[1]["plan_time_s"])
    layup = [p for p in pairs if p[0]["layup_time_s"] is not None and p[1]["layup_time_s"] is not None]
    no_longer = sum(1 for p in layup if not _longer(p[0]["layup_time_s"], p[1]["layup_time_s"]))
    out["targets"] = {
        "manifold succeeds on every course": (
            out["manifold_success"] == len(pairs),
            f"{out['manifold_success']}/{len(pairs)}",
        ),
        "manifold pose error >= 1e4x smaller than mink's": (
            bool(err_ratios) and min(err_ratios) >= 1e4,
            f"smallest ratio {_fmt(out['pos_err_ratio_min'], '.3g')} over {len(both)} courses with both plans",
        ),
        "manifold whole-course plan faster than mink's": (
            faster == len(pairs),
            f"faster on {faster}/{len(pairs)}; total time ratio mink/manifold "
            f"{_fmt(out['plan_time_ratio_total'], '.3f')}; on the {len(both_ok)} courses both lay: faster on "
            f"{out['manifold_faster_both_success']}, ratio {_fmt(out['plan_time_ratio_both_success'], '.3f')}",
        ),
        "manifold lay-up time no longer than mink's": (
            no_longer == len(layup) and len(layup) == len(pairs),
            f"no longer (within {LAYUP_TIE:.1%}) on {no_longer}/{len(layup)} courses with both plans"
            f"{f', {len(pairs) - len(layup)} without one' if len(layup) < len(pairs) else ''}",
        ),
    }
    return out


def _why_mink_lost(man: dict[str, Any], mk: dict[str, Any]) -> str:
    """Compare where the two plans put the joint that held mink, from the recorded figures."""
    a, b = man["mandrel_range_deg"]
    text = f"The manifold route lays the whole course with the mandrel in {a:.0f}..{b:.0f} deg"
    at = mk.get("manifold_at_first_failure") or {}
    if at:
        text += " and, where mink lost it, has " + ", ".join(
            f"{j} at {v:.3g}{' m' if j in ('x', 'y', 'z') else ' deg'}" for j, v in at.items()
        )
    pressed = [p.split()[0] for p in mk.get("pressed_at_first_failure") or []]
    fast = mk.get("speed_bound_at_first_failure") or []
    speed = (
        f", and the arm axes that must take the winding over cannot at lay-up speed "
        f"({', '.join(map(repr, fast))} at its velocity limit)"
        if fast
        else ""
    )
    if "mandrel" in pressed:
        start = mk["mandrel_start_deg"]
        text += (
            f". mink's IK from home put the mandrel at {start:.0f} deg for the first pose (the manifold route "
            f"starts it at {man['mandrel_start_deg']:.0f} deg); the winding then drove it into its stop{speed}. "
            "The posture task only sees the current pose, so it cannot move the start to where the whole course "
            "fits: a local method cannot plan the winding ahead"
        )
    elif pressed:
        text += (
            f". mink pressed {', '.join(repr(p) for p in pressed)} against the limit{speed}; the manifold route "
            "keeps clear of it by choosing another point of the self-motion manifold earlier on"
        )
    elif fast:
        text += f". mink's step between poses is held by the velocity limit of {', '.join(map(repr, fast))}"
    else:
        text += (
            f". mink came within |sin theta6| = {mk['min_sin_theta6']:.3f} of the wrist singularity, where its "
            "Jacobian loses rank"
            if (mk.get("min_sin_theta6") or 1.0) < 0.05
            else ". mink's Newton steps stopped making progress with no joint at a limit"
        )
    return text


def diagnose_pair(man: dict[str, Any], mk: dict[str, Any]) -> list[str]:
    """Why one method fails or does worse on a course, from the recorded figures."""
    notes: list[str] = []
    if not man["success"]:
        notes.append(f"manifold fails: {man['failure']}.")
    if not mk["success"]:
        text = f"mink fails: {mk['failure']}"
        if mk.get("mink_failure"):
            text += f". First interval: {mk['mink_failure'].split(': ', 1)[-1]}"
        if mk.get("non_converged_intervals_m"):
            a, b = mk["non_converged_intervals_m"][0]
            text += f" (s = {a:.3f}..{b:.3f} m)"
        if man["success"]:
            text += ". " + _why_mink_lost(man, mk)
        notes.append(text + ".")
    for rec in (man, mk):
        if rec.get("sim_failure"):
            notes.append(f"{rec['method']} plan not simulated: {rec['sim_failure']}.")
    if man["success"] and mk["success"]:
        if mk["plan_time_s"] < man["plan_time_s"]:
            t = man.get("timings", {})
            notes.append(
                f"mink plans faster ({mk['plan_time_s']:.3f} s vs {man['plan_time_s']:.3f} s): it converges in "
                f"{mk['iterations_mean']:.2f} QP iterations per pose from the previous pose's seed, while the manifold "
                f"planner evaluates every pose over the whole psi grid (manifold {t.get('manifold_s', 0.0):.3f} s, "
                f"DP {t.get('dp_s', 0.0):.3f} s) to find the global route."
            )
        if _longer(man["layup_time_s"], mk["layup_time_s"]):
            tm, tk = man["joint_travel"], mk["joint_travel"]
            diff = {j: tm[j] - tk[j] for j in JOINT_NAMES}
            worst = max(diff, key=lambda j: diff[j])
            notes.append(
                f"mink's lay-up is shorter ({mk['layup_time_s']:.4f} s vs {man['layup_time_s']:.4f} s): the manifold's "
                f"route minimises weighted joint travel plus limit-margin and singularity penalties, not time; its "
                f"path moves '{worst}' {diff[worst]:.3f} more (rad or m) than mink's."
            )
        sm, sk = man.get("sim_max_in_plane_err_mm"), mk.get("sim_max_in_plane_err_mm")
        if sm is not None and sk is not None and sm > sk:
            notes.append(
                f"the manifold plan's simulated in-plane error is larger ({sm:.4f} vs {sk:.4f} mm). Both planned "
                "paths are exact to < 1e-4 mm, so the difference is in how the servos and the roller contact follow "
                "two different joint motions, not a plan error; the recorded figures do not single out a cause "
                f"(peak share of a joint velocity limit: manifold {_fmt(man.get('max_velocity_fraction'), '.0%')}, "
                f"mink {_fmt(mk.get('max_velocity_fraction'), '.0%')}; lay-up {man['layup_time_s']:.3f} s vs "
                f"{mk['layup_time_s']:.3f} s)."
            )
        if man["max_pos_err_mm"] is not None and mk["max_pos_err_mm"] < 1e4 * man["max_pos_err_mm"]:
            notes.append(
                f"mink's pose error is within 1e4x of the manifold's ({mk['max_pos_err_mm']:.2e} vs "
                f"{man['max_pos_err_mm']:.2e} mm)."
            )
    return notes


def bench_markdown(records: list[dict[str, Any]], info: dict[str, Any], quick: bool = False) -> str:
    """``bench.md``: machine, rationale, table, summary, targets and the diagnosis."""
    s = summary(records)
    v = info["versions"]
    lines = [
        "# afpsim bench: parameterized self-motion manifold vs mink differential IK",
        "",
        f"Suite: {'quick (tests)' if quick else 'full'}, {s['courses']} courses, run {info['date']}.",
        "",
        "## Machine",
        "",
        f"- platform: {info['platform']}",
        f"- CPU: {info['cpu']}; {info['cpu_count']} logical CPUs, {info['cpus_available']} available to the process",
        f"- Python {info['python']}; " + ", ".join(f"{k} {val}" for k, val in v.items()),
        f"- benchmark wall time: {info.get('bench_wall_s', 0.0):.1f} s; simulation: {info.get('simulation', '-')}",
        f"- load average (1, 5, 15 min) at start {info.get('load_average_start')}, at end "
        f"{info.get('load_average_end')}: the bench itself adds about 1, more means other work shared the CPUs",
        "",
        "Both methods run in one process, one after the other, on the same course object. Plan time is the",
        f"best of {info.get('repeats', 1)} wall times of the whole planner call (IK and the shared TOPP-RA time",
        "parameterization; all runs are `plan_times_s` in bench.json); mink's MuJoCo",
        "model is built once per mandrel and reused (its build time is `model_build_s` in bench.json). The",
        "manifold planner's numpy kernels use a thread pool (up to 8 threads); mink is single-threaded.",
        "",
        "## Suite",
        "",
        RATIONALE.rstrip(),
        "",
        "## Results",
        "",
        bench_table(records),
        "",
        "## Summary",
        "",
        f"- success: manifold {s['manifold_success']}/{s['courses']}, mink {s['mink_success']}/{s['courses']}",
        f"- total plan time: manifold {s['manifold_plan_time_total_s']:.3f} s, "
        f"mink {s['mink_plan_time_total_s']:.3f} s; ratio mink/manifold {_fmt(s['plan_time_ratio_total'], '.3f')} "
        "(per course: geometric mean "
        f"{_fmt(s['plan_time_ratio_geomean'], '.3f')}, range {_fmt(s['plan_time_ratio_min'], '.3f')}.."
        f"{_fmt(s['plan_time_ratio_max'], '.3f')}); on the {s['both_success']} courses both methods lay: "
        f"ratio {_fmt(s['plan_time_ratio_both_success'], '.3f')}, "
        f"manifold faster on {s['manifold_faster_both_success']}. "
        "mink's time on a course it fails includes the poses it stalls on (it tracks on to record the extent); "
        "its MuJoCo model build (`model_build_s`, once per mandrel) is not in its plan time",
        f"- largest planned position error: manifold {_fmt(s['manifold_max_pos_err_mm'], '.2e')} mm, mink (converged "
        f"courses) {_fmt(s['mink_max_pos_err_mm_converged'], '.2e')} mm; mink's error sits at its convergence "
        "tolerance (`baseline.position_tolerance_m`), the manifold's at floating-point round-off",
        "",
        "## Targets",
        "",
        "| target | met | measured |",
        "|---|---|---|",
    ]
    for name, (met, text) in s["targets"].items():
        lines.append(f"| {name} | {'yes' if met else 'NO'} | {text} |")
    lines += ["", "## Diagnosis", ""]
    any_note = False
    for man, mk in _pairs(records):
        notes = diagnose_pair(man, mk)
        if notes:
            any_note = True
            lines.append(f"- **{man['course']}**")
            lines += [f"  - {n}" for n in notes]
    if not any_note:
        lines.append("No course where a method fails or does worse.")
    return "\n".join(lines) + "\n"


def plot_bench(records: list[dict[str, Any]], path: str | Path) -> None:
    """``bench.png``: plan time, max position error (log scales) and lay-up time per course and method."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    pairs = _pairs(records)
    names = [p[0]["course"] for p in pairs]
    x = np.arange(len(pairs))
    width = 0.4
    fig = Figure(figsize=(max(10.0, 0.45 * len(pairs) + 3.0), 11.0), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    panels = (
        ("plan_time_s", "plan time [s]", True),
        ("max_pos_err_mm", "max planned position error [mm]", True),
        ("layup_time_s", "lay-up time [s]", False),
    )
    colors = {"manifold": "tab:blue", "mink": "tab:orange"}
    for ax, (key, label, log) in zip(axes, panels, strict=True):
        for i, method in enumerate(METHODS):
            vals = np.array([np.nan if p[i][key] is None else p[i][key] for p in pairs], dtype=float)
            if log:
                vals = np.where(vals > 0, vals, 1e-16)
            ax.bar(x + (i - 0.5) * width, np.nan_to_num(vals, nan=0.0), width, label=method, color=colors[method])
            fail = [j for j, p in enumerate(pairs) if not p[i]["success"]]
            if fail:
                top = np.nanmax(vals) if np.isfinite(vals).any() else 1.0
                ax.plot(x[fail] + (i - 0.5) * width, np.full(len(fail), top), "x", color="red", ms=8)
        if log:
            ax.set_yscale("log")
        ax.set_ylabel(label)
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].legend(loc="upper left")
    axes[0].set_title("manifold planner vs mink differential IK (red x: method failed on the course)")
    axes[-1].set_xticks(x, names, rotation=60, ha="right", fontsize=8)
    FigureCanvasAgg(fig)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
