"""The ``afpsim`` command line.

Exit codes: 0 success, 2 bad input (one line on stderr naming the key and the
allowed values, or the path and the reason for a file or folder that cannot
be read or written), 3 infeasible plan, 130 / 143 interrupted by SIGINT /
SIGTERM, whenever the signal lands (one line saying whether ``--out`` holds
the finished output). Output files are staged and published only when a
command succeeds (:class:`afpsim.files.OutputDir`); one command at a time
writes into an ``--out`` (a second is refused with exit 2 naming the holder's
pid, :func:`afpsim.files.output_lock`, held from the start of the command).
Every file or folder a command reads is registered as an input, so no publish
removes or replaces it. The signal handlers go in before any heavy import, and
the heavy modules are imported with the signals deferred: some third-party
imports swallow a KeyboardInterrupt and break later. A stdout that fails (a
full disk, a closed pipe) after the output was published is a warning, not a
failure: the exit code tells whether the command's output was published.
Warnings print as one line ``afpsim: warning: ...``, also under ``--quiet``.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import os
import re
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from pathlib import Path
from typing import Any, NoReturn

from afpsim._version import __version__
from afpsim.config import Config, config_to_toml, load_config
from afpsim.contracts import DESIRED_PATH_FILE, MANIFOLD_FIGURE, SELFMOTION_FAMILY_FIGURE, SELFMOTION_FIGURE
from afpsim.errors import AfpsimError, ConfigError, InfeasiblePathError
from afpsim.files import (
    Interrupted,
    check_interrupted,
    check_output_dir,
    install_signal_handlers,
    output_lock,
    published_outputs,
    received_signal,
    register_input,
    restore_signal_handlers,
    signals_deferred,
)
from afpsim.planning.registry import METHODS

EXIT_BAD_INPUT = 2
EXIT_INFEASIBLE = 3
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143

_HEAVY_MODULES = (
    "numpy",
    "scipy.interpolate",
    "scipy.integrate",
    "scipy.spatial",
    "mujoco",
    "trimesh",
    "rerun",
    "afpsim.scene",
    "afpsim.output.figures",
    "afpsim.output.record",
    "afpsim.planning.planner",
    "afpsim.sim.simulate",
    "afpsim.app.commands",
    "afpsim.app.run",
)
"""What every command but ``config`` imports up front, with the signals deferred."""
_OPTIONAL_MODULES = ("mink", "afpsim.planning.baseline", "afpsim.app.bench")
""":mod:`mink` is optional (``--ik mink``, ``afpsim bench``): its absence is reported when it is used."""


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error message and exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"afpsim: error: {message} (see {self.prog} --help)\n")


_STDOUT_LOST: list[str] = []
"""Why stdout failed during this command (empty while it works)."""


def _write_stdout(text: str) -> bool:
    """Write and flush ``text`` on stdout; False (and stdout silenced) when that fails."""
    if _STDOUT_LOST:
        return False
    try:
        sys.stdout.write(text)
        sys.stdout.flush()
        return True
    except OSError as exc:
        _STDOUT_LOST.append(exc.strerror or type(exc).__name__)
        try:  # the interpreter's last flush must not fail again (exit 120 and a traceback)
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            os.close(devnull)
        except (OSError, ValueError):
            pass
        return False


def _say(args: argparse.Namespace, text: str) -> None:
    if not args.quiet:
        _write_stdout(text + "\n")


def _cmd_config(args: argparse.Namespace, cfg: Config) -> int:
    if not _write_stdout(config_to_toml(cfg)):
        return _fail(f"stdout: cannot write the configuration ({_STDOUT_LOST[0]})", EXIT_BAD_INPUT)
    return 0


def _cmd_scene(args: argparse.Namespace, cfg: Config) -> int:
    from afpsim.scene import write_scene

    summary = write_scene(cfg, args.out)
    _say(
        args,
        f"wrote {Path(args.out) / str(summary['scene'])} ({summary['mesh_faces']} mesh faces, "
        f"chordal error <= {summary['chordal_error_m'] * 1e3:.3g} mm)",
    )
    return 0


def _cmd_path(args: argparse.Namespace, cfg: Config) -> int:
    from afpsim.app.commands import write_path_outputs

    summary = write_path_outputs(cfg, args.out)
    _say(
        args,
        f"wrote {Path(args.out) / DESIRED_PATH_FILE}: {summary['n_samples']} samples, "
        f"{float(summary['length_m']):.3f} m",
    )
    return 0


def _cmd_plan(args: argparse.Namespace, cfg: Config) -> int:
    from afpsim.app.commands import write_plan_outputs

    m = write_plan_outputs(cfg, args.out)
    _say(
        args,
        f"planned {m.n_poses} poses x {m.psi_samples} angles in {m.timings['total_s']:.3f} s; "
        f"lay-up {m.layup_time_s:.2f} s, min |sin theta6| {m.min_sin_theta6:.3f}",
    )
    return 0


def _cmd_manifold(args: argparse.Namespace, cfg: Config) -> int:
    from afpsim.app.commands import write_pose_manifold

    summary = write_pose_manifold(cfg, args.out, args.pose)
    _say(args, f"wrote {Path(args.out) / MANIFOLD_FIGURE} for sample {summary['pose']} (s = {summary['s_m']:.3f} m)")
    return 0


def _cmd_selfmotion(args: argparse.Namespace, cfg: Config) -> int:
    from afpsim.app.selfmotion import write_selfmotion, write_selfmotion_family

    if not args.family and (args.a0, args.axis_angle, args.curves) != (None, None, None):
        raise ConfigError("--a0, --axis-angle and --curves are options of --family; allowed: with --family")
    if args.family:
        fam = write_selfmotion_family(cfg, args.out, args.a0, args.axis_angle, args.curves)
        sw = fam.switch
        _say(
            args,
            f"wrote {Path(args.out) / SELFMOTION_FAMILY_FIGURE}: {len(fam.curves)} curves, r = {fam.r_min_m:g}.."
            f"{fam.r_max_m:g} m; pattern switch at r = {', '.join(f'{x:.9f}' for x in sw.numerical_m) or 'none'} m "
            f"(closed form {', '.join(f'{x:.9f}' for x in sw.closed_form_m) or 'none'} m)",
        )
        return 0
    summary = write_selfmotion(cfg, args.out, args.pose, args.seeds)
    dev = [v for v in summary.max_deviation.values() if v is not None]
    _say(
        args,
        f"wrote {Path(args.out) / SELFMOTION_FIGURE} for sample {summary.pose} (s = {summary.s_m:.3f} m): "
        f"{summary.numerical_points} numerical points, max deviation {max(dev, default=float('nan')):.1e}",
    )
    return 0


def _cmd_run(args: argparse.Namespace, cfg: Config) -> int:
    from afpsim.app.run import run_pipeline, summary_table

    if args.plan:
        cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, plan_file=args.plan))

    if args.plan and args.program:
        raise ConfigError("--plan and --program are not allowed together; allowed: one of them")
    report = run_pipeline(
        cfg, args.out, ik=args.ik, quiet=args.quiet or not sys.stderr.isatty(), spawn=args.spawn, program=args.program
    )
    _say(args, summary_table(report))
    return 0


def _cmd_post(args: argparse.Namespace, cfg: Config) -> int:
    from afpsim.app.post import write_post_outputs
    from afpsim.contracts import PROGRAM_FILE

    if args.part and args.plan:
        raise ConfigError("--plan and --part are not allowed together; allowed: one of them")
    if args.part:
        from afpsim.app.post_part import write_part_post
        from afpsim.contracts import PART_NC_FILE

        rep = write_part_post(cfg, args.part, args.out)
        prog, worst = rep["program"], rep["worst"]
        _say(
            args,
            f"wrote {Path(args.out) / PART_NC_FILE}: {prog['motion_blocks']} blocks "
            f"({prog['blocks_by_phase']['layup']} lay-up), {prog['tow_events']} tow events, {prog['bytes']} bytes; "
            f"worst chord {worst['layup_chord_mm']:.4f} mm, {worst['layup_tool_axis_deg']:.4f} deg",
        )
        return 0
    report = write_post_outputs(cfg, args.out, plan_file=args.plan)
    prog, ad, fixed = report["program"], report["adaptive"], report["fixed_interval"]
    _say(
        args,
        f"wrote {Path(args.out) / PROGRAM_FILE}: {prog['layup_blocks']} lay-up blocks ({fixed['blocks']} at a fixed "
        f"interval), {prog['bytes']} bytes; worst chord {ad['worst_chord_mm']:.4f} mm, "
        f"{ad['worst_chord_tool_axis_deg']:.4f} deg",
    )
    return 0


def _cmd_bench(args: argparse.Namespace, cfg: Config) -> int:
    from afpsim.app.bench import bench_table, run_bench

    records = run_bench(cfg, args.out, quick=args.quick, quiet=args.quiet or not sys.stderr.isatty())
    _say(args, bench_table(records))
    return 0


def _cmd_part(args: argparse.Namespace, cfg: Config) -> int:
    from afpsim.app.executors import check_workers
    from afpsim.app.part import part_summary, run_part

    if args.workers is not None:
        check_workers(args.workers, "--workers")
    changes = {k: v for k, v in (("workers", args.workers), ("executor", args.executor)) if v is not None}
    if changes:
        cfg = dataclasses.replace(cfg, part=dataclasses.replace(cfg.part, **changes))
    if args.program:
        from afpsim.app.part_replay import replay_part

        rep = replay_part(cfg, args.program, args.out, quiet=args.quiet or not sys.stderr.isatty())
        sim = rep["simulation"]
        _say(
            args,
            f"replayed {args.program}: {rep['program']['motion_blocks']} blocks, worst chord "
            f"{rep['program']['max_chord_deviation_mm']:.4f} mm; simulation: in-plane <= "
            f"{sim['max_in_plane_err_mm']:.4f} mm, tool axis <= {sim['max_tool_axis_err_deg']:.4f} deg, force in band "
            f">= {100 * sim['min_force_within_band_share']:.1f} %, lift-offs {sim['liftoffs']}",
        )
        return 0
    report = run_part(cfg, args.out, quiet=args.quiet or not sys.stderr.isatty(), simulate=not args.no_sim)
    _say(args, part_summary(report))
    return 0


def _cmd_ply(args: argparse.Namespace, cfg: Config) -> int:
    from afpsim.app.ply import write_ply_outputs

    result = write_ply_outputs(cfg, args.out, args.ply)
    for p in result.part.plies:
        _say(
            args,
            f"ply {p.index} {p.angle_deg:+g} deg {p.strategy}: {p.courses} courses, "
            f"gap {100 * p.gap_area_share:.2f} %, overlap {100 * p.overlap_area_share:.2f} %, "
            f"{p.tow_cuts} cuts / {p.tow_adds} adds, max angle deviation {p.max_angle_deviation_deg:.2f} deg, "
            f"{len(p.steering_violations)} steering violations",
        )
    if args.strict and result.violations:
        v = min(result.violations, key=lambda item: item.radius_m)
        print(
            f"afpsim: error: {len(result.violations)} course stretches bend below process.min_steering_radius_m = "
            f"{cfg.process.min_steering_radius_m:g} m; tightest: ply {v.ply} course {v.course} "
            f"l = {v.l_start_m:.3f}..{v.l_end_m:.3f} m, radius {v.radius_m:.3f} m",
            file=sys.stderr,
        )
        return EXIT_INFEASIBLE
    return 0


_COMMANDS: dict[str, tuple[Callable[[argparse.Namespace, Config], int], str, bool]] = {
    "config": (_cmd_config, "print the configuration (default: the embedded demo) as TOML", False),
    "scene": (_cmd_scene, "write the MuJoCo scene (scene.xml + mandrel mesh)", True),
    "path": (_cmd_path, "write the desired course (desired_path.csv + course.png)", True),
    "manifold": (_cmd_manifold, "draw the self-motion manifold of one course sample (Fig. 4)", True),
    "selfmotion": (
        _cmd_selfmotion,
        "trace one course sample's self-motion numerically and compare it with the closed form (Fig. 4)",
        True,
    ),
    "plan": (_cmd_plan, "plan the course through the self-motion manifold (joint_trajectory.csv, report.json)", True),
    "run": (_cmd_run, "the whole pipeline on the configuration (default: the embedded demo)", True),
    "part": (_cmd_part, "lay up the whole part: plan, sequence, program, simulate and record every ply", True),
    "post": (_cmd_post, "write the course as an NC program through the machine profile (course.nc, post.json)", True),
    "bench": (_cmd_bench, "compare the manifold planner with mink differential IK (bench.json/.md/.png)", True),
    "ply": (_cmd_ply, "build the ply book: courses, tow cuts, coverage (courses.csv, tows.csv, coverage.png)", True),
}


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``afpsim``."""
    parser = _Parser(prog="afpsim", description="Automated fiber placement on a rotating S-inlet mandrel.")
    parser.add_argument("--version", action="version", version=f"afpsim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, (_, help_text, has_out) in _COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--config", metavar="FILE", help="TOML configuration (see `afpsim config`)")
        if has_out:
            p.add_argument("--out", metavar="DIR", default="out", help="output folder (default: out)")
        p.add_argument("--quiet", action="store_true", help="no progress or summary output")
        if name == "selfmotion":
            p.add_argument("--pose", type=int, default=0, metavar="K", help="course sample index (default 0)")
            p.add_argument("--seeds", type=int, default=None, metavar="N", help="random starts (default 16)")
            p.add_argument("--family", action="store_true", help="the Fig. 3/4 family over r (needs a0 != 0)")
            p.add_argument(
                "--a0", type=float, default=None, metavar="M", help="--family: a0 [m] (default: machine file)"
            )
            p.add_argument("--axis-angle", type=float, default=None, metavar="DEG", help="--family: beta (default 60)")
            p.add_argument("--curves", type=int, default=None, metavar="N", help="--family: curves over r (default 9)")
        if name == "manifold":
            p.add_argument("--pose", type=int, default=0, metavar="K", help="course sample index (default 0)")
        if name == "run":
            p.add_argument("--ik", choices=METHODS, default="manifold", help="planner (default manifold)")
            p.add_argument("--spawn", action="store_true", help="open the rerun viewer when one is available")
            p.add_argument(
                "--plan", metavar="FILE", help="simulate this joint_trajectory.csv instead of planning (sim.plan_file)"
            )
        if name == "part":
            p.add_argument("--workers", type=int, metavar="N", help="planning processes (part.workers; 0: per CPU)")
            p.add_argument("--executor", choices=("serial", "pool", "ray"), help="where courses are planned")
            p.add_argument("--no-sim", action="store_true", help="plan and program only (no simulation or recording)")
            p.add_argument("--program", metavar="FILE", help="replay this part.nc (afpsim post --part) instead")
        if name == "run":
            p.add_argument("--program", metavar="FILE", help="replay this NC program (afpsim post) instead of planning")
        if name == "post":
            p.add_argument("--plan", metavar="FILE", help="post this joint_trajectory.csv instead of planning")
            p.add_argument("--part", metavar="DIR", help="post the part program of this afpsim part folder (part.nc)")
        if name == "ply":
            p.add_argument("--ply", type=int, default=None, metavar="K", help="only ply K of part.plies_deg")
            p.add_argument("--strict", action="store_true", help="exit 3 when a course breaks the steering radius")
        if name == "bench":
            p.add_argument("--quick", action="store_true", help="a tiny suite (seconds), as the tests run it")
    return parser


