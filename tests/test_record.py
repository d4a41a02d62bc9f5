"""The rerun recording: read back with rerun.chunk.RrdReader, entity paths and timelines of DESIGN.md section 5."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from conftest import short_course
from rerun.chunk import RrdReader

from afpsim.config import Config
from afpsim.contracts import JOINT_NAMES
from afpsim.machine import Machine
from afpsim.output import record
from afpsim.output.record import SIM_TIME, WAYPOINT, open_viewer, waypoint_index, write_recording
from afpsim.planning.planner import Plan, plan_course
from afpsim.scene import SceneAssets, build_model, make_assets
from afpsim.sim.simulate import SimResult, simulate

pytestmark = pytest.mark.slow  # planning + MuJoCo pipelines

COURSE = short_course(s0_m=0.5, phi0_deg=0.0, trim_end_m=short_course().trim_end_m + 0.1)


@pytest.fixture(scope="module")
def setup(machine: Machine) -> tuple[mujoco.MjModel, SceneAssets, Plan, SimResult]:
    cfg = Config(course=COURSE)
    plan = plan_course(cfg, machine)
    assets = make_assets(cfg)
    model, _ = build_model(cfg, machine, assets)
    return model, assets, plan, simulate(model, machine, plan.trajectory, cfg, duct=assets.duct)


@pytest.fixture(scope="module")
def chunks(setup: tuple[mujoco.MjModel, SceneAssets, Plan, SimResult], tmp_path_factory: Any) -> dict[str, Any]:
    model, assets, plan, result = setup
    path = tmp_path_factory.mktemp("rec") / "recording.rrd"
    info = write_recording(path, model, assets.mesh_stl, plan.course, result, plan.trajectory.t_waypoints)
    assert path.stat().st_size == info["bytes"]
    out: dict[str, list[Any]] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        out.setdefault(chunk.entity_path.lstrip("/"), []).append(chunk)
    return out


def _columns(chunks: list[Any]) -> pa.Table:
    return (
        pa.Table.from_batches([c.to_record_batch() for c in chunks])
        if len(chunks) == 1
        else pa.concat_tables([pa.Table.from_batches([c.to_record_batch()]) for c in chunks], promote_options="default")
    )


def _fields(chunks: list[Any]) -> set[str]:
    return {f.name for c in chunks for f in c.to_record_batch().schema}


def test_mandrel_mesh_and_both_paths_are_in_the_mandrel_frame(chunks: dict[str, Any], setup: Any) -> None:
    _, _, plan, _ = setup
    assert "Mesh3D:vertex_positions" in _fields(chunks["world/mandrel/mesh"])
    assert all(c.is_static for c in chunks["world/mandrel/mesh"])
    assert "LineStrips3D:strips" in _fields(chunks["world/mandrel/desired_path"])
    assert "LineStrips3D:strips" in _fields(chunks["world/mandrel/simulated_path"])
    assert "Mesh3D:vertex_positions" in _fields(chunks["world/mandrel/tow_band"])
    # the desired strip is the course itself, in M
    strip = _columns(chunks["world/mandrel/desired_path"]).column("LineStrips3D:strips").to_pylist()[-1][0]
    np.testing.assert_allclose(np.array(strip), plan.course.p_mandrel_tcp, atol=1e-6)
    for entity in ("world/mandrel/simulated_path", "world/mandrel/tow_band"):
        assert {SIM_TIME, WAYPOINT} <= {t for c in chunks[entity] for t in c.timeline_names}


def test_mandrel_transform_turns_with_the_simulated_q1(chunks: dict[str, Any], setup: Any, machine: Machine) -> None:
    _, _, _, result = setup
    table = _columns(chunks["world/mandrel"])
    quat = np.array(table.column("Transform3D:quaternion").to_pylist(), dtype=float).reshape(-1, 4)  # x, y, z, w
    trans = np.array(table.column("Transform3D:translation").to_pylist(), dtype=float).reshape(-1, 3)
    t = np.array(table.column(SIM_TIME).cast(pa.int64()).to_pylist()) * 1e-9
    k = np.searchsorted(result.t, t - 1e-7)
    q1 = result.q[k, 0]
    np.testing.assert_allclose(quat[:, 0], np.sin(0.5 * q1), atol=1e-6)
    np.testing.assert_allclose(quat[:, 3], np.cos(0.5 * q1), atol=1e-6)
    np.testing.assert_allclose(trans, np.tile([0.0, 0.0, machine.axis_height], (len(t), 1)), atol=1e-9)
    assert {SIM_TIME, WAYPOINT} <= set(chunks["world/mandrel"][0].timeline_names)


def test_robot_bodies_move_with_the_simulation(chunks: dict[str, Any]) -> None:
    for body in (
        "carriage",
        "cross_slide",
        "ram",
        "wrist1_link",
        "wrist2_link",
        "wrist3_link",
        "head",
        "roller_carrier",
    ):
        entity = f"world/robot/{body}"
        assert "Transform3D:translation" in _fields(chunks[entity]), entity
        assert "Mesh3D:vertex_positions" in _fields(chunks[f"{entity}/geometry"]), entity
    ram = np.array(_columns(chunks["world/robot/ram"]).column("Transform3D:translation").to_pylist(), dtype=float)
    assert np.ptp(ram, axis=0).max() > 0.01


def test_scalar_series_on_both_timelines(chunks: dict[str, Any], setup: Any) -> None:
    _, _, plan, result = setup
    expected = [f"plots/joints/{j}" for j in JOINT_NAMES] + [
        "plots/errors/in_plane_mm",
        "plots/errors/normal_offset_mm",
        "plots/errors/tool_axis_deg",
        "plots/force/contact_n",
    ]
    expected += [e for e in chunks if e.startswith("plots/tracking_error/")]
    assert len([e for e in expected if e.startswith("plots/tracking_error/")]) == 7
    for entity in expected:
        table = _columns(chunks[entity])
        assert "Scalars:scalars" in table.column_names and {SIM_TIME, WAYPOINT} <= set(table.column_names), entity
        assert table.num_rows == result.t.size, entity
    force = _columns(chunks["plots/force/contact_n"])
    values = np.array(force.column("Scalars:scalars").to_pylist(), dtype=float).reshape(-1)
    np.testing.assert_allclose(values, result.force, atol=1e-9)
    wp = np.array(force.column(WAYPOINT).to_pylist())
    assert wp.min() == 0 and wp.max() == plan.course.n_samples - 1 and np.all(np.diff(wp) >= 0)


def test_waypoint_index() -> None:
    tw = np.array([0.0, 0.1, 0.3])
    np.testing.assert_array_equal(
        waypoint_index(np.array([-1.0, 0.0, 0.05, 0.1, 0.29, 0.3, 9.0]), tw), [0, 0, 0, 1, 1, 2, 2]
    )


def test_a_failed_recording_leaves_no_file(setup: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    model, assets, plan, result = setup

    def boom(*_args: Any, **_kwargs: Any) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(rr.RecordingStream, "send_columns", boom)
    with pytest.raises(KeyboardInterrupt):
        write_recording(
            tmp_path / "recording.rrd", model, assets.mesh_stl, plan.course, result, plan.trajectory.t_waypoints
        )
    assert list(tmp_path.iterdir()) == []


def test_viewer_is_not_started_without_a_display(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(record.subprocess, "Popen", lambda *a, **k: pytest.fail("viewer started"))
    monkeypatch.setattr(record.sys, "platform", "linux")
    assert "no display" in open_viewer(tmp_path / "recording.rrd")


def test_geometry_of_a_box_is_in_its_body_frame(setup: Any) -> None:
    model = setup[0]
    g = next(i for i in range(model.ngeom) if model.geom_type[i] == mujoco.mjtGeom.mjGEOM_BOX and model.geom_bodyid[i])
    mesh = record.geom_mesh(model, g)
    assert mesh is not None
    assert mesh.volume == pytest.approx(math.prod(2.0 * model.geom_size[g]), rel=1e-9)
    np.testing.assert_allclose(mesh.centroid, model.geom_pos[g], atol=1e-9)
