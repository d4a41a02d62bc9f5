"""``afpsim run``: the whole pipeline on one configuration.

Stages: scene (MJCF, mandrel mesh, collision slabs and their measured
deviation) -> desired course -> plan (manifold planner, mink baseline, or a
``joint_trajectory.csv`` named by ``sim.plan_file``) -> MuJoCo simulation ->
rerun recording -> figures -> ``report.json``. Every file of DESIGN.md
section 5 is staged in one output folder and published only when every stage
succeeded, so a failure or Ctrl-C adds nothing to the folder. Everything a
user can get wrong is checked before the first file or long stage: a plan
file is read and verified against the machine and the configured course
(:mod:`afpsim.sim.verify`), ``baseline.home`` for ``--ik mink``. The
simulated errors are measured against the course's desired poses
(:mod:`afpsim.sim.course_errors`), whichever planner made the plan.
"""

from __future__ import annotations

import dataclasses
import platform
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TextIO

import mujoco
import numpy as np

from afpsim._version import __version__
from afpsim.config import Config
from afpsim.contracts import (
    DESIRED_PATH_FILE,
    MANIFOLD_FIGURE,
    PATHS_FIGURE,
    RECORDING_FILE,
    REPORT_FILE,
    SCENE_FILE,
    SIMULATED_PATH_FILE,
    TRAJECTORY_FILE,
    TRAJECTORY_HEADER,
)
from afpsim.errors import ConfigError
from afpsim.files import OutputDir, write_csv, write_json
from afpsim.machine import Machine, machine_for
from afpsim.mandrel import SDuct
from afpsim.paths import Course, generate_course
from afpsim.planning.planner import Plan
from afpsim.planning.registry import METHODS as IK_METHODS
from afpsim.planning.registry import plan_with
from afpsim.sim.verify import plan_tolerance


def versions() -> dict[str, str]:
    """Versions of afpsim and the packages that decide its numbers."""
    import rerun
    import trimesh

    return {
        "afpsim": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "mujoco": mujoco.__version__,
        "trimesh": trimesh.__version__,
        "rerun-sdk": rerun.__version__,
    }


class Progress:
    """A one-line progress bar per stage on a terminal; silent otherwise."""

    def __init__(self, enabled: bool, stream: TextIO | None = None, width: int = 30) -> None:
        self.stream = stream or sys.stderr
        self.enabled = enabled and self.stream.isatty()
        self.width = width

    @contextmanager
    def stage(self, name: str) -> Iterator[Callable[[float], None]]:
        """Context for one stage; yields ``update(share)`` with share in 0..1."""

        def update(share: float) -> None:
            if self.enabled:
                done = round(self.width * min(max(share, 0.0), 1.0))
                bar = "#" * done + "." * (self.width - done)
                self.stream.write(f"\r{name:<10} [{bar}] {100.0 * share:5.1f} %")
                self.stream.flush()

        update(0.0)
        yield update
        update(1.0)
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def _check_mink_inputs(cfg: Config, machine: Machine) -> None:
    """``baseline.home`` against the machine, before the scene and the course are built."""
    try:
        from afpsim.planning.baseline import _check_home
    except ImportError:
        return  # reported by the registry, which needs mink itself
    _check_home(cfg.baseline, machine)


def _manifold_figure(cfg: Config, machine: Machine, course: Course, plan: Plan | None, q_file: Any, path: Path) -> str:
    """``manifold.png``: the manifold map of a manifold plan, else the Fig. 4 curves of the tightest pose.

    A mink plan or a plan file has no route on the manifold grid, so the
    figure shows the self-motion manifold of the course sample with the
    narrowest feasible share of mandrel angles, with the plan's joints there.
    """
    from afpsim.kinematics import T_mandrel_tcp
    from afpsim.output.figures import plot_manifold_map, plot_pose_manifold
    from afpsim.planning.planner import tightest_pose_manifold

    if plan is not None and plan.route is not None:
        from afpsim.planning.clearance import blocked_map

        plot_manifold_map(machine, plan, path, blocked_map(cfg, machine, course))
        return "manifold map of the course with the DP route (Fig. 4 of the tightest pose below)"
    tight = tightest_pose_manifold(cfg, machine, course)
    if plan is not None:
        mark = plan.q[tight.pose]
    else:
        p_plan = T_mandrel_tcp(machine, q_file)[:, :3, 3]
        mark = q_file[int(np.argmin(np.linalg.norm(p_plan - course.p_mandrel_tcp[tight.pose], axis=1)))]
    plot_pose_manifold(
        tight.psi,
        tight.solutions,
        tight.feasible,
        machine,
        path,
        title=f"self-motion manifold of the tightest pose, sample {tight.pose} (s = {tight.s_m:.3f} m); star: the plan",
        mark=mark,
    )
    return f"self-motion manifold of the tightest pose (sample {tight.pose}) with the plan's joints (no manifold route)"


