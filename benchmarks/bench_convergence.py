"""How far the DP's grid optimum is from the continuous one: psi_samples refined 16x on seven courses.

    python benchmarks/bench_convergence.py [--levels 5] [--quick] [--out docs]

For the default course and six bench courses, ``plan.search = "full"`` on
``plan.psi_samples = 720 k`` (k = 1, 2, 4, ..., 2^(levels-1)) with
``plan.min_band = 4 k``: the two keys varied. Scaling min_band with the grid holds
the DP stages where the default grid puts them (stride ``ceil(min_band dpsi /
(v_mandrel dt))`` unchanged), so every level minimises one and the same objective
(node penalties summed per stage, plus weighted travel and time_weight x stage time
per edge) over finer and finer psi: its limit is the continuous optimum at those
stages. Refining the stages as well would change the objective itself (its node
term grows with the stage count), so they are held, not refined.

Per level: the route cost on the grid (pace off), the same objective evaluated on
the smoothed psi(s) at the stage samples (pace off; :func:`objective_at`, checked
against the route cost on the unsmoothed route), and the lay-up time with pace off
and on. A Richardson extrapolation from the three finest levels gives each
continuous limit (:func:`richardson`: observed order p, its uncertainty), and the
default grid's gap to it. Writes ``convergence.md``, ``convergence.png`` and the raw
numbers ``convergence.json`` to --out.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import time
import warnings
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from afpsim.app.bench.suite import suite
from afpsim.config import Config
from afpsim.machine import Machine, machine_for
from afpsim.paths import SteeringRadiusWarning, course_for
from afpsim.planning.clearance import clearance_cost
from afpsim.planning.planner import Plan, plan_course
from afpsim.planning.selection import _limit_ramps, ramp

COURSES = (
    "k3 +0 phi-90",
    "k2.5 -45 phi+175",
    "k3 -30 phi+90",
    "k2.5 +30 phi+0",
    "k3 +60 phi-175 cont",
    "k2.5 hoop s0=0.20 phi-175 cont",
)
"""The bench courses of the study besides the default one (k3 +45 phi-175, which the default course is);
the k2.5 hoop is where coarse to fine lost."""
HELD = (
    " Held, not refined: the objective sums the node penalties per stage, so more stages would make it another"
    " objective (with the default min_band the stride follows the grid, and the route cost of the default course"
    " goes 10.58 / 10.38 / 10.43 at 720 / 1440 / 2880 on 320 / 479 / 957 stages, not a convergent sequence)."
)
GAP = 0.005
"""The gap to the continuous limit a grid should stay within (0.5 %)."""


def objective_at(cfg: Config, machine: Machine, plan: Plan) -> float:
    """The DP objective of the plan's joints ``plan.q`` at its stage samples.

    Node: ``margin_weight * sum_j ramp(margin_j / range_j)`` over the limited joints, plus
    ``singularity_weight * ramp(|sin theta6|)`` and the clearance penalty; edge: ``sum_j w_j |dq_j|``
    plus ``time_weight * max_j |dq_j| / v_j`` (:mod:`afpsim.planning.search`).
    """
    assert plan.route_index is not None
    p, st = cfg.plan, plan.route_index
    q = plan.q[st]
    lo, hi = machine.lower, machine.upper
    limited = [j for j in range(7) if math.isfinite(lo[j]) and math.isfinite(hi[j])]
    node = p.singularity_weight * ramp(np.abs(plan.sin_theta6[st]), p.singularity_threshold)
    if limited:
        node = node + p.margin_weight * _limit_ramps(q.T[limited], limited, lo, hi, p.margin_threshold).sum(axis=0)
    if plan.clearance is not None:
        node = node + clearance_cost(plan.clearance.bodies, plan.clearance.clear[:, st], p.clearance_weight)
    dq = np.abs(np.diff(q, axis=0))
    edge = dq @ machine.cost_weights + p.time_weight * (dq / machine.velocity_limits).max(axis=1)
    return float(node.sum() + edge.sum())


def richardson(values: list[float]) -> tuple[float, float, float | None]:
    """Continuous limit, its uncertainty and the observed order from values on grids halving h.

    A triple (a, b, c) gives the order ``p = log2((b - a) / (c - b))``, trusted in [0.5, 4] (monotone,
    contracting steps), and the limit ``c + (c - b) / (2^p - 1)``. Uncertainty: the larger of the
    spread to the previous triple's limit (where its order is trusted too) and a quarter of the
    correction. Where the finest triple's order is not trusted (steps that grow or change sign:
    the route changes class, or noise), the limit is the finest value and the uncertainty its last step.
    """
    if len(values) < 3:
        return values[-1], abs(values[-1] - values[0]), None

    def extrapolate(a: float, b: float, c: float) -> tuple[float, float | None]:
        d1, d2 = b - a, c - b
        if d1 == 0.0 or d2 == 0.0 or d1 * d2 < 0.0:
            return c, None
        p = math.log2(d1 / d2)
        if not 0.5 <= p <= 4.0:
            return c, None
        return c + d2 / (2.0**p - 1.0), p

    limit, p = extrapolate(*values[-3:])
    if p is None:
        return values[-1], abs(values[-1] - values[-2]), None
    err = 0.25 * abs(limit - values[-1])
    if len(values) >= 4:
        prev, p_prev = extrapolate(*values[-4:-1])
        if p_prev is not None:
            err = max(err, abs(limit - prev))
    return limit, err, p


def run_course(cfg: Config, levels: int) -> dict[str, list[float]]:
    """The study's numbers of one course, per level."""
    machine, course = machine_for(cfg), course_for(cfg)
    out: dict[str, list[float]] = {k: [] for k in ("samples", "stages", "grid", "smooth", "t_off", "t_on", "dp_s")}
    check = None
    for lev in range(levels):
        k = 2**lev
        plan_cfg = dataclasses.replace(
            cfg.plan, psi_samples=720 * k, min_band=4 * k, search="full", time_budget_s=3600.0, memory_budget_gb=48.0
        )
        off = dataclasses.replace(cfg, plan=dataclasses.replace(plan_cfg, pace_iterations=0))
        t0 = time.perf_counter()
        p_off = plan_course(off, machine, course, analysis=False)
        if check is None:  # the evaluator against the DP's own cost, on the unsmoothed route
            raw = dataclasses.replace(off, plan=dataclasses.replace(off.plan, smoothing_m=0.0))
            p_raw = plan_course(raw, machine, course, analysis=False)
            assert p_raw.route is not None
            check = abs(objective_at(raw, machine, p_raw) - p_raw.route.cost) / p_raw.route.cost
            out["check"] = [check]
        p_on = plan_course(dataclasses.replace(cfg, plan=plan_cfg), machine, course, analysis=False)
        assert p_off.route is not None and p_off.route_index is not None
        out["samples"].append(720 * k)
        out["stages"].append(len(p_off.route_index))
        out["grid"].append(float(p_off.route.cost))
        out["smooth"].append(objective_at(off, machine, p_off))
        out["t_off"].append(float(p_off.trajectory.duration))
        out["t_on"].append(float(p_on.trajectory.duration))
        out["dp_s"].append(time.perf_counter() - t0)
        print(
            f"  psi_samples {720 * k:6d}: stages {out['stages'][-1]}, grid {out['grid'][-1]:.6f}, "
            f"smoothed {out['smooth'][-1]:.6f}, lay-up {out['t_off'][-1]:.4f} / {out['t_on'][-1]:.4f} s "
            f"({out['dp_s'][-1]:.1f} s)",
            flush=True,
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", type=int, default=5, help="grid levels, 720 x 2^i (default 5: up to 16x)")
    parser.add_argument("--quick", action="store_true", help="the default course only")
    parser.add_argument("--out", default="docs", help="folder of convergence.md / convergence.png (default docs)")
    args = parser.parse_args()
    warnings.simplefilter("ignore", SteeringRadiusWarning)
    base = Config()
    cases = [("default", base)]
    if not args.quick:
        by_name = {c.name: c for c in suite(base)}
        cases += [(name, by_name[name].config(base)) for name in COURSES]
    results = {}
    t_all = time.perf_counter()
    for name, cfg in cases:
        print(name, flush=True)
        results[name] = run_course(cfg, args.levels)
    wall = time.perf_counter() - t_all
    header = (
        "| course | stages | quantity | "
        + " | ".join(f"{720 * 2**i}" for i in range(args.levels))
        + " | limit (+-) | order p | default's gap | grid within 0.5 % |"
    )
    rows = [header, "|" + "---|" * (args.levels + 7)]
    labels = {"grid": "objective on grid", "smooth": "objective on smoothed psi(s)", "t_off": "lay-up, pace off [s]"}
    labels["t_on"] = "lay-up, pace on [s]"
    fig = Figure(figsize=(12, 4.2))
    axes = [fig.add_subplot(1, 3, i + 1) for i in range(3)]
    summary = []
    for name, res in results.items():
        for key, label in labels.items():
            vals = res[key]
            limit, err, p = richardson(vals)
            gaps = [v / limit - 1.0 for v in vals]
            # the coarsest grid from which every finer one stays within GAP too
            within = next((res["samples"][i] for i in range(len(gaps)) if all(abs(g) <= GAP for g in gaps[i:])), None)
            rows.append(
                f"| {name} | {res['stages'][0]} | {label} | "
                + " | ".join(f"{v:.5f}" for v in vals)
                + f" | {limit:.5f} (+-{err:.1e}) | {'-' if p is None else f'{p:.2f}'} | {gaps[0] * 100:+.2f} % | "
                + (f"{within}" if within is not None else f"> {res['samples'][-1]}")
                + " |"
            )
            summary.append((name, key, gaps[0], err / abs(limit)))
            ax = axes[{"grid": 0, "smooth": 1, "t_off": 2, "t_on": 2}[key]]
            gap_pct = np.abs(np.array(gaps[:-1])) * 100
            if key != "t_off":
                ax.loglog(res["samples"][:-1], np.maximum(gap_pct, 1e-3), "o-", ms=3, label=name)
    titles = ("DP objective on its grid", "objective on the smoothed psi(s)", "lay-up time, pace on")
    for ax, title in zip(axes, titles, strict=True):
        ax.axhline(GAP * 100, color="k", ls="--", lw=0.8)
        ax.set_title(title + ": |gap to the limit| [%]", fontsize=8)
        ax.set_xlabel("plan.psi_samples (plan.min_band = psi_samples / 180)", fontsize=7)
        ax.grid(alpha=0.3, which="both")
        ax.set_xticks([720 * 2**i for i in range(args.levels - 1)], [str(720 * 2**i) for i in range(args.levels - 1)])
        ax.minorticks_off()
        ax.set_ylim(bottom=5e-4)
        ax.tick_params(labelsize=7)
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "convergence.png", dpi=100)
    checks = ", ".join(f"{n} {r['check'][0]:.1e}" for n, r in results.items())
    stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    machine_txt = f"{platform.node()}, {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs (shared)"
    worst = max(summary, key=lambda s: abs(s[2]))

    def spread(key: str) -> str:
        g = [abs(x[2]) * 100 for x in summary if x[1] == key]
        ok = sum(1 for v in g if v <= GAP * 100)
        return f"{min(g):.2f}..{max(g):.2f} % (within 0.5 % on {ok} of {len(g)} courses)"

    findings = [
        f"- The default grid's |gap| to the continuous limit: objective on the grid {spread('grid')}; "
        f"on the smoothed psi(s) {spread('smooth')}; lay-up time, pace off {spread('t_off')}; "
        f"pace on {spread('t_on')}.",
        "- Column *grid within 0.5 %*: the coarsest psi_samples from which every finer level stays within 0.5 % "
        "of the limit.",
        '- Where the order is "-" (steps that grow or change sign: the route changes class, or the lay-up time is '
        "noise at the 1e-3 level) the limit is the finest value, so that row's last column is the finest grid "
        "by construction and its uncertainty is the last step.",
    ]
    text = "\n".join(
        [
            "# Convergence of the route with the psi grid",
            "",
            f"Made by `python benchmarks/bench_convergence.py --levels {args.levels}` on {stamp}, {machine_txt}, "
            f"in {wall:.0f} s. The method and its reasons are the script's docstring.",
            "",
            'Keys varied: `plan.psi_samples = 720 k` and `plan.min_band = 4 k` (k = 1..16), `plan.search = "full"`; '
            "the DP stages held at the default grid's (column *stages*). The limit is a Richardson extrapolation "
            "from the three finest levels; *default's gap* is the 720-sample value against it." + HELD,
            "",
            f"Evaluator check (objective of the unsmoothed route against the DP's route cost, relative): {checks}.",
            "",
            *rows,
            "",
            f"Largest default gap: {worst[0]}, {worst[1]}: {worst[2] * 100:+.2f} %.",
            "",
            *findings,
            "",
            "![convergence](convergence.png)",
            "",
        ]
    )
    (out / "convergence.md").write_text(text, encoding="utf-8")
    (out / "convergence.json").write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
