"""The rerun recording of a placement, saved headless to ``recording.rrd`` (DESIGN.md section 5).

Entities:

- ``world/cell``: the fixed machine frame (floor, stocks, rails), static.
- ``world/mandrel``: the mandrel frame M, a transform turning with the
  simulated q1; under it (in M, so they stay on the part) ``mesh`` (the
  visual mandrel mesh), ``desired_path`` (the course, static),
  ``simulated_path`` (the simulated nip so far) and ``tow_band`` (the band
  laid so far, from the simulated nip and roller axis).
- ``world/robot/<body>``: every moving body of the cell, a world transform
  from the simulated joints with its geometry under ``geometry``.
- ``plots/joints/<joint>``, ``plots/tracking_error/<joint>_<unit>``,
  ``plots/errors/...``, ``plots/force/...``: scalar series at every control
  step.

Timelines: ``sim_time`` (seconds on the plan's clock, negative during the
approach) and ``waypoint`` (the last course sample passed). Body poses and the
growing path are logged at ``sim.record_rate_hz``, the band at a fifth of it.
"""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import mujoco
import numpy as np
import rerun as rr
import trimesh
from numpy.typing import NDArray

from afpsim.contracts import JOINT_NAMES, MANDREL_BODY
from afpsim.files import atomic_path
from afpsim.kinematics import quat_wxyz_to_matrix
from afpsim.paths import Course
from afpsim.sim.program import COURSE
from afpsim.sim.simulate import SimResult

FloatArray = NDArray[np.float64]

APPLICATION_ID = "afpsim"
SIM_TIME = "sim_time"
WAYPOINT = "waypoint"
_BAND_LIFT_M = 3e-4
"""The band is drawn this far outside the surface so the mandrel mesh does not hide it [m]."""
_DESIRED = (40, 110, 230, 255)
_SIMULATED = (235, 60, 40, 255)
_BAND = (250, 190, 40, 255)
_UNITS = {"mandrel": "mrad", "x": "mm", "y": "mm", "z": "mm", "wrist1": "mrad", "wrist2": "mrad", "wrist3": "mrad"}


def geom_mesh(model: mujoco.MjModel, g: int) -> trimesh.Trimesh | None:
    """A primitive geom as a triangle mesh in its body's frame (None for kinds not drawn)."""
    kind = model.geom_type[g]
    size = model.geom_size[g]
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        mesh = trimesh.creation.box(extents=2.0 * size)
    elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        mesh = trimesh.creation.cylinder(radius=size[0], height=2.0 * size[1], sections=48)
    elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        mesh = trimesh.creation.capsule(radius=size[0], height=2.0 * size[1], count=[24, 24])
    elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    elif kind == mujoco.mjtGeom.mjGEOM_PLANE:
        mesh = trimesh.creation.box(extents=[2.0 * size[0], 2.0 * size[1], 1e-3])
    else:
        return None
    T = np.eye(4)
    T[:3, :3] = quat_wxyz_to_matrix(model.geom_quat[g])
    T[:3, 3] = model.geom_pos[g]
    mesh.apply_transform(T)
    return mesh


def _body_geometry(model: mujoco.MjModel, body: int) -> rr.Mesh3D | None:
    """All visible primitive geoms of a body merged into one vertex-coloured mesh (body frame)."""
    parts, colours = [], []
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != body or model.geom_group[g] >= 3 or model.geom_rgba[g, 3] == 0.0:
            continue
        mesh = geom_mesh(model, g)
        if mesh is None:
            continue
        parts.append(mesh)
        colours.append(np.tile(np.round(model.geom_rgba[g] * 255).astype(np.uint8), (len(mesh.vertices), 1)))
    if not parts:
        return None
    merged = cast(trimesh.Trimesh, trimesh.util.concatenate(parts))
    return rr.Mesh3D(
        vertex_positions=np.asarray(merged.vertices, dtype=np.float32),
        triangle_indices=np.asarray(merged.faces, dtype=np.uint32),
        vertex_normals=np.asarray(merged.vertex_normals, dtype=np.float32),
        vertex_colors=np.vstack(colours),
    )


def _mandrel_mesh(mesh_stl: bytes) -> rr.Mesh3D:
    mesh = cast(trimesh.Trimesh, trimesh.load(io.BytesIO(mesh_stl), file_type="stl", process=True))
    return rr.Mesh3D(
        vertex_positions=np.asarray(mesh.vertices, dtype=np.float32),
        triangle_indices=np.asarray(mesh.faces, dtype=np.uint32),
        vertex_normals=np.asarray(mesh.vertex_normals, dtype=np.float32),
        albedo_factor=(150, 180, 215, 255),
    )


