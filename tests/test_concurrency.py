"""Two commands into one ``--out`` never mix files: one holds the folder, the other is refused (exit 2, the pid).

The stress test runs four writer processes, each publishing the same names
(300 CSV files and ``report.json``, each holding the writer's tag) into one
folder over and over through :class:`afpsim.files.OutputDir` (a slow publish:
300 renames between the old report's removal and the new one's arrival),
while this process samples the folder: every time a ``report.json`` is there,
the files its manifest lists must carry its tag. Without the lock the sampler
finds mixes within a few rounds. The command-line test starts two ``afpsim
plan`` of different courses into one ``--out`` at once: one exits 0, the other
exits 2 naming the first one's pid, and ``--out`` holds the winner's files only.
"""

from __future__ import annotations

import json
import multiprocessing
import subprocess
import sys
import time
from pathlib import Path

from afpsim.errors import OutputPathError
from afpsim.files import OutputDir, write_json, write_text

NAMES = tuple(f"f{i:03d}.csv" for i in range(300))
SHORT = "[course]\nalpha_deg = 45.0\ns0_m = {s0}\nphi0_deg = -30.0\ntrim_end_m = 0.6216\n"


def _writer(target: str, tag: str, rounds: int, results: multiprocessing.Queue) -> None:  # type: ignore[type-arg]
    published = refused = 0
    for k in range(rounds):
        try:
            with OutputDir(target) as out:
                for name in NAMES:
                    write_text(out.path(name), f"{tag}.{k}\n")
                write_json(out.path("report.json"), {"tag": f"{tag}.{k}"})
            published += 1
        except OutputPathError as exc:
            assert "in use by another afpsim command (pid " in str(exc), exc
            refused += 1
            time.sleep(0.005)
    results.put((tag, published, refused))


def _sample(target: Path) -> str | None:
    """A mix, if this look at the folder finds one (None: consistent or mid-publish)."""
    try:
        report = json.loads((target / "report.json").read_text())
    except (OSError, ValueError):
        return None  # no report: a publish is under way (the old report goes first)
    tag = report["tag"]
    for name in report["manifest"]["files"]:
        if name == "report.json":
            continue
        try:
            text = (target / name).read_text().strip()
        except OSError:
            return f"{name} listed by {tag} is missing"
        if text != tag:
            # the report may have been replaced between the two reads: only a report still in place counts
            try:
                again = json.loads((target / "report.json").read_text())["tag"]
            except (OSError, ValueError):
                return None
            if again == tag:
                return f"{name} holds {text}, report.json is {tag}"
    return None


def test_writers_into_one_folder_never_mix_files(tmp_path: Path) -> None:
    target = tmp_path / "out"
    target.mkdir()
    ctx = multiprocessing.get_context("fork")
    results: multiprocessing.Queue = ctx.Queue()  # type: ignore[type-arg]
    procs = [ctx.Process(target=_writer, args=(str(target), f"w{i}", 8, results)) for i in range(4)]
    start = time.monotonic()
    for p in procs:
        p.start()
    mixes, looks = [], 0
    while any(p.is_alive() for p in procs) and time.monotonic() - start < 120:
        found = _sample(target)
        looks += 1
        if found:
            mixes.append(found)
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    outcome = [results.get(timeout=5) for _ in procs]
    assert not mixes, mixes[:5]
    published = sum(o[1] for o in outcome)
    refused = sum(o[2] for o in outcome)
    assert published >= 4 and refused > 0, outcome  # they did meet, and each one did publish
    final = json.loads((target / "report.json").read_text())
    assert {(target / n).read_text().strip() for n in NAMES} == {final["tag"]}
    assert sorted(p.name for p in target.iterdir()) == [*NAMES, "report.json"]
    print(f"{published} publishes, {refused} refused, {looks} looks, no mix")


def test_two_commands_into_one_out_one_wins_the_other_is_refused_naming_it(tmp_path: Path) -> None:
    out = tmp_path / "out"
    procs = {}
    for s0 in ("0.6", "0.62"):
        (tmp_path / f"{s0}.toml").write_text(SHORT.format(s0=s0))
        procs[s0] = subprocess.Popen(
            [sys.executable, "-m", "afpsim", "plan", "--config", str(tmp_path / f"{s0}.toml"), "--out", str(out),
             "--quiet"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
    errs = {s0: p.communicate(timeout=300)[1] for s0, p in procs.items()}
    codes = {s0: p.returncode for s0, p in procs.items()}
    assert sorted(codes.values()) == [0, 2], (codes, errs)
    winner = next(s0 for s0, c in codes.items() if c == 0)
    loser = next(s0 for s0, c in codes.items() if c == 2)
    line = errs[loser].strip()
    assert "\n" not in line and f"in use by another afpsim command (pid {procs[winner].pid})" in line, line
    report = json.loads((out / "report.json").read_text())
    assert report["config"]["course"]["s0_m"] == float(winner)
    assert sorted(report["manifest"]["files"]) == sorted(p.name for p in out.iterdir())
    rows = (out / "desired_path.csv").read_text().splitlines()
    assert len(rows) - 1 == report["course"]["n_samples"]