def _import_heavy_modules() -> None:
    with signals_deferred():
        for name in _HEAVY_MODULES:
            importlib.import_module(name)
        for name in _OPTIONAL_MODULES:
            try:
                importlib.import_module(name)
            except ImportError:
                pass


def _show_warning(message: Warning | str, category: type[Warning], *_args: Any, **_kwargs: Any) -> None:
    """``warnings.showwarning`` of the command line: one plain line, no source line."""
    print(
        f"afpsim: warning: {_plain(str(message).splitlines()[0] if str(message) else category.__name__)}",
        file=sys.stderr,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``afpsim`` console script; returns the exit code."""
    previous = install_signal_handlers()
    old_showwarning = warnings.showwarning
    warnings.showwarning = _show_warning
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", UserWarning)  # every run says it, also when called twice in-process
            return _main(argv)
    except Interrupted as exc:
        return _interrupted(exc.args[0], exc.exit_code, exc.published)
    except KeyboardInterrupt:
        return _interrupted("SIGINT", EXIT_INTERRUPTED, False)
    finally:
        warnings.showwarning = old_showwarning
        restore_signal_handlers(previous)


def _interrupted(name: str, code: int, published: bool) -> int:
    """The one line of an interrupted command; its exit code (130 or 143)."""
    where = "--out holds the finished output" if published or published_outputs() else "no output was changed"
    print(f"afpsim: interrupted by {name}; {where}", file=sys.stderr)
    return code


def _main(argv: Sequence[str] | None) -> int:
    _STDOUT_LOST.clear()
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        print(
            f"afpsim: error: a command is required; allowed: {', '.join(_COMMANDS)} (see afpsim --help)",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    handler = _COMMANDS[args.command][0]
    try:
        cfg = load_config(args.config)
        for name in ("plan", "program", "part"):  # the inputs no reader of this module registers
            if getattr(args, name, None):
                register_input(getattr(args, name))
        with ExitStack() as held:
            if getattr(args, "out", None) is not None:
                held.enter_context(output_lock(args.out))  # a second command into --out is refused now
                check_output_dir(args.out)  # and an --out no publish could use, before the work
            if args.command != "config":
                _import_heavy_modules()
            start = time.perf_counter()
            code = handler(args, cfg)
            check_interrupted()  # a signal that a callback swallowed: the exit code says it
        if args.command != "config":
            _say(args, f"done in {time.perf_counter() - start:.2f} s")
        if _STDOUT_LOST and args.command != "config":
            where = "--out holds the finished output" if published_outputs() else "nothing was published"
            print(f"afpsim: warning: stdout: {_STDOUT_LOST[0]}; the summary was not printed ({where})", file=sys.stderr)
        return code
    except ConfigError as exc:
        return _fail(exc, EXIT_BAD_INPUT)
    except InfeasiblePathError as exc:
        return _fail(exc, EXIT_INFEASIBLE)
    except AfpsimError as exc:
        return _fail(exc, EXIT_BAD_INPUT)
    except OSError as exc:
        # a file or folder the command reads or writes: the path and the reason, never a traceback
        path = exc.filename if exc.filename is not None else "a file"
        return _fail(f"{path}: {exc.strerror or type(exc).__name__}", EXIT_BAD_INPUT)
    except UnicodeDecodeError as exc:
        return _fail(f"an input file is not UTF-8 text ({exc.reason} at byte {exc.start})", EXIT_BAD_INPUT)


_NUMPY_SCALAR = re.compile(r"np\.(?:float|int|uint|bool)_?\d*\(([^()]*)\)")


def _plain(text: str) -> str:
    """Numbers as a reader writes them: ``np.float64(5.0)`` becomes ``5.0``."""
    return _NUMPY_SCALAR.sub(r"\1", text)


def _fail(exc: Exception | str, code: int) -> int:
    signum = received_signal()
    if signum is not None:  # the error came of a signal whose exception was swallowed: the signal is the news
        raise Interrupted(signum)
    text = str(exc)
    message: Any = text.splitlines()[0] if text else type(exc).__name__
    print(f"afpsim: error: {_plain(message)}", file=sys.stderr)
    return code


if __name__ == "__main__":
    raise SystemExit(main())