def _replay(cfg: Config, machine: Machine, program: str, course: Course) -> Any:
    """Read, run and check an NC program against the course before anything is written (afpsim.output.replay)."""
    from afpsim.output.replay import replay_program

    return replay_program(program, cfg, machine, course)


def run_targets(sim: dict[str, Any], collision_mm: float) -> dict[str, dict[str, Any]]:
    """The issue's targets on the default course, each with its value and whether it is met."""
    rows = {
        "max_in_plane_err_mm": (sim["max_in_plane_err_mm"], "<=", 0.1),
        "max_tool_axis_err_deg": (sim["max_tool_axis_err_deg"], "<=", 0.05),
        "max_normal_offset_mm": (sim["max_normal_offset_mm"], "<=", 0.5),
        "force_within_band_share": (sim["force_within_band_share"], ">=", 0.95),
        "liftoff_intervals": (len(sim["liftoff_intervals_s"]), "<=", 0),
        "mujoco_warnings": (sum(sim["mujoco_warnings"].values()), "<=", 0),
        "unplanned_contacts": (sim.get("unplanned_contacts", {}).get("count", 0), "<=", 0),
        "collision_deviation_mm": (collision_mm, "<=", 0.02),
        "real_time_factor": (sim["real_time_factor"], ">=", 20.0),
    }
    return {
        key: {"value": value, "limit": f"{op} {limit:g}", "met": bool(value <= limit if op == "<=" else value >= limit)}
        for key, (value, op, limit) in rows.items()
    }


def _scene_report(assets: Any, deviation: dict[str, Any], scene_xml_bytes: int) -> dict[str, Any]:
    """``report.json`` ``scene``: the mesh and the collision slabs with their measured deviation."""
    slabs = assets.slabs
    return {
        "mesh_faces": assets.n_faces,
        "mesh_bytes": len(assets.mesh_stl),
        "chordal_error_m": assets.chordal_error_m,
        "scene_xml_bytes": scene_xml_bytes,
        "collision": {
            "kind": "convex slabs (hull of two neighbouring sections each)",
            "slabs": slabs.n_slabs,
            "vertices_per_section": slabs.n_around,
            "vertices": int(slabs.vertices.shape[0] * slabs.vertices.shape[1]),
            "tolerance_mm": slabs.tolerance_m * 1e3,
            "contact_margin_mm": slabs.margin_m * 1e3,
            "max_deviation_mm": deviation["max_abs_m"] * 1e3,
            "max_outside_mm": deviation["max_outside_m"] * 1e3,
            "max_inside_mm": deviation["max_inside_m"] * 1e3,
            "faces_measured": deviation["faces"],
        },
    }


def _trajectory(
    cfg: Config, machine: Machine, course: Course, ik: str, plan_file: Any, replay: Any, out: OutputDir
) -> tuple[Any, Plan | None, dict[str, Any]]:
    """What the simulation follows: a replayed NC program, a plan file, or a plan made now.

    Stages ``joint_trajectory.csv`` and returns ``(trajectory, plan or None, report.json plan section)``.
    """
    from afpsim.planning.planner import write_trajectory_csv

    if replay is not None:
        motion = replay.motion
        t_ctl = np.arange(0.0, motion.duration, 1.0 / cfg.plan.control_rate_hz)
        write_csv(out.path(TRAJECTORY_FILE), TRAJECTORY_HEADER, np.column_stack([t_ctl, motion.sample(t_ctl)[0]]))
        return motion, None, replay.report
    if plan_file is not None:
        write_csv(out.path(TRAJECTORY_FILE), TRAJECTORY_HEADER, np.column_stack([plan_file.t, plan_file.q]))
        return plan_file, None, {"method": "plan file", "source": plan_file.source, "layup_time_s": plan_file.duration}
    plan = plan_with(ik, cfg, machine, course)
    write_trajectory_csv(out.path(TRAJECTORY_FILE), plan.trajectory, cfg.plan.control_rate_hz)
    return plan.trajectory, plan, plan.report


