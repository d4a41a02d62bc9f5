"""Fuzz every input reader with hostile files: each must exit 2 with one stderr line and leave nothing behind.

Readers (:mod:`afpsim.reading`) and the command that reads each before any work:

- ``--config`` TOML: ``afpsim config --config FILE``;
- machine file: ``afpsim manifold --pose 0`` with ``machine.file``;
- NC profile: ``afpsim post --plan`` with ``post.profile`` (read before the plan);
- plan file: ``afpsim post --plan FILE`` and ``afpsim run --plan FILE`` on the short course;
- NC program: ``afpsim run --program FILE`` on the short course, ``afpsim part --program FILE``;
- part folder: ``afpsim post --part DIR`` (``part_program.csv``, ``events.csv``).

Each reader gets the hostile variants that fit its format (:func:`_variants`):
a NUL byte, bytes that are not UTF-8, a 400-digit integer, text in a number,
a row cut short or a file cut mid-row, a file one byte over the reader's
limit (sparse), ``/dev/zero``, a FIFO, a folder, a symlink to a device; NC
programs a repeated address; plans and programs of another course, reversed,
or covering only part of the course, and a part program given to ``run``.
Every case runs the command line in-process and must exit 2 with exactly one
line on stderr that starts with ``afpsim: error:`` and names the input, no
traceback, and no file written beside the inputs.
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import short_course_toml

from afpsim.app.cli import main
from afpsim.app.post import post_course
from afpsim.config import Config
from afpsim.contracts import EVENTS_HEADER, PART_PROGRAM_HEADER, TRAJECTORY_HEADER
from afpsim.machine import Machine, default_machine_path
from afpsim.nc_profile import default_profile_path, load_nc_profile
from afpsim.paths import course_for
from afpsim.planning.planner import plan_course, write_trajectory_csv
from afpsim.reading import MAX_PROGRAM_BYTES, MAX_TABLE_BYTES, MAX_TOML_BYTES
from afpsim.sim.plan_file import PlanFile

BIG = "1" + "0" * 400
Variant = Callable[[Path], Path]
"""Writes one hostile input under a folder and returns its path."""


def _text(name: str, text: str | bytes) -> Variant:
    def make(root: Path) -> Path:
        path = root / name
        path.write_bytes(text.encode() if isinstance(text, str) else text)
        return path

    return make


def _special(name: str, kind: str, limit: int) -> Variant:
    def make(root: Path) -> Path:
        path = root / name
        if kind == "oversized":
            with open(path, "wb") as f:
                f.truncate(limit + 1)
        elif kind == "fifo":
            os.mkfifo(path)
        elif kind == "folder":
            path.mkdir()
        elif kind == "symlink to /dev/zero":
            path.symlink_to("/dev/zero")
        else:
            return Path("/dev/zero")
        return path

    return make


def _mid_line(text: str, line: int) -> int:
    """An offset in the middle of line ``line`` (1-based) of ``text``."""
    lines = text.splitlines(keepends=True)
    return sum(len(x) for x in lines[: line - 1]) + len(lines[line - 1]) // 2


def _with_line(text: str, line: int, change: Callable[[str], str]) -> str:
    lines = text.splitlines()
    lines[line - 1] = change(lines[line - 1])
    return "\n".join(lines) + "\n"


def _variants(name: str, text: str, fmt: str, limit: int) -> dict[str, Variant]:
    """The hostile variants of one input ``text`` of format ``toml``, ``table`` or ``nc``."""
    n = min(3, len(text.splitlines()))
    if fmt == "table":
        n = len(text.splitlines()) // 2
    mid = _mid_line(text, n)
    out: dict[str, Variant] = {
        "NUL byte": _text(name, text[:mid] + "\x00" + text[mid:]),
        "not UTF-8": _text(name, text[:mid].encode() + b"\xff\xfe" + text[mid:].encode()),
    }
    out |= {kind: _special(name, kind, limit) for kind in ("oversized", "fifo", "folder", "symlink to /dev/zero")}
    out["/dev/zero"] = _special(name, "/dev/zero", limit)
    if fmt == "toml":
        key = next(line for line in text.splitlines() if re.match(r"\w+ = [-\d]", line))
        k = key.split(" = ")[0]
        out["huge integer"] = _text(name, text.replace(key, f"{k} = {BIG}", 1))
        out["text in a number"] = _text(name, text.replace(key, f"{k} = 1.0abc", 1))
    if fmt in ("table", "nc"):
        out["cut mid-row"] = _text(name, text[: _mid_line(text, len(text.splitlines()) // 2)])
    if fmt == "table":
        out["short row"] = _text(name, _with_line(text, n, lambda s: s.rsplit(",", 1)[0]))
        out["text in a number"] = _text(name, _with_line(text, n, lambda s: "abc" + s))
        out["huge integer"] = _text(name, _with_line(text, n, lambda s: BIG + "," + s.split(",", 1)[1]))
        out["blank line"] = _text(name, _with_line(text, n, lambda s: "\n" + s))
    if fmt == "nc":
        g1 = next(i for i, s in enumerate(text.splitlines(), 1) if " G1 " in s and " X" in s)
        out["X twice"] = _text(name, _with_line(text, g1, lambda s: s.replace(" X", " X1.0 X", 1)))
        out["F twice"] = _text(name, _with_line(text, g1, lambda s: s.replace(" F", " F1. F", 1)))
        out["huge integer"] = _text(name, _with_line(text, g1, lambda s: s.replace(" X", f" X{BIG} Q", 1)))
        out["text in a number"] = _text(name, _with_line(text, g1, lambda s: s.replace(" X", " XABC", 1)))
    return out


@dataclasses.dataclass(frozen=True)
class Inputs:
    """The honest inputs the variants are made from."""

    root: Path
    config: Path
    plan: str
    program: str
    reversed_program: str


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory, short_cfg: Config, machine: Machine) -> Inputs:
    """The short course's plan file and program, and the same course laid backwards (posted through the API)."""
    root = tmp_path_factory.mktemp("readers")
    (root / "short.toml").write_text(short_course_toml())
    plan = plan_course(short_cfg, machine, analysis=False)
    write_trajectory_csv(root / "plan.csv", plan.trajectory, short_cfg.plan.control_rate_hz)
    course, profile = course_for(short_cfg), load_nc_profile()
    program = post_course(short_cfg, machine, course, plan.trajectory, profile).text
    data = np.loadtxt(root / "plan.csv", delimiter=",", skiprows=1)
    backwards = post_course(short_cfg, machine, course, PlanFile(data[:, 0], data[::-1, 1:]), profile).text
    return Inputs(root, root / "short.toml", (root / "plan.csv").read_text(), program, backwards)


