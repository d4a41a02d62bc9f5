"""``afpsim part --program FILE.nc --out DIR``: a part program as the controller runs it, checked, then simulated.

The program is parsed in the profile's dialect (:mod:`afpsim.output.nc_read`)
and run through the controller model (:mod:`afpsim.output.controller`, linear
joint interpolation at the inverse-time feeds with the profile's parabolic
blends) over the whole part. Before anything is simulated:

- the controller's velocities and accelerations must be inside the machine's
  limits (:class:`InfeasiblePathError`, exit 3, naming the line);
- every lay-up section (``SECTION LAYUP PLY p COURSE c``), run rest to rest
  as it is programmed (settle dwell before, retract after), must stay within
  ``post.chord_tolerance_m`` / ``post.angle_tolerance_deg`` of that course of
  the ply book the configuration describes (:class:`NCProgramError`, exit 2,
  naming the line).

The joint trajectory is the controller's motion sampled at the scene's
timestep; its rows get the phase and the ply / course of the block they lie
in. On lay-up rows the course arc length ``s`` is the nearest course point to
the TCP; off lay-up the stand-off is the TCP's distance from the nearest
lay-up end (the programmed approach and retract run along the tool axis).
The part simulation (:func:`afpsim.sim.part.simulate_part`) then measures
every lay-up against its course's desired poses at that ``s``; the folder
gets ``scene.xml``, its mesh, ``simulated_path.csv`` and ``report.json``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from afpsim.config import Config
from afpsim.contracts import REPORT_FILE, SIMULATED_PATH_FILE
from afpsim.errors import ConfigError
from afpsim.kinematics import T_mandrel_tcp
from afpsim.machine import Machine
from afpsim.nc_profile import load_nc_profile
from afpsim.output.chord import CourseReference
from afpsim.output.nc_read import NCProgram, NCProgramError, read_program
from afpsim.output.replay import check_layup, controller_limits
from afpsim.planning.part_program import APPROACH, LAYUP, RETRACT, SETTLE, TRANSIT, LayupSpan, PartProgram

FloatArray = NDArray[np.float64]

_PHASE = {"layup": LAYUP, "retract": RETRACT, "transit": TRANSIT, "approach": APPROACH, "settle": SETTLE}


def _label(program: NCProgram, k: int) -> tuple[int, int]:
    words = program.label[k].split()
    try:
        return int(words[1]), int(words[3])
    except (IndexError, ValueError):
        raise NCProgramError(
            program.source, int(program.lines[k]), f"section label {program.label[k]!r}; allowed: 'PLY p COURSE c'"
        ) from None


def layup_sections(program: NCProgram) -> list[tuple[int, int]]:
    """``(first, last)`` block point indices of every lay-up section (``first`` is the point it starts from)."""
    idx = program.points("layup")
    if idx.size == 0:
        raise NCProgramError(program.source, 1, "no 'SECTION LAYUP' comment; allowed: a program from afpsim post")
    cut = np.flatnonzero(np.diff(idx) > 1)
    starts = [int(idx[0]), *(int(idx[c + 1]) for c in cut)]
    ends = [*(int(idx[c]) for c in cut), int(idx[-1])]
    return [(a - 1, b) for a, b in zip(starts, ends, strict=True)]


def check_part_program(program: NCProgram, cfg: Config, machine: Machine, plies: Any) -> dict[str, Any]:
    """The limits (exit 3) and the chord tolerance on every lay-up (exit 2); see the module docstring."""
    profile = load_nc_profile(cfg.post.profile or None)
    limits = controller_limits(program, machine, profile)
    post = cfg.post
    worst_d, worst_a = 0.0, 0.0
    for first, last in layup_sections(program):
        ply, course = _label(program, last)
        if not (0 <= ply < len(plies) and 0 <= course < len(plies[ply].courses)):
            raise NCProgramError(
                program.source, int(program.lines[last]), f"ply {ply} course {course} is not in this ply book"
            )
        ref = CourseReference(plies[ply].courses[course], spacing=min(1.0e-4, 0.5 * post.check_spacing_m))
        _, d_max, a_max = check_layup(program, machine, profile, post, ref, first, last, f"ply {ply} course {course}")
        worst_d, worst_a = max(worst_d, d_max), max(worst_a, a_max)
    return {
        **limits,
        "max_chord_deviation_mm": worst_d * 1e3,
        "max_chord_tool_axis_deg": math.degrees(worst_a),
        "controller": f"linear joint interpolation, {profile.blending} blends at the acceleration limits, at most "
        f"{profile.blend_fraction:g} x the shorter block",
    }


def rebuild_part_program(program: NCProgram, cfg: Config, machine: Machine, plies: Any) -> PartProgram:
    """The controller's motion over the whole program as a :class:`PartProgram` at the scene's timestep."""
    profile = load_nc_profile(cfg.post.profile or None)
    motion = program.motion(machine, profile.blend_fraction)
    h = cfg.scene.timestep_s
    t: FloatArray = np.arange(int(math.floor(program.T[-1] / h + 1e-9)) + 1, dtype=np.float64) * h
    q = motion.sample(t - motion.t0)[0]
    # the block each row lies in: the first block point at or after it (row 0: the first block)
    k = np.clip(np.searchsorted(program.T, t - 1e-12), 1, len(program.T) - 1)
    phase_names = np.array(program.phase)[k]
    unknown = sorted(set(phase_names.tolist()) - set(_PHASE))
    if unknown:
        raise NCProgramError(program.source, 1, f"section {unknown[0]!r}; allowed: {', '.join(_PHASE)}")
    phase = np.array([_PHASE[p] for p in phase_names], dtype=np.int8)
    labels = [_label(program, int(i)) for i in range(1, len(program.T))]
    ply = np.array([labels[i - 1][0] for i in k], dtype=np.int64)
    course = np.array([labels[i - 1][1] for i in k], dtype=np.int64)
    p = T_mandrel_tcp(machine, q)[:, :3, 3]
    s = np.full(t.size, np.nan)
    layup = phase == LAYUP
    edges = np.flatnonzero(np.diff(np.concatenate([[0], layup.astype(np.int8), [0]])))
    spans = []
    for r0, r1 in zip(edges[::2], edges[1::2], strict=True):
        pl, co = int(ply[r0]), int(course[r0])
        c = plies[pl].courses[co]
        ref = CourseReference(c)
        _, i = ref._tree.query(p[r0:r1])
        s[r0:r1] = ref.arc[i]
        spans.append(LayupSpan(pl, co, bool(np.median(np.diff(s[r0:r1])) < 0.0), int(r0), int(r1)))
    standoff = np.zeros(t.size)
    ends = np.flatnonzero(np.isin(phase, (LAYUP, SETTLE)))
    away = np.flatnonzero(~np.isin(phase, (LAYUP, SETTLE)))
    if away.size and ends.size:
        j = np.clip(np.searchsorted(ends, away), 0, ends.size - 1)
        jb = np.clip(j - 1, 0, ends.size - 1)
        near = np.where(np.abs(ends[j] - away) < np.abs(ends[jb] - away), ends[j], ends[jb])
        standoff[away] = np.linalg.norm(p[away] - p[near], axis=1)
    return PartProgram(t, q, ply, course, phase, s, standoff, h, tuple(spans))


def replay_part(cfg: Config, program_file: str | Path, out_dir: str | Path, quiet: bool = True) -> dict[str, Any]:
    """``afpsim part --program FILE.nc``: check, rebuild, simulate; write the simulated path and report.json."""
    from afpsim.app.part_plan import part_machine, with_part_machine
    from afpsim.app.run import Progress, versions
    from afpsim.budgets import check_duration
    from afpsim.files import OutputDir, write_json
    from afpsim.layup import build_plies
    from afpsim.mandrel import SDuct
    from afpsim.scene import stage_scene
    from afpsim.sim.part import simulate_part
    from afpsim.sim.simulate import write_simulated_path_csv

    start = time.perf_counter()
    cfg = with_part_machine(cfg)
    machine = part_machine(cfg)
    profile = load_nc_profile(cfg.post.profile or None)
    program = read_program(program_file, profile, machine, max_tows=cfg.process.tow_count, expect="part")
    check_duration(cfg, f"program {program.source}: duration [s]", float(program.T[-1]))
    plies = build_plies(cfg)
    check = check_part_program(program, cfg, machine, plies)
    part = rebuild_part_program(program, cfg, machine, plies)
    if not part.layups:
        raise ConfigError(f"program {program_file}: no lay-up rows; allowed: a part program from afpsim post")
    progress = Progress(not quiet)
    report: dict[str, Any] = {
        "program": {
            "source": str(program_file),
            "profile": program.profile,
            "motion_blocks": program.motion_blocks,
            "tow_events": sum(e.kind in ("tow_add", "tow_cut") for e in program.events),
            "time_s": float(program.T[-1]),
            "rows": int(part.t.size),
            **check,
        },
        "config": dataclasses.asdict(cfg),
        "versions": versions(),
    }
    with OutputDir(out_dir) as out:
        assets, _, model = stage_scene(cfg, machine, out)
        with progress.stage("simulate") as update:
            sim = simulate_part(model, machine, part, plies, cfg, duct=SDuct.from_config(cfg.mandrel), progress=update)
        write_simulated_path_csv(out.path(SIMULATED_PATH_FILE), sim.result)
        report["simulation"] = sim.report()
        report["timings"] = {"total_s": time.perf_counter() - start}
        write_json(out.path(REPORT_FILE), report)
    return report