def _body_poses(model: mujoco.MjModel, result: SimResult, steps: NDArray[np.int64]) -> tuple[FloatArray, FloatArray]:
    """World positions ``(n, nbody, 3)`` and quaternions (w, x, y, z) ``(n, nbody, 4)`` at the given steps."""
    data = mujoco.MjData(model)
    pos = np.empty((steps.size, model.nbody, 3))
    quat = np.empty((steps.size, model.nbody, 4))
    for i, k in enumerate(steps):
        data.qpos[:7] = result.q[k]
        data.qpos[7] = result.slide[k]
        mujoco.mj_kinematics(model, data)
        pos[i] = data.xpos
        quat[i] = data.xquat
    return pos, quat


def waypoint_index(t: FloatArray, t_waypoints: FloatArray) -> NDArray[np.int64]:
    """The last course sample passed at each time (0 before the course, the last one after it)."""
    out: NDArray[np.int64] = np.clip(np.searchsorted(t_waypoints, t, side="right") - 1, 0, len(t_waypoints) - 1)
    return out


def _path_samples(p: FloatArray, spacing: float) -> NDArray[np.int64]:
    """Indices along a polyline about ``spacing`` apart in arc length, first and last included."""
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    idx = np.unique(np.searchsorted(arc, np.arange(0.0, arc[-1], spacing)))
    out: NDArray[np.int64] = np.unique(np.append(idx, len(p) - 1))
    return out


def _band(p: FloatArray, R: FloatArray, width: float) -> rr.Mesh3D:
    """The tow band as a triangle strip: edges half a width either side of the nip along y_T."""
    lift = -_BAND_LIFT_M * R[:, :, 2]
    half = 0.5 * width * R[:, :, 1]
    left, right = p + lift + half, p + lift - half
    n = len(p)
    verts = np.empty((2 * n, 3), dtype=np.float32)
    verts[0::2], verts[1::2] = left, right
    i = np.arange(n - 1)
    tris = np.concatenate([np.stack([2 * i, 2 * i + 1, 2 * i + 2], 1), np.stack([2 * i + 1, 2 * i + 3, 2 * i + 2], 1)])
    return rr.Mesh3D(vertex_positions=verts, triangle_indices=tris.astype(np.uint32), albedo_factor=_BAND)


def write_recording(
    path: str | Path,
    model: mujoco.MjModel,
    mesh_stl: bytes,
    course: Course,
    result: SimResult,
    t_waypoints: FloatArray,
    *,
    record_rate_hz: float = 50.0,
    progress: Callable[[float], None] | None = None,
) -> dict[str, Any]:
    """Write the rerun recording of a simulated placement (atomically).

    Args:
        path: Target ``.rrd`` file.
        model: The simulated scene.
        mesh_stl: The visual mandrel mesh (binary STL, frame M).
        course: The desired course (drawn as ``desired_path``).
        result: The simulation.
        t_waypoints: Times at which the plan passes its waypoints [s], for
            the ``waypoint`` timeline.
        record_rate_hz: Rate of body poses and the growing path [Hz].
        progress: Called with the finished share (0..1).

    Returns:
        ``{"file", "bytes", "record_steps", "entities"}``.
    """
    report = progress or (lambda _x: None)
    t = result.t
    stride = max(1, round(1.0 / (record_rate_hz * float(t[1] - t[0]))))
    steps = np.unique(np.append(np.arange(0, t.size, stride), t.size - 1))
    wp_all = waypoint_index(t, t_waypoints)
    rec = rr.RecordingStream(APPLICATION_ID)
    # the wall clock of the logging says nothing about the placement: only sim_time and waypoint
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    with atomic_path(path) as tmp:
        rec.save(tmp)
        entities = _log_static(rec, model, mesh_stl, course)
        report(0.1)
        entities += _log_bodies(rec, model, result, steps, wp_all)
        report(0.3)
        entities += _log_growing_path(rec, result, course, steps, wp_all, lambda share: report(0.3 + 0.4 * share))
        report(0.7)
        entities += _log_series(rec, result, wp_all)
        rec.flush()
        rec.disconnect()
        size = os.path.getsize(tmp)
    report(1.0)
    return {"file": Path(path).name, "bytes": int(size), "record_steps": int(steps.size), "entities": entities}


def _log_static(rec: rr.RecordingStream, model: mujoco.MjModel, mesh_stl: bytes, course: Course) -> list[str]:
    """The world, the cell, the mandrel mesh and the desired path: logged once."""
    entities = []
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    cell = _body_geometry(model, 0)
    if cell is not None:
        rec.log("world/cell", cell, static=True)
        entities.append("world/cell")
    rec.log("world/mandrel/mesh", _mandrel_mesh(mesh_stl), static=True)
    stubs = _body_geometry(model, model.body(MANDREL_BODY).id)
    if stubs is not None:
        rec.log("world/mandrel/stubs", stubs, static=True)
    rec.log(
        "world/mandrel/desired_path",
        rr.LineStrips3D([course.p_mandrel_tcp], colors=[_DESIRED], radii=[0.0015], labels=["desired"]),
        static=True,
    )
    return [*entities, "world/mandrel/mesh", "world/mandrel/desired_path"]