def _part_tables() -> tuple[str, str]:
    """A small part program and its events, as ``afpsim part`` writes them (the reader refuses before any check)."""
    rows = [
        f"{0.001 * i:.12g},0.1,0.2,0.3,0.4,0.5,-0.6,0.7,0,{i // 4},{'layup' if i % 4 else 'approach'},"
        + (f"{0.01 * i:.12g}" if i % 4 else "")
        for i in range(12)
    ]
    events = [f"{0.001 * i:.12g},0,{i // 2},{i % 4},{'add' if i % 2 == 0 else 'cut'}" for i in range(6)]
    return (
        ",".join(PART_PROGRAM_HEADER) + "\n" + "\n".join(rows) + "\n",
        ",".join(EVENTS_HEADER) + "\n" + "\n".join(events) + "\n",
    )


def _part_folder(variant: Variant, which: str) -> Variant:
    program, events = _part_tables()

    def make(root: Path) -> Path:
        folder = root / "part"
        folder.mkdir()
        (folder / "part_program.csv").write_text(program)
        (folder / "events.csv").write_text(events)
        tmp = root / "tmp"
        tmp.mkdir()
        made = variant(tmp)
        target = folder / which
        target.unlink()
        if made == Path("/dev/zero"):
            target.symlink_to(made)
        else:
            os.rename(made, target)
        shutil.rmtree(tmp)
        return folder

    return make