def _inputs(cfg: Config, machine: Machine, ik: str, program: str | None) -> tuple[Config, Course, Any, Any]:
    """Everything a user can get wrong, checked before the first file or the first long stage.

    Returns ``(config, course, plan file or None, replayed program or None)``; a
    program brings its own configuration (its approach and settle times).
    """
    from afpsim.budgets import check_duration
    from afpsim.sim.plan_file import read_plan_file
    from afpsim.sim.verify import verify_trajectory

    if ik not in IK_METHODS:
        raise ConfigError(f"--ik {ik!r} is not allowed; allowed: {', '.join(map(repr, IK_METHODS))}")
    if ik.startswith("mink") and not cfg.sim.plan_file:
        _check_mink_inputs(cfg, machine)
    course = generate_course(SDuct.from_config(cfg.mandrel), cfg.course, cfg.process)
    plan_file = read_plan_file(cfg.sim.plan_file, machine) if cfg.sim.plan_file else None
    if plan_file is not None:
        check_duration(cfg, f"plan file {plan_file.source}: duration [s]", plan_file.duration)
        verify_trajectory(plan_file.t, plan_file.q, course, machine, plan_tolerance(cfg), source=plan_file.source)
    replay = _replay(cfg, machine, program, course) if program else None
    return (replay.config if replay is not None else cfg), course, plan_file, replay


def _simulate(
    model: Any,
    machine: Machine,
    trajectory: Any,
    cfg: Config,
    duct: SDuct,
    course: Course,
    out: OutputDir,
    progress: Callable[[float], None],
) -> Any:
    """Simulate in MuJoCo, measure against the course's desired poses, stage ``simulated_path.csv``."""
    from afpsim.sim.course_errors import measure_against_course
    from afpsim.sim.simulate import simulate, write_simulated_path_csv

    result = measure_against_course(simulate(model, machine, trajectory, cfg, duct=duct, progress=progress), course)
    write_simulated_path_csv(out.path(SIMULATED_PATH_FILE), result)
    return result


