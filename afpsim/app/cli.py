"""The ``afpsim`` command line.

Exit codes: 0 success, 2 bad input (one line on stderr naming the key and the
allowed values), 3 infeasible plan, 130 interrupted. Output files are staged
and renamed into place only when a command succeeds.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from afpsim._version import __version__
from afpsim.config import Config, config_to_toml, load_config
from afpsim.errors import AfpsimError, ConfigError, InfeasiblePathError, UnreachableError
from afpsim.planning.registry import METHODS

EXIT_BAD_INPUT = 2
EXIT_INFEASIBLE = 3
EXIT_INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error message and exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"afpsim: error: {message} (see afpsim {self.prog.split()[-1]} --help)\n")


def _say(args: argparse.Namespace, text: str) -> None:
    if not args.quiet:
        print(text)


def _cmd_config(args: argparse.Namespace, cfg: Config) -> int:
    sys.stdout.write(config_to_toml(cfg))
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
        f"wrote {Path(args.out) / 'desired_path.csv'}: {summary['n_samples']} samples, "
        f"{float(summary['length_m']):.3f} m",
    )
    return 0


def _cmd_plan(args: argparse.Namespace, cfg: Config) -> int:
    from afpsim.app.commands import write_plan_outputs

    report = write_plan_outputs(cfg, args.out)["plan"]
    _say(
        args,
        f"planned {report['n_poses']} poses x {report['psi_samples']} angles in {report['timings']['total_s']:.3f} s; "
        f"lay-up {report['layup_time_s']:.2f} s, min |sin theta6| {report['min_sin_theta6']:.3f}",
    )
    return 0


def _cmd_manifold(args: argparse.Namespace, cfg: Config) -> int:
    from afpsim.app.commands import write_pose_manifold

    summary = write_pose_manifold(cfg, args.out, args.pose)
    _say(args, f"wrote {Path(args.out) / 'manifold.png'} for sample {summary['pose']} (s = {summary['s_m']:.3f} m)")
    return 0


def _cmd_run(args: argparse.Namespace, cfg: Config) -> int:
    from afpsim.app.run import run_pipeline, summary_table

    if args.plan:
        cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, plan_file=args.plan))

    report = run_pipeline(cfg, args.out, ik=args.ik, quiet=args.quiet or not sys.stderr.isatty(), spawn=args.spawn)
    _say(args, summary_table(report))
    return 0


def _cmd_bench(args: argparse.Namespace, cfg: Config) -> int:
    from afpsim.app.bench import bench_table, run_bench

    records = run_bench(cfg, args.out, quick=args.quick, quiet=args.quiet or not sys.stderr.isatty())
    _say(args, bench_table(records))
    return 0


_COMMANDS: dict[str, tuple[Callable[[argparse.Namespace, Config], int], str, bool]] = {
    "config": (_cmd_config, "print the configuration (default: the embedded demo) as TOML", False),
    "scene": (_cmd_scene, "write the MuJoCo scene (scene.xml + mandrel mesh)", True),
    "path": (_cmd_path, "write the desired course (desired_path.csv + course.png)", True),
    "manifold": (_cmd_manifold, "draw the self-motion manifold of one course sample (Fig. 4)", True),
    "plan": (_cmd_plan, "plan the course through the self-motion manifold (joint_trajectory.csv, report.json)", True),
    "run": (_cmd_run, "the whole pipeline on the configuration (default: the embedded demo)", True),
    "bench": (_cmd_bench, "compare the manifold planner with mink differential IK (bench.json/.md/.png)", True),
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
        if name == "manifold":
            p.add_argument("--pose", type=int, default=0, metavar="K", help="course sample index (default 0)")
        if name == "run":
            p.add_argument("--ik", choices=METHODS, default="manifold", help="planner (default manifold)")
            p.add_argument("--spawn", action="store_true", help="open the rerun viewer when one is available")
            p.add_argument(
                "--plan", metavar="FILE", help="simulate this joint_trajectory.csv instead of planning (sim.plan_file)"
            )
        if name == "bench":
            p.add_argument("--quick", action="store_true", help="a tiny suite (seconds), as the tests run it")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``afpsim`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    handler = _COMMANDS[args.command][0]
    try:
        cfg = load_config(args.config)
        start = time.perf_counter()
        code = handler(args, cfg)
        if args.command != "config":
            _say(args, f"done in {time.perf_counter() - start:.2f} s")
        return code
    except ConfigError as exc:
        return _fail(exc, EXIT_BAD_INPUT)
    except (InfeasiblePathError, UnreachableError) as exc:
        return _fail(exc, EXIT_INFEASIBLE)
    except AfpsimError as exc:
        return _fail(exc, EXIT_BAD_INPUT)
    except KeyboardInterrupt:
        print("afpsim: interrupted; no half-written file was left", file=sys.stderr)
        return EXIT_INTERRUPTED


def _fail(exc: Exception, code: int) -> int:
    message: Any = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    print(f"afpsim: error: {message}", file=sys.stderr)
    return code


if __name__ == "__main__":
    raise SystemExit(main())
