"""``afpsim part --out DIR``: lay up the whole part.

Stages: plies -> every course planned in both directions on the executor
(serial, process pool or Ray) -> sequencing per ply (chain DP vs naive
order) -> part program and tow events -> MuJoCo simulation of the whole
program -> recording -> part.png -> report.json. Everything is staged and
published only when every stage succeeded.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from afpsim.app.executors import executor
from afpsim.app.part_plan import PartPlan, part_machine, plan_part, transit_limits, with_part_machine
from afpsim.app.ply import courses_table
from afpsim.config import Config
from afpsim.contracts import (
    COURSES_FILE,
    COURSES_HEADER,
    EVENTS_FILE,
    EVENTS_HEADER,
    PART_FIGURE,
    PART_PROGRAM_FILE,
    PART_PROGRAM_HEADER,
    RECORDING_FILE,
    REPORT_FILE,
    SIMULATED_PATH_FILE,
    TOWS_FILE,
    TOWS_HEADER,
)
from afpsim.files import OutputDir, jsonable, write_csv, write_json, write_text
from afpsim.layup import PlyLayout, analyse_coverage, build_plies
from afpsim.mandrel import SDuct
from afpsim.planning.part_program import PHASES, PartProgram, TowEvents, build_part_program, tow_events
from afpsim.planning.sequencing import PlySequence

PROGRAM_HEADER = PART_PROGRAM_HEADER


def write_program_csv(path: Path, program: PartProgram) -> None:
    """``part_program.csv``: the phase by name, ``s`` empty off lay-up."""
    num = np.column_stack([program.t, program.q])
    body = [",".join(f"{v:.12g}" for v in row) for row in num]
    phase = np.array(PHASES)[program.phase]
    s = np.where(np.isnan(program.s), "", np.char.mod("%.12g", np.nan_to_num(program.s)))
    lines = [
        f"{a},{p},{c},{ph},{sv}"
        for a, p, c, ph, sv in zip(body, program.ply.tolist(), program.course.tolist(), phase, s, strict=True)
    ]
    write_text(path, ",".join(PROGRAM_HEADER) + "\n" + "\n".join(lines) + "\n")


def write_events_csv(path: Path, ev: TowEvents) -> None:
    """``events.csv``: ``t,ply,course,tow,event`` with event ``add`` or ``cut``."""
    lines = [
        f"{t:.12g},{p},{c},{k},{'add' if a else 'cut'}"
        for t, p, c, k, a in zip(ev.t, ev.ply.tolist(), ev.course.tolist(), ev.tow.tolist(), ev.add, strict=True)
    ]
    write_text(path, ",".join(EVENTS_HEADER) + "\n" + "\n".join(lines) + "\n")


def _ply_row(
    ply: PlyLayout, seq: PlySequence, naive: PlySequence, ev: TowEvents, layout: dict[str, Any]
) -> dict[str, Any]:
    cuts = int(np.count_nonzero((ev.ply == ply.index) & ~ev.add))
    return {
        "index": ply.index,
        "angle_deg": ply.angle_deg,
        "strategy": ply.strategy,
        "courses": len(ply.courses),
        **{
            k: layout.get(k)
            for k in (
                "gap_area_share",
                "overlap_area_share",
                "max_gap_width_mm",
                "max_overlap_width_mm",
                "max_angle_deviation_deg",
                "ply_area_m2",
            )
        },
        "tow_cuts": layout.get("tow_cuts"),
        "cut_events": cuts,
        "layup_time_s": seq.layup_time_s,
        "transit_time_s": seq.transit_time_s,
        "total_time_s": seq.total_time_s,
        "efficiency": seq.layup_time_s / seq.total_time_s,
        "seams": sum(len(p.segments) - 1 for p in seq.picks),
        "safe_retracts": sum(t.safe for t in seq.transits) + int(seq.entry is not None and seq.entry.safe),
        **_transit_clearance(seq.transits_all),
        "order": [[p.course, "reverse" if p.reverse else "forward", math.degrees(p.offset_rad)] for p in seq.picks],
        "transit_move_time_s": seq.move_time_s,
        "transits": len(seq.transits_all),
        "naive_transit_move_time_s": naive.move_time_s,
        "naive_layup_time_s": naive.layup_time_s,
        "naive_transit_time_s": naive.transit_time_s,
        "naive_total_time_s": naive.total_time_s,
    }


def _transit_clearance(transits: Any) -> dict[str, Any]:
    """The clearance of every transit of a ply (the entry, those between courses, the seams) [mm].

    The least clearance and the body that has it, the least margin of a body
    over its own minimum (>= 0: every body clear), and every body's least.
    """
    if not transits:
        return {"min_transit_clearance_mm": math.inf, "min_transit_clearance_body": None}
    worst = min(transits, key=lambda t: t.clearance_m)
    per_body: dict[str, float] = {}
    for t in transits:
        for name, c in t.body_clearances_m.items():
            per_body[name] = min(per_body.get(name, math.inf), 1e3 * c)
    return {
        "min_transit_clearance_mm": 1e3 * worst.clearance_m,
        "min_transit_clearance_body": worst.clearance_body,
        "min_transit_margin_mm": 1e3 * min(t.margin_m for t in transits),
        "transit_clearance_by_body_mm": per_body,
    }


def part_report(cfg: Config, plan: PartPlan, ev: TowEvents, coverage: list[dict[str, Any]]) -> dict[str, Any]:
    """The ``part`` section of report.json (DESIGN.md section 7) plus efficiency and deposition rate.

    ``coverage``: per ply, the layup issue's coverage figures (:class:`afpsim.layup.PlySummary` as JSON).
    """
    rows = zip(plan.plies, plan.sequences, plan.naive, coverage, strict=True)
    plies = [_ply_row(p, s, n, ev, c) for p, s, n, c in rows]
    lay = sum(r["layup_time_s"] for r in plies)
    tra = sum(r["transit_time_s"] for r in plies)
    naive_tra = sum(r["naive_transit_time_s"] for r in plies)
    area = float(np.sum(ev.laid[:, 4] - ev.laid[:, 3]) * cfg.process.tow_width_m) if len(ev.laid) else 0.0
    mass = area * cfg.part.tow_areal_weight_kg_m2
    n_jobs = len(plan.results)
    return {
        "plies": plies,
        "courses": sum(r["courses"] for r in plies),
        "layup_time_s": lay,
        "transit_time_s": tra,
        "total_time_s": lay + tra,
        "efficiency": lay / (lay + tra),
        "laid_area_m2": area,
        "laid_mass_kg": mass,
        "tow_areal_weight_kg_m2": cfg.part.tow_areal_weight_kg_m2,
        "deposition_rate_kg_h": mass / ((lay + tra) / 3600.0),
        "naive_transit_time_s": naive_tra,
        "naive_total_time_s": lay + sum(r["naive_layup_time_s"] - r["layup_time_s"] for r in plies) + naive_tra,
        "transit_ratio_vs_naive": tra / naive_tra if naive_tra > 0 else None,
        "move_ratio_vs_naive": sum(r["transit_move_time_s"] for r in plies)
        / max(sum(r["naive_transit_move_time_s"] for r in plies), 1e-9),
        "tow_events": int(ev.t.size),
        "planning": {
            "jobs": n_jobs,
            "executor": cfg.part.executor,
            "workers": cfg.part.workers,
            "plan_s": plan.timings["plan_s"],
            "sequence_s": plan.timings["sequence_s"],
            "wall_per_job_s": plan.timings["plan_s"] / max(n_jobs, 1),
        },
        "clearance_model": "transits: every body (roller sphere vs part.clearance_m; nose, head body, "
        "wrist housings and ram vs their head.*_min_clearance_m) on every joint-move sample, vs the analytic "
        "S-duct and its axle stubs (afpsim.proxies)",
        "mandrel": "continuous (part.continuous_mandrel)" if cfg.part.continuous_mandrel else "limited",
    }


def _simulate(
    cfg: Config,
    out: OutputDir,
    program: PartProgram,
    plies: tuple[PlyLayout, ...],
    report: dict[str, Any],
    progress: Any,
) -> Any:
    from afpsim.scene import stage_scene
    from afpsim.sim.part import simulate_part
    from afpsim.sim.simulate import write_simulated_path_csv

    machine = part_machine(cfg)
    assets, _, model = stage_scene(cfg, machine, out)
    sim = simulate_part(model, machine, program, plies, cfg, duct=assets.duct, progress=progress)
    write_simulated_path_csv(out.path(SIMULATED_PATH_FILE), sim.result)
    report["simulation"] = sim.report()
    return model, assets, sim


def run_part(
    cfg: Config, out_dir: str | Path, *, quiet: bool = True, simulate: bool = True, plies: list[PlyLayout] | None = None
) -> dict[str, Any]:
    """Plan, sequence, program, simulate and record the whole part; write every file and report.json.

    Raises:
        PartInfeasibleError: naming every course no direction can lay (nothing is written).
        ConfigError: a bad option (nothing is written).
    """
    from afpsim.app.run import Progress, versions
    from afpsim.output.part_figure import plot_part

    start = time.perf_counter()
    cfg = with_part_machine(cfg)
    progress = Progress(not quiet)
    plies_t = tuple(plies if plies is not None else build_plies(cfg))
    with progress.stage("plan") as update:
        with executor(cfg.part.executor, cfg.part.workers, cfg.part.ray_address) as run:
            plan = plan_part(cfg, plies_t, run, lambda done, n: update(done / n))
    machine = part_machine(cfg)
    program = build_part_program(
        machine, SDuct.from_config(cfg.mandrel), plan.sequences, transit_limits(cfg, machine), cfg.scene.timestep_s
    )
    ev = tow_events(program, [p.tows for p in plies_t])
    t0 = time.perf_counter()
    coverage = [jsonable(analyse_coverage(cfg, p).summary) for p in plies_t]
    t_coverage = time.perf_counter() - t0
    report: dict[str, Any] = {
        "part": part_report(cfg, plan, ev, coverage),
        "config": dataclasses.asdict(cfg),
        "versions": versions(),
    }
    with OutputDir(out_dir) as out:
        write_csv(out.path(COURSES_FILE), COURSES_HEADER, courses_table(list(plies_t)))
        write_csv(out.path(TOWS_FILE), TOWS_HEADER, ev.laid)
        write_program_csv(out.path(PART_PROGRAM_FILE), program)
        write_events_csv(out.path(EVENTS_FILE), ev)
        if simulate:
            with progress.stage("simulate") as update:
                model, assets, sim = _simulate(cfg, out, program, plies_t, report, update)
            with progress.stage("record") as update:
                from afpsim.output.part_record import write_part_recording

                report["recording"] = write_part_recording(
                    out.path(RECORDING_FILE), model, assets.mesh_stl, program, sim, plies_t, ev, cfg, progress=update
                )
        plot_part(
            program,
            [p.angle_deg for p in plies_t],
            {
                "layup_time_s": sum(n.layup_time_s for n in plan.naive),
                "transit_time_s": sum(n.transit_time_s for n in plan.naive),
            },
            out.path(PART_FIGURE),
        )
        report["timings"] = {**plan.timings, "coverage_s": t_coverage, "total_s": time.perf_counter() - start}
        write_json(out.path(REPORT_FILE), report)
    return report


def part_summary(report: dict[str, Any]) -> str:
    """A short table: per ply and total courses, times, efficiency, sequencer gain; the simulation figures."""
    p = report["part"]
    lines = ["ply  angle  courses  lay-up[s]  transit[s]  total[s]  eff.  naive transit[s]"]
    for r in p["plies"]:
        lines.append(
            f"{r['index']:>3}  {r['angle_deg']:+5.0f}  {r['courses']:>7}  {r['layup_time_s']:9.1f}  "
            f"{r['transit_time_s']:10.1f}  {r['total_time_s']:8.1f}  {r['efficiency']:.2f}  "
            f"{r['naive_transit_time_s']:10.1f}"
        )
    lines.append(
        f"all  {'':5}  {p['courses']:>7}  {p['layup_time_s']:9.1f}  {p['transit_time_s']:10.1f}  "
        f"{p['total_time_s']:8.1f}  {p['efficiency']:.2f}  {p['naive_transit_time_s']:10.1f}"
    )
    lines.append(
        f"transit vs naive order: {p['transit_ratio_vs_naive']:.3f}; deposition {p['deposition_rate_kg_h']:.2f} kg/h"
    )
    sim = report.get("simulation")
    if sim:
        lines.append(
            f"simulation: in-plane <= {sim['max_in_plane_err_mm']:.4f} mm, "
            f"tool axis <= {sim['max_tool_axis_err_deg']:.4f} deg, "
            f"force in band >= {100 * sim['min_force_within_band_share']:.1f} %, lift-offs {sim['liftoffs']}, "
            f"contact off the part {sim['contact_steps_off_part']} steps, RTF {sim['real_time_factor']:.1f}x"
        )
    return "\n".join(lines)