def _log_bodies(
    rec: rr.RecordingStream,
    model: mujoco.MjModel,
    result: SimResult,
    steps: NDArray[np.int64],
    wp_all: NDArray[np.int64],
    timeline: str = WAYPOINT,
) -> list[str]:
    """Every moving body's geometry (once) and its pose at the recorded steps (columns).

    ``wp_all`` is the sequence timeline ``timeline`` at every step (the part recording's is ``course``).
    """
    entities = []
    pos, quat = _body_poses(model, result, steps)
    index = [rr.TimeColumn(SIM_TIME, duration=result.t[steps]), rr.TimeColumn(timeline, sequence=wp_all[steps])]
    mandrel = model.body(MANDREL_BODY).id
    for body in range(1, model.nbody):
        entity = "world/mandrel" if body == mandrel else f"world/robot/{model.body(body).name}"
        if body != mandrel:
            geometry = _body_geometry(model, body)
            if geometry is None:
                continue
            rec.log(f"{entity}/geometry", geometry, static=True)
        rec.send_columns(
            entity,
            indexes=index,
            columns=rr.Transform3D.columns(translation=pos[:, body], quaternion=quat[:, body][:, [1, 2, 3, 0]]),
        )
        entities.append(entity)
    return entities


def _log_growing_path(
    rec: rr.RecordingStream,
    result: SimResult,
    course: Course,
    steps: NDArray[np.int64],
    wp_all: NDArray[np.int64],
    progress: Callable[[float], None],
) -> list[str]:
    """The simulated path and the tow band, growing over the course and staying as they were when it ended."""
    t = result.t
    on_course = np.flatnonzero(result.phase == COURSE)
    picks = on_course[_path_samples(result.p_mandrel_tcp[on_course], course.spacing_m)]
    R_sim = quat_wxyz_to_matrix(result.quat_mandrel_tcp[picks])
    logged = np.unique(np.append(steps[(steps >= on_course[0]) & (steps <= on_course[-1])], on_course[-1]))
    for i, k in enumerate(logged):
        upto = int(np.searchsorted(picks, k, side="right"))
        if upto < 2:
            continue
        rec.set_time(SIM_TIME, duration=float(t[k]))
        rec.set_time(WAYPOINT, sequence=int(wp_all[k]))
        p = result.p_mandrel_tcp[picks[:upto]]
        strip = rr.LineStrips3D([p], colors=[_SIMULATED], radii=[0.001], labels=["simulated"])
        rec.log("world/mandrel/simulated_path", strip)
        if i % 5 == 0 or k == logged[-1]:
            rec.log("world/mandrel/tow_band", _band(p, R_sim[:upto], course.width_m))
        if i % 20 == 0:
            progress(i / len(logged))
    return ["world/mandrel/simulated_path", "world/mandrel/tow_band"]


def _log_series(rec: rr.RecordingStream, result: SimResult, wp_all: NDArray[np.int64]) -> list[str]:
    """Scalar series under ``plots/``: joints, tracking errors, path errors, force, compaction slide."""
    index = [rr.TimeColumn(SIM_TIME, duration=result.t), rr.TimeColumn(WAYPOINT, sequence=wp_all)]
    series: dict[str, FloatArray] = {}
    for j, name in enumerate(JOINT_NAMES):
        series[f"plots/joints/{name}"] = result.q[:, j]
        series[f"plots/tracking_error/{name}_{_UNITS[name]}"] = (result.q_ref[:, j] - result.q[:, j]) * 1e3
    series["plots/errors/in_plane_mm"] = result.in_plane_error * 1e3
    series["plots/errors/normal_offset_mm"] = result.normal_offset * 1e3
    series["plots/errors/tool_axis_deg"] = np.degrees(result.tool_axis_error)
    series["plots/force/contact_n"] = result.force
    series["plots/force/set_point_n"] = np.where(result.in_contact, result.force_set_n, 0.0)
    series["plots/compaction/slide_mm"] = result.slide * 1e3
    for entity, values in series.items():
        rec.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=values))
    return list(series)


def open_viewer(path: str | Path) -> str:
    """Open the rerun viewer on a recording, detached, when one can be shown.

    Returns:
        What happened, one line for the report.
    """
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "no display: open it with `rerun recording.rrd`"
    viewer = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    if not Path(viewer).exists():
        return "the rerun viewer is not installed: open it with `rerun recording.rrd`"
    subprocess.Popen([viewer, str(path)], start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return f"opened the rerun viewer on {path}"
