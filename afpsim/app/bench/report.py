"""``bench.md``: the table, the summary, the targets met or missed, and why a method fails or does worse.

Reads the records as ``bench.json`` holds them (:func:`afpsim.app.bench.records.to_json`),
so the report can be rebuilt from the file alone.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from afpsim.app.bench.suite import RATIONALE
from afpsim.contracts import JOINT_NAMES
from afpsim.planning.registry import METHODS

BASELINES = tuple(m for m in METHODS if m != "manifold")
LAYUP_TIE = 1e-3
"""Lay-up times within this relative difference are equal: both are then set by the lay-up speed, and
TOPP-RA's grid puts ~1e-4 relative noise on them."""
WORK_TARGET = 5.0
"""The manifold planner's own work (everything but the shared time parameterization) vs mink's."""

Record = dict[str, Any]

METHODS_TEXT = """\
- `manifold`: the closed-form self-motion manifold and the DP route (`plan.search`, default coarse to fine),
  cost = weighted joint travel + margin and singularity penalties + `plan.time_weight` x stage time.
- `mink`: mink differential IK pose by pose from `baseline.home` (the mandrel at 0 deg).
- `mink-multistart`: mink from `baseline.multistart_seeds` seeds, the mandrel spread evenly over its range;
  the successful plan with the shortest lay-up is kept, the work of every seed is counted.
- `mink-seeded`: mink from the manifold route's first configuration (that plan's time is not counted):
  what the global choice of the start is worth to a local method.
- `ladder`: Descartes-style ladder graph: `baseline.ladder_psi_samples` mandrel angles per DP stage, the
  other joints by a numerical IK (damped Newton on the analytic FK, two wrist seeds, warm-started, wrist3
  +-2 pi variants), a dense DP with the manifold planner's cost, then the IK at every sample between the
  stages with psi smoothed as the manifold planner smooths it. Its grid is reduced; the diagnosis gives
  its IK and DP time extrapolated to the manifold's grid.
"""