def run_pipeline(
    cfg: Config,
    out_dir: str | Path,
    *,
    ik: str = "manifold",
    quiet: bool = True,
    spawn: bool = False,
    program: str | None = None,
) -> dict[str, Any]:
    """Plan, simulate and record one course; write every output file and ``report.json``.

    Args:
        cfg: The validated configuration; ``sim.plan_file`` set simulates that
            ``joint_trajectory.csv`` instead of planning.
        out_dir: Output folder; created if missing.
        ik: Planner, ``'manifold'`` or ``'mink'`` (ignored with a plan file).
        quiet: No progress bars (they show only on a terminal anyway).
        spawn: Open the rerun viewer on the recording afterwards, when one can be shown.
        program: An NC program (``afpsim post``) to replay instead of planning
            (:mod:`afpsim.output.replay`); its errors are measured against the course.

    Returns:
        The report written to ``report.json``.

    Raises:
        ConfigError: a bad option or plan file (nothing is written).
        InfeasiblePathError: no plan meets the limits (nothing is written).
    """
    from afpsim.output.figures import plot_paths
    from afpsim.output.record import open_viewer, write_recording
    from afpsim.paths import course_summary, write_desired_path_csv
    from afpsim.scene import stage_scene
    from afpsim.sim.simulate import sim_metrics
    from afpsim.slabs import slab_deviation

    start = time.perf_counter()
    timings: dict[str, float] = {}
    progress = Progress(not quiet)
    machine = machine_for(cfg)
    t0 = time.perf_counter()
    cfg, course, plan_file, replay = _inputs(cfg, machine, ik, program)
    timings["path_s"] = time.perf_counter() - t0
    report: dict[str, Any] = {"config": dataclasses.asdict(cfg), "versions": versions()}
    with OutputDir(out_dir) as out:
        t0 = time.perf_counter()
        with progress.stage("scene") as update:
            assets, _, model = stage_scene(cfg, machine, out)
            update(0.3)
            deviation = slab_deviation(assets.duct, assets.slabs)
        report["scene"] = _scene_report(assets, deviation, out.path(SCENE_FILE).stat().st_size)
        timings["scene_s"] = time.perf_counter() - t0

        write_desired_path_csv(out.path(DESIRED_PATH_FILE), course)
        report["course"] = course_summary(course)

        t0 = time.perf_counter()
        trajectory, plan, report["plan"] = _trajectory(cfg, machine, course, ik, plan_file, replay, out)
        timings["plan_s"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        with progress.stage("simulate") as update:
            result = _simulate(model, machine, trajectory, cfg, assets.duct, course, out, update)
        report["simulation"] = sim_metrics(result) | {
            "timestep_s": float(model.opt.timestep),
            "control_rate_hz": 1.0 / float(model.opt.timestep),
        }
        report["targets"] = run_targets(report["simulation"], report["scene"]["collision"]["max_deviation_mm"])
        timings["simulate_s"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        with progress.stage("record") as update:
            report["recording"] = write_recording(
                out.path(RECORDING_FILE),
                model,
                assets.mesh_stl,
                course,
                result,
                trajectory.t_waypoints,
                record_rate_hz=cfg.sim.record_rate_hz,
                progress=update,
            )
        timings["record_s"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        with progress.stage("figures") as update:
            plot_paths(assets.duct, result, out.path(PATHS_FIGURE))
            update(0.5)
            q_file = plan_file.q if plan_file is not None else replay.motion.Q if replay is not None else None
            manifold_note = _manifold_figure(cfg, machine, course, plan, q_file, out.path(MANIFOLD_FIGURE))
        report["figures"] = {
            PATHS_FIGURE: "desired and simulated path on the mandrel, side by side and overlaid, error coloured; "
            "errors and force against arc length",
            MANIFOLD_FIGURE: manifold_note,
        }
        timings["figures_s"] = time.perf_counter() - t0
        timings["total_s"] = time.perf_counter() - start
        report["timings"] = timings
        write_json(out.path(REPORT_FILE), report)
    if spawn:
        note = open_viewer(Path(out_dir) / RECORDING_FILE)
        if not quiet:
            print(f"afpsim: {note}", file=sys.stderr)
    return report


def summary_table(report: dict[str, Any]) -> str:
    """A short plain-text table of the headline figures of a report."""
    sim = report["simulation"]
    col = report["scene"]["collision"]
    force = sim["force_n"]
    off = sim["normal_offset_mm"]

    def ok(key: str) -> str:
        return "" if report["targets"][key]["met"] else "  (target " + report["targets"][key]["limit"] + " missed)"

    rows = [
        ("course", f"{report['course']['length_m']:.3f} m, {report['course']['n_samples']} samples"),
        ("plan", f"{report['plan'].get('method', '?')}, lay-up {report['plan']['layup_time_s']:.2f} s"),
        (
            "in-plane error",
            f"max {sim['max_in_plane_err_mm']:.4f} mm, RMS {sim['rms_in_plane_err_mm']:.4f} mm"
            + ok("max_in_plane_err_mm"),
        ),
        ("normal offset", f"{off['min']:+.4f} .. {off['max']:+.4f} mm" + ok("max_normal_offset_mm")),
        ("tool-axis error", f"max {sim['max_tool_axis_err_deg']:.4f} deg" + ok("max_tool_axis_err_deg")),
        (
            "compaction force",
            f"mean {force['mean']:.1f} N, {force['min']:.1f} .. {force['max']:.1f} N, "
            f"{100 * sim['force_within_band_share']:.1f} % within +-10 %" + ok("force_within_band_share"),
        ),
        ("lift-offs", str(len(sim["liftoff_intervals_s"])) + ok("liftoff_intervals")),
        ("MuJoCo warnings", str(sum(sim["mujoco_warnings"].values()))),
        ("real-time factor", f"{sim['real_time_factor']:.1f} x" + ok("real_time_factor")),
        (
            "collision slabs",
            f"{col['slabs']} x {col['vertices_per_section']}, deviation {col['max_deviation_mm']:.4f} mm",
        ),
        (RECORDING_FILE, f"{report['recording']['bytes'] / 1e6:.2f} MB"),
    ]
    rows += [(f"time {k[:-2]}", f"{v:.2f} s") for k, v in report["timings"].items()]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k.ljust(width)}  {v}" for k, v in rows)
