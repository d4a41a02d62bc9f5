"""The rerun recording of a whole part: the cell moving and the laminate growing.

Entities: ``world/cell`` and ``world/robot/<body>`` (as for one course, from
the simulated joints), ``world/mandrel`` (turning with the simulated q1) with
its mesh and ``laminate/ply_{i}/course_{j}``: the tows laid so far on that
course, one ribbon per tow segment, coloured by ply, drawn on the desired
course (tow k covers ``[(k - n/2) w, (k + 1 - n/2) w]`` along y_T) and cut at
the nip's arc length; its label names ply and course. Scalars under
``plots/``: the in-plane and tool-axis errors and the contact force on
lay-up rows. Timelines: ``sim_time`` and ``course`` (the number of the lay-up
in program order).

Size: a user must be able to open and share it, so what the eye cannot see
is decimated: body poses at ``sim.record_rate_hz``, scalars at
``part.plot_rate_hz`` (max over each window for the errors), the laminate
re-logged at ``part.laminate_record_rate_hz`` during lay-up with ribbon
vertices every 10 mm of arc length.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import rerun as rr
from numpy.typing import NDArray

from afpsim.config import Config
from afpsim.files import atomic_path
from afpsim.layup import PlyLayout
from afpsim.mandrel import SDuct
from afpsim.output.record import APPLICATION_ID, SIM_TIME, _body_geometry, _log_bodies, _mandrel_mesh
from afpsim.planning.part_program import LAYUP, PartProgram, TowEvents, desired_poses
from afpsim.sim.part import PartSimResult

FloatArray = NDArray[np.float64]
COURSE_TIMELINE = "course"
RIBBON_STEP_M = 0.01
_LIFT_M = 3e-4
_PLY_COLOURS = [(230, 80, 50, 255), (40, 120, 220, 255), (60, 170, 90, 255), (240, 180, 40, 255), (150, 80, 200, 255)]


def laminate_entity(ply: int, course: int) -> str:
    return f"world/mandrel/laminate/ply_{ply}/course_{course}"


def _ribbons(
    duct: SDuct, ply: PlyLayout, course: int, width: float, n_tows: int, segs: FloatArray, nip: float, reverse: bool
) -> rr.Mesh3D | None:
    """Ribbons of the tow segments ``segs`` (tow, s_start, s_end) laid by the time the nip is at ``nip`` [m]."""
    c = ply.courses[course]
    verts: list[FloatArray] = []
    tris: list[NDArray[np.int64]] = []
    for tow, a, b in segs:
        a, b = (max(a, nip), b) if reverse else (a, min(b, nip))
        if b - a < 1e-6:
            continue
        s = np.unique(np.append(np.arange(a, b, RIBBON_STEP_M), b))
        T = desired_poses(duct, c, s)
        y, p = T[:, :3, 1], T[:, :3, 3] - _LIFT_M * T[:, :3, 2]
        k = int(tow)
        left, right = p + ((k - n_tows / 2) * width) * y, p + ((k + 1 - n_tows / 2) * width) * y
        base = int(sum(len(v) for v in verts))
        v = np.empty((2 * len(s), 3))
        v[0::2], v[1::2] = left, right
        i = np.arange(len(s) - 1)
        tri = np.concatenate(
            [np.stack([2 * i, 2 * i + 1, 2 * i + 2], 1), np.stack([2 * i + 1, 2 * i + 3, 2 * i + 2], 1)]
        )
        verts.append(v)
        tris.append(tri + base)
    if not verts:
        return None
    return rr.Mesh3D(
        vertex_positions=np.vstack(verts).astype(np.float32),
        triangle_indices=np.vstack(tris).astype(np.uint32),
        albedo_factor=_PLY_COLOURS[ply.index % len(_PLY_COLOURS)],
    )


def write_part_recording(
    path: str | Path,
    model: mujoco.MjModel,
    mesh_stl: bytes,
    program: PartProgram,
    sim: PartSimResult,
    plies: tuple[PlyLayout, ...],
    events: TowEvents,
    cfg: Config,
    *,
    progress: Callable[[float], None] | None = None,
) -> dict[str, Any]:
    """Write the part's recording (atomically); returns ``{"file", "bytes", "laminate_logs", "tow_segments"}``."""
    report = progress or (lambda _x: None)
    duct = SDuct.from_config(cfg.mandrel)
    result = sim.result
    t = program.t
    h = program.timestep
    stride = max(1, round(1.0 / (cfg.sim.record_rate_hz * h)))
    steps = np.unique(np.append(np.arange(0, t.size, stride), t.size - 1))
    span_of_row = np.full(t.size, -1)
    for n, sp in enumerate(program.layups):
        span_of_row[sp.row0 : sp.row1] = n
    course_seq = np.maximum.accumulate(np.where(span_of_row >= 0, span_of_row, 0))
    rec = rr.RecordingStream(APPLICATION_ID)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    n_logs = 0
    with atomic_path(path) as tmp:
        rec.save(tmp)
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        cell = _body_geometry(model, 0)
        if cell is not None:
            rec.log("world/cell", cell, static=True)
        rec.log("world/mandrel/mesh", _mandrel_mesh(mesh_stl), static=True)
        _log_bodies(rec, model, result, steps, course_seq, COURSE_TIMELINE)
        report(0.2)
        w, n_tows = cfg.process.tow_width_m, cfg.process.tow_count
        every = max(1, round(1.0 / (cfg.part.laminate_record_rate_hz * h)))
        for n, sp in enumerate(program.layups):
            ply = plies[sp.ply]
            s = program.s[sp.row0 : sp.row1]
            lo, hi = float(s.min()), float(s.max())
            laid = events.laid
            mask = (laid[:, 0] == sp.ply) & (laid[:, 1] == sp.course) & (laid[:, 3] < hi) & (laid[:, 4] > lo)
            segs = laid[mask][:, 2:5]
            rows = np.unique(np.append(np.arange(sp.row0, sp.row1, every), sp.row1 - 1))
            for k in rows:
                rec.set_time(SIM_TIME, duration=float(t[k]))
                rec.set_time(COURSE_TIMELINE, sequence=n)
                mesh = _ribbons(duct, ply, sp.course, w, n_tows, segs, float(program.s[k]), sp.reverse)
                if mesh is not None:
                    rec.log(laminate_entity(sp.ply, sp.course) + f"/seg_{n}", mesh)
                    n_logs += 1
            rec.log(
                laminate_entity(sp.ply, sp.course) + f"/tows_{n}",
                _centrelines(duct, ply, sp.course, w, n_tows, segs, lo, hi),
            )
            T0 = desired_poses(duct, ply.courses[sp.course], np.array([s[0]]))
            rec.log(
                laminate_entity(sp.ply, sp.course) + "/label",
                rr.Points3D(T0[:, :3, 3], labels=[f"ply {sp.ply} course {sp.course}"], radii=0.004),
            )
            report(0.2 + 0.6 * (n + 1) / len(program.layups))
        plot = max(1, round(1.0 / (cfg.part.plot_rate_hz * h)))
        layup = np.flatnonzero(program.phase == LAYUP)
        picks = layup[::plot]
        index = [rr.TimeColumn(SIM_TIME, duration=t[picks]), rr.TimeColumn(COURSE_TIMELINE, sequence=course_seq[picks])]
        series = {
            "plots/errors/in_plane_mm": sim.in_plane_error[picks] * 1e3,
            "plots/errors/tool_axis_deg": np.degrees(sim.tool_axis_error[picks]),
            "plots/force/contact_n": result.force[picks],
        }
        for entity, values in series.items():
            rec.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=values))
        rec.flush()
        rec.disconnect()
        size = os.path.getsize(tmp)
    report(1.0)
    return {"file": Path(path).name, "bytes": int(size), "laminate_logs": n_logs, "tow_segments": int(len(events.laid))}


def _centrelines(
    duct: SDuct, ply: PlyLayout, course: int, width: float, n_tows: int, segs: FloatArray, lo: float, hi: float
) -> rr.LineStrips3D:
    """One strip per laid tow segment of the course: the tow's centreline (what a reader counts)."""
    c = ply.courses[course]
    strips = []
    for tow, a, b in segs:
        s = np.unique(np.append(np.arange(max(a, lo), min(b, hi), RIBBON_STEP_M), min(b, hi)))
        T = desired_poses(duct, c, s)
        strips.append(T[:, :3, 3] + ((int(tow) + 0.5 - n_tows / 2) * width) * T[:, :3, 1] - 2 * _LIFT_M * T[:, :3, 2])
    colour = _PLY_COLOURS[ply.index % len(_PLY_COLOURS)]
    return rr.LineStrips3D(strips, colors=[colour], radii=[0.0005])