def _cases(inputs: Inputs) -> dict[str, tuple[Variant, Callable[[Path], list[str]], str]]:
    """Case name -> (make the input, the command line given the input's path, what the one line must name)."""
    cfg = str(inputs.config)
    machine_text = default_machine_path().read_text()
    profile_text = default_profile_path().read_text()
    config_text = inputs.config.read_text() + "[plan]\npsi_samples = 720\nmemory_budget_gb = 4.0\n"
    plan_csv = str(inputs.root / "plan.csv")
    cases: dict[str, tuple[Variant, Callable[[Path], list[str]], str]] = {}

    def out(p: Path) -> str:
        return str(p.parent / "out")

    def with_key(section: str, key: str) -> Callable[[Path], list[str]]:
        def args(p: Path) -> list[str]:
            c = p.parent / "c.toml"
            c.write_text(f'{inputs.config.read_text()}[{section}]\n{key} = "{p}"\n')
            if section == "machine":
                return ["manifold", "--config", str(c), "--pose", "0", "--out", out(p), "--quiet"]
            return ["post", "--config", str(c), "--plan", plan_csv, "--out", out(p), "--quiet"]

        return args

    for label, v in _variants("c.toml", config_text, "toml", MAX_TOML_BYTES).items():
        cases[f"--config: {label}"] = (v, lambda p: ["config", "--config", str(p)], "c.toml")
    machine_variants = _variants("m.toml", machine_text, "toml", MAX_TOML_BYTES)
    machine_variants["cut mid-row"] = _text("m.toml", machine_text[: _mid_line(machine_text, 30)])
    for label, v in machine_variants.items():
        cases[f"machine file: {label}"] = (v, with_key("machine", "file"), "m.toml")
    profile_variants = _variants("p.toml", profile_text, "toml", MAX_TOML_BYTES)
    profile_variants["cut mid-row"] = _text("p.toml", profile_text[: _mid_line(profile_text, 20)])
    for label, v in profile_variants.items():
        cases[f"nc profile: {label}"] = (v, with_key("post", "profile"), "p.toml")

    def post_plan(p: Path) -> list[str]:
        return ["post", "--config", cfg, "--plan", str(p), "--out", out(p), "--quiet"]

    def run_plan(p: Path) -> list[str]:
        return ["run", "--config", cfg, "--plan", str(p), "--out", out(p), "--quiet"]

    plan_variants = _variants("plan.csv", inputs.plan, "table", MAX_TABLE_BYTES)
    lines = inputs.plan.splitlines()
    rows = [r.split(",") for r in lines[1:]]
    reversed_rows = [",".join([a[0], *b[1:]]) for a, b in zip(rows, rows[::-1], strict=True)]
    plan_variants["reversed rows"] = _text("plan.csv", "\n".join([lines[0], *reversed_rows]) + "\n")
    plan_variants["half of the course"] = _text("plan.csv", "\n".join(lines[: len(lines) // 2]) + "\n")
    slow = [",".join([repr(float(r[0]) * 1e9), *r[1:]]) for r in rows]
    plan_variants["slowed down 1e9 times"] = _text("plan.csv", "\n".join([lines[0], *slow]) + "\n")
    for label, v in plan_variants.items():
        cases[f"post --plan: {label}"] = (v, post_plan, "plan.csv")
    for label in ("NUL byte", "short row", "reversed rows", "half of the course"):
        cases[f"run --plan: {label}"] = (plan_variants[label], run_plan, "plan.csv")

    def other(p: Path) -> list[str]:
        c = p.parent / "other.toml"
        c.write_text(inputs.config.read_text().replace("phi0_deg = -30.0", "phi0_deg = -20.0"))
        return ["post", "--config", str(c), "--plan", str(p), "--out", out(p), "--quiet"]

    cases["post --plan: another course's plan"] = (_text("plan.csv", inputs.plan), other, "plan.csv")

    def run_program(p: Path) -> list[str]:
        return ["run", "--config", cfg, "--program", str(p), "--out", out(p), "--quiet"]

    program_variants = _variants("c.nc", inputs.program, "nc", MAX_PROGRAM_BYTES)
    layup = [i for i, s in enumerate(inputs.program.splitlines()) if " G1 " in s]
    cut = "\n".join(inputs.program.splitlines()[: layup[len(layup) // 2]]) + "\nM30\n%\n"
    program_variants["half of the course"] = _text("c.nc", cut)
    program_variants["the course laid backwards"] = _text("c.nc", inputs.reversed_program)
    program_variants["a part program"] = _text("c.nc", inputs.program.replace("(AFPSIM COURSE)", "(AFPSIM PART)", 1))
    for label, v in program_variants.items():
        cases[f"run --program: {label}"] = (v, run_program, "c.nc")

    def other_program(p: Path) -> list[str]:
        c = p.parent / "other.toml"
        c.write_text(inputs.config.read_text().replace("phi0_deg = -30.0", "phi0_deg = -20.0"))
        return ["run", "--config", str(c), "--program", str(p), "--out", out(p), "--quiet"]

    cases["run --program: another course's program"] = (_text("c.nc", inputs.program), other_program, "c.nc")

    part_program = inputs.program.replace("(AFPSIM COURSE)", "(AFPSIM PART)", 1)
    for label, v in _variants("p.nc", part_program, "nc", MAX_PROGRAM_BYTES).items():
        cases[f"part --program: {label}"] = (v, lambda p: ["part", "--program", str(p), "--out", out(p)], "p.nc")

    def post_part(p: Path) -> list[str]:
        return ["post", "--part", str(p), "--out", out(p), "--quiet"]

    program_csv, events_csv = _part_tables()
    for which, text in (("part_program.csv", program_csv), ("events.csv", events_csv)):
        variants = _variants(which, text, "table", MAX_TABLE_BYTES)
        variants["last line end missing"] = _text(which, text.rstrip("\n"))
        if which == "events.csv":
            variants["unknown event"] = _text(which, text.replace(",cut", ",explode", 1))
            variants["tow 400 digits"] = _text(which, text.replace(",1,cut", f",{BIG},cut", 1))
        else:
            variants["unknown phase"] = _text(which, text.replace(",layup,", ",lay-up,", 1))
        for label, v in variants.items():
            cases[f"post --part {which}: {label}"] = (_part_folder(v, which), post_part, which)
    return cases


def test_every_reader_refuses_every_hostile_input_with_one_line(
    inputs: Inputs, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cases = _cases(inputs)
    assert len(cases) >= 100
    t0 = time.perf_counter()
    failures = []
    for i, (name, (make, args_of, names)) in enumerate(cases.items()):
        root = tmp_path / f"case{i}"
        root.mkdir()
        path = make(root)
        args = args_of(path)
        before = sorted(p.name for p in root.iterdir())
        code = main(args)
        _, err = capsys.readouterr()
        lines = err.strip().splitlines()
        ok = (
            code == 2
            and len(lines) == 1
            and lines[0].startswith("afpsim: error: ")
            and "Traceback" not in err
            and (names if path.name != "zero" else "/dev/zero") in lines[0]
            and sorted(p.name for p in root.iterdir()) == before
        )
        if not ok:
            failures.append(f"{name}: exit {code}: {err.strip()[:300]}")
    elapsed = time.perf_counter() - t0
    print(f"{len(cases)} hostile inputs in {elapsed:.1f} s")
    assert not failures, "\n".join(failures)


def test_the_part_tables_the_reader_expects_are_the_contracts() -> None:
    from afpsim.app.post_part import EVENTS_COLUMNS, PART_PROGRAM_COLUMNS
    from afpsim.sim.plan_file import PLAN_COLUMNS

    assert tuple(c.name for c in PART_PROGRAM_COLUMNS) == PART_PROGRAM_HEADER
    assert tuple(c.name for c in EVENTS_COLUMNS) == EVENTS_HEADER
    assert tuple(c.name for c in PLAN_COLUMNS) == TRAJECTORY_HEADER