def _fmt(value: Any, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def _longer(a: float, b: float) -> bool:
    """Whether lay-up time ``a`` is longer than ``b`` beyond :data:`LAYUP_TIE`."""
    return a > b * (1.0 + LAYUP_TIE)


def by_course(records: list[Record]) -> list[dict[str, Record]]:
    """The records grouped per course (in suite order), keyed by method."""
    out: dict[str, dict[str, Record]] = {}
    for r in records:
        out.setdefault(r["course"], {})[r["method"]] = r
    return list(out.values())


def _pairs(records: list[Record]) -> list[tuple[Record, Record]]:
    return [(m["manifold"], m["mink"]) for m in by_course(records) if "manifold" in m and "mink" in m]


def _geomean(values: list[float]) -> float | None:
    return float(np.exp(np.mean(np.log(values)))) if values else None


def summary(records: list[Record]) -> dict[str, Any]:
    """Success rates, plan times and their ratios, and the targets of the benchmark."""
    courses = by_course(records)
    pairs = _pairs(records)
    out: dict[str, Any] = {"courses": len(courses)}
    for method in METHODS:
        recs = [c[method] for c in courses if method in c]
        out[f"{method}_success"] = sum(1 for r in recs if r["success"])
        out[f"{method}_runs"] = len(recs)
        out[f"{method}_plan_time_total_s"] = sum(r["plan_time_s"] for r in recs)
        out[f"{method}_planner_work_total_s"] = sum(r.get("planner_work_s") or 0.0 for r in recs)
        out[f"{method}_poses"] = sum(r["n_poses"] for r in recs)
    man_total = out["manifold_plan_time_total_s"]
    out["plan_time_ratio_total"] = out["mink_plan_time_total_s"] / man_total if man_total else None
    ratios = [k["plan_time_s"] / m["plan_time_s"] for m, k in pairs if m["plan_time_s"] > 0]
    out["plan_time_ratio_geomean"] = _geomean(ratios)
    out["plan_time_ratio_min"] = min(ratios) if ratios else None
    out["plan_time_ratio_max"] = max(ratios) if ratios else None
    both_ok = [(m, k) for m, k in pairs if m["success"] and k["success"]]
    ok_man = sum(m["plan_time_s"] for m, _ in both_ok)
    out["both_success"] = len(both_ok)
    out["plan_time_ratio_both_success"] = sum(k["plan_time_s"] for _, k in both_ok) / ok_man if ok_man else None
    out["manifold_faster_both_success"] = sum(1 for m, k in both_ok if m["plan_time_s"] < k["plan_time_s"])
    work = [
        k["planner_work_s"] / m["planner_work_s"]
        for m, k in both_ok
        if m.get("planner_work_s") and k.get("planner_work_s")
    ]
    out["work_ratio_min"] = min(work) if work else None
    out["work_ratio_geomean"] = _geomean(work)
    whole = [k["plan_time_s"] / m["plan_time_s"] for m, k in both_ok if m["plan_time_s"] > 0]
    out["whole_plan_ratio_min_both_success"] = min(whole) if whole else None
    both = [(m, k) for m, k in pairs if m["max_pos_err_mm"] is not None and k["max_pos_err_mm"] is not None]
    err_ratios = [k["max_pos_err_mm"] / max(m["max_pos_err_mm"], 1e-300) for m, k in both]
    out["pos_err_ratio_min"] = min(err_ratios) if err_ratios else None
    out["manifold_max_pos_err_mm"] = max((m["max_pos_err_mm"] for m, _ in both), default=None)
    out["mink_max_pos_err_mm_converged"] = max((k["max_pos_err_mm"] for _, k in both if k["success"]), default=None)
    layup: dict[str, tuple[int, int]] = {}
    for method in BASELINES:
        rows = [
            (c["manifold"], c[method])
            for c in courses
            if method in c and c[method]["success"] and c.get("manifold", {}).get("layup_time_s") is not None
        ]
        layup[method] = (sum(1 for m, b in rows if not _longer(m["layup_time_s"], b["layup_time_s"])), len(rows))
    out["layup_no_longer"] = {k: list(v) for k, v in layup.items()}
    worst = [
        (m["layup_time_s"] / c[b]["layup_time_s"] - 1.0, m["course"], b)
        for c in courses
        if (m := c.get("manifold")) and m.get("layup_time_s") is not None
        for b in BASELINES
        if b in c and c[b]["success"]
    ]
    out["layup_worst_excess"] = max(worst) if worst else None
    out["targets"] = _targets(out, len(courses), len(both), len(both_ok))
    return out


def _targets(s: dict[str, Any], n: int, n_err: int, n_both: int) -> dict[str, tuple[bool, str]]:
    layup = s["layup_no_longer"]
    worst = s["layup_worst_excess"]
    worst_text = f"; largest excess {worst[0]:+.3%} ({worst[1]} vs {worst[2]})" if worst else ""
    return {
        "manifold succeeds on every course": (s["manifold_success"] == n, f"{s['manifold_success']}/{n}"),
        "manifold pose error >= 1e4x smaller than mink's": (
            s["pos_err_ratio_min"] is not None and s["pos_err_ratio_min"] >= 1e4,
            f"smallest ratio {_fmt(s['pos_err_ratio_min'], '.3g')} over {n_err} courses with both plans",
        ),
        "manifold lay-up no longer than every baseline's (within 0.1 %)": (
            all(ok == total for ok, total in layup.values()),
            ", ".join(f"{m}: {ok}/{total}" for m, (ok, total) in layup.items())
            + " courses the baseline lays"
            + worst_text,
        ),
        f"manifold planner work >= {WORK_TARGET:g}x faster than mink's on every course mink lays": (
            s["work_ratio_min"] is not None and s["work_ratio_min"] >= WORK_TARGET,
            f"smallest ratio {_fmt(s['work_ratio_min'], '.2f')} "
            f"(geometric mean {_fmt(s['work_ratio_geomean'], '.2f')}) "
            f"over {n_both} courses; whole plan (with the shared time parameterization): smallest ratio "
            f"{_fmt(s['whole_plan_ratio_min_both_success'], '.2f')}, total {_fmt(s['plan_time_ratio_total'], '.2f')}",
        ),
    }


def _why_mink_lost(man: Record, mk: Record) -> str:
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


def diagnose_pair(man: Record, mk: Record) -> list[str]:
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


def diagnose_baseline(man: Record, rec: Record) -> list[str]:
    """Why a baseline other than plain mink fails, or lays the course faster, from the recorded figures."""
    notes: list[str] = []
    method = rec["method"]
    if not rec["success"]:
        text = f"{method} fails: {rec['failure']}"
        if rec.get("mink_failure"):
            text += f". First interval: {rec['mink_failure'].split(': ', 1)[-1]}"
        notes.append(text + ".")
    elif man["success"] and _longer(man["layup_time_s"], rec["layup_time_s"]):
        notes.append(
            f"{method}'s lay-up is shorter ({rec['layup_time_s']:.4f} s vs {man['layup_time_s']:.4f} s; peak share of "
            f"a joint velocity limit: manifold {_fmt(man.get('max_velocity_fraction'), '.0%')}, {method} "
            f"{_fmt(rec.get('max_velocity_fraction'), '.0%')})."
        )
    ext = rec.get("ladder_extrapolated")
    if method == "ladder" and ext:
        notes.append(
            f"ladder on {rec['ladder_psi_samples']} mandrel samples: {rec['ladder_ik_solves']} IK solves, "
            f"{rec['ladder_edges']:.3g} edges; on the manifold's {ext['psi_samples']}-sample grid "
            f"({ext['dp_stages']} stages) it would take ~{ext['ik_s']:.3g} s of IK and ~{ext['dp_s']:.3g} s of DP "
            f"({ext['edges']:.3g} edges, ~{ext['memory_gb']:.2g} GB)."
        )
    return notes


def bench_markdown(records: list[Record], info: dict[str, Any], quick: bool = False) -> str:
    """``bench.md``: machine, rationale, table, summary, targets and the diagnosis."""
    s = summary(records)
    v = info["versions"]
    lines = [
        "# afpsim bench: parameterized self-motion manifold vs numerical baselines",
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
        "All methods run in one process, one after the other, on the same course object. Plan time is the",
        f"best of up to {info.get('repeats', 1)} wall times of the whole planner call (IK and the shared TOPP-RA",
        "time parameterization; a method stops repeating after 2 s; all runs are `plan_times_s` in bench.json);",
        "planner work (`planner_work_s`) is that less the shared time parameterization. The manifold planner is",
        "timed without its report analysis (`plan_course(analysis=False)`: the manifold map, tightest pose and",
        "topology for report.json and the figures, which the route does not need and no other method makes); it",
        "runs after the timed calls (`timings.manifold_s`, `timings.topology_s`).",
        "mink's MuJoCo model is built once per mandrel and reused (its build time is `model_build_s` in",
        "bench.json). The manifold planner's closed form runs by blocks on a thread pool (up to 8 threads);",
        "its DP step, part distances and pace objective are compiled by numba (single-threaded, compiled",
        "before the timed calls); mink is single-threaded (its QP solver daqp and MuJoCo are compiled C).",
        "",
        "## Methods",
        "",
        METHODS_TEXT.rstrip(),
        "",
        "## Suite",
        "",
        RATIONALE.rstrip(),
        "",
        "## Lay-up time and planner work per method",
        "",
        method_table(records),
        "",
        "## Results",
        "",
        bench_table(records),
        "",
        "## Summary",
        "",
        "- success: " + ", ".join(f"{m} {s[f'{m}_success']}/{s[f'{m}_runs']}" for m in METHODS),
        "- planner work in all: " + ", ".join(f"{m} {s[f'{m}_planner_work_total_s']:.2f} s" for m in METHODS),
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
    for c in by_course(records):
        man = c.get("manifold")
        if man is None:
            continue
        notes = diagnose_pair(man, c["mink"]) if "mink" in c else []
        notes += [n for b in BASELINES[1:] if b in c for n in diagnose_baseline(man, c[b])]
        if notes:
            any_note = True
            lines.append(f"- **{man['course']}**")
            lines += [f"  - {n}" for n in notes]
    if not any_note:
        lines.append("No course where a method fails or does worse.")
    return "\n".join(lines) + "\n"


def method_table(records: list[Record]) -> str:
    """Per course: every method's lay-up time (``-``: failed), the planner work of manifold and mink, their ratio."""
    head = (
        "| course | "
        + " | ".join(f"{m} lay-up [s]" for m in METHODS)
        + " | manifold work [s] | mink work [s] | ratio |"
    )
    rows = [head, "|" + "---|" * (len(METHODS) + 4)]
    for c in by_course(records):
        man = c.get("manifold", {})
        cells = []
        for m in METHODS:
            r = c.get(m)
            if r is None or not r["success"]:
                cells.append("-")
                continue
            mark = (
                " (manifold longer)"
                if m != "manifold" and man.get("success") and _longer(man["layup_time_s"], r["layup_time_s"])
                else ""
            )
            cells.append(f"{r['layup_time_s']:.3f}{mark}")
        mk = c.get("mink", {})
        ratio = (
            mk.get("planner_work_s") / man["planner_work_s"]
            if man.get("planner_work_s") and mk.get("planner_work_s")
            else None
        )
        rows.append(
            f"| {man.get('course', '?')} | " + " | ".join(cells) + f" | {_fmt(man.get('planner_work_s'), '.3f')} "
            f"| {_fmt(mk.get('planner_work_s'), '.3f')} | {_fmt(ratio, '.2f')}"
            f"{'' if mk.get('success') else ' (mink fails)'} |"
        )
    return "\n".join(rows)


def bench_table(records: list[Record]) -> str:
    """The records as a markdown table, one row per (course, method)."""
    head = (
        "| course | method | ok | poses | plan [s] | work [s] | per pose [ms] | mink/manifold work | max pos err [mm] "
        "| RMS pos err [mm] | max ang err [deg] | limit viol. | not conv. | min sin th6 | mandrel travel [deg] "
        "| weighted travel | lay-up [s] | sim in-plane err [mm] |"
    )
    rule = "|" + "---|" * (head.count("|") - 1)
    rows = [head, rule]
    for r in records:
        travel = r.get("joint_travel") or {}
        mandrel = math.degrees(travel["mandrel"]) if "mandrel" in travel else None
        ratio = r.get("planner_work_ratio_mink_over_method") if r["method"] == "manifold" else None
        rows.append(
            f"| {r['course']} | {r['method']} | {'yes' if r['success'] else 'NO'} | {r['n_poses']} "
            f"| {_fmt(r['plan_time_s'], '.3f')} | {_fmt(r.get('planner_work_s'), '.3f')} "
            f"| {_fmt(r.get('plan_time_per_pose_ms'), '.3f')} "
            f"| {_fmt(ratio, '.2f')} | {_fmt(r['max_pos_err_mm'], '.2e')} | {_fmt(r.get('rms_pos_err_mm'), '.2e')} "
            f"| {_fmt(r['max_ang_err_deg'], '.2e')} | {_fmt(r['limit_violations'], 'd')} "
            f"| {_fmt(r.get('non_converged_poses'), 'd')} | {_fmt(r.get('min_sin_theta6'), '.3f')} "
            f"| {_fmt(mandrel, '.1f')} | {_fmt(r.get('weighted_travel'), '.2f')} | {_fmt(r['layup_time_s'], '.3f')} "
            f"| {_fmt(r.get('sim_max_in_plane_err_mm'), '.3g')} |"
        )
    return "\n".join(rows)
