"""CI's wheel step: every ``afpsim`` command, run from an installed wheel, outside the checkout.

Run it with the Python of the virtual environment the wheel is installed in, and an empty work
folder: ``venv/bin/python .ci/wheel_smoke.py WORKDIR``. The command list is the CLI parser's: each
command must have a short case below, so a command added to the parser fails here until it has one.
Prints one line per command run, with its time; exits 1 at the first failure.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:
    import tomli as tomllib

import afpsim
from afpsim.app.cli import build_parser

# The short course of the README and the tests: 118 poses, planned in about a second.
SHORT = "[course]\nalpha_deg = 45.0\ns0_m = 0.6\nphi0_deg = -30.0\ntrim_end_m = 0.6216\n"
# One 90 deg ply between the trims that leave room for two courses, planned in one process.
TWO_COURSES = """[course]
s0_m = 0.5
trim_start_m = 0.5
trim_end_m = 0.79

[part]
plies_deg = [90.0]
executor = "serial"
self_motion_offsets_deg = [0.0]
bidirectional = false
"""

# command -> cases, run in this order (later cases read earlier outputs: post reads plan's and part's):
# (arguments after the command, files each case must leave non-empty, relative to the work folder)
CASES: dict[str, list[tuple[list[str], list[str]]]] = {
    "config": [([], [])],
    "scene": [(["--out", "scene"], ["scene/scene.xml", "scene/mandrel.stl"])],
    "path": [(["--config", "short.toml", "--out", "path"], ["path/desired_path.csv", "path/course.png"])],
    "manifold": [
        (
            ["--config", "short.toml", "--pose", "0", "--out", "manifold"],
            ["manifold/manifold.png", "manifold/manifold.json"],
        )
    ],
    "selfmotion": [
        (
            ["--config", "short.toml", "--pose", "0", "--seeds", "4", "--out", "selfmotion"],
            ["selfmotion/selfmotion.json", "selfmotion/selfmotion.png"],
        )
    ],
    "plan": [(["--config", "short.toml", "--out", "plan"], ["plan/joint_trajectory.csv", "plan/report.json"])],
    "run": [
        (
            ["--config", "short.toml", "--out", "run"],
            ["run/simulated_path.csv", "run/recording.rrd", "run/paths.png", "run/report.json"],
        )
    ],
    "ply": [(["--config", "part.toml", "--ply", "0", "--out", "ply"], ["ply/courses.csv", "ply/tows.csv"])],
    "part": [(["--config", "part.toml", "--no-sim", "--out", "part"], ["part/part_program.csv", "part/report.json"])],
    "post": [
        (["--config", "short.toml", "--plan", "plan/joint_trajectory.csv", "--out", "post"], ["post/course.nc"]),
        (["--config", "part.toml", "--part", "part", "--out", "post_part"], ["post_part/part.nc"]),
    ],
    "bench": [(["--quick", "--out", "bench"], ["bench/bench.json", "bench/bench.md"])],
}


def parser_commands(parser: argparse.ArgumentParser) -> list[str]:
    """The subcommand names of ``parser``, in the order the parser lists them."""
    subparsers = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return [name for action in subparsers for name in action.choices]


def _run(afpsim_exe: Path, argv: list[str], cwd: Path) -> str:
    start = time.perf_counter()
    done = subprocess.run([str(afpsim_exe), *argv], cwd=cwd, capture_output=True, text=True)
    line = f"  {time.perf_counter() - start:6.1f} s  afpsim {' '.join(argv)}"
    print(line, flush=True)
    if done.returncode != 0:
        sys.exit(f"wheel step: `afpsim {' '.join(argv)}` exited {done.returncode}:\n{done.stdout}{done.stderr}")
    return done.stdout


def main() -> None:
    work = Path(sys.argv[1]).resolve()
    afpsim_exe = Path(sys.executable).parent / "afpsim"
    installed = Path(afpsim.__file__).resolve()
    if Path(sys.prefix).resolve() not in installed.parents:
        sys.exit(f"wheel step: afpsim is imported from {installed}, not from the environment {sys.prefix}")
    commands = parser_commands(build_parser())
    missing = [c for c in commands if c not in CASES]
    unknown = [c for c in CASES if c not in commands]
    if missing or unknown:
        sys.exit(f"wheel step: commands without a case: {missing}; cases for no command: {unknown}")
    (work / "short.toml").write_text(SHORT)
    (work / "part.toml").write_text(TWO_COURSES)
    _run(afpsim_exe, ["--help"], work)
    for command in commands:
        _run(afpsim_exe, [command, "--help"], work)
    for command, cases in CASES.items():
        for args, files in cases:
            out = _run(afpsim_exe, [command, *args], work)
            if command == "config":
                tomllib.loads(out)  # the printed default reads back as TOML
            empty = [f for f in files if not (work / f).is_file() or (work / f).stat().st_size == 0]
            if empty:
                sys.exit(f"wheel step: `afpsim {command} {' '.join(args)}` left no (or an empty) {empty}")
    print(f"wheel step: {len(commands)} commands, each --help and its cases, from {installed.parent}")


if __name__ == "__main__":
    main()
