"""A command whose input lies in its own ``--out`` leaves that input as it was (the real commands).

``afpsim post --part DIR --out DIR`` (a folder input: nothing under it is
removed), ``afpsim run --program out/course.nc --out out`` and ``afpsim part
--program out/part.nc --out out`` (program files, which their reader does not
register: the command line does). Each ``--out`` also holds an earlier
report whose manifest lists the input, so a publish that did not know it as
an input would remove it as a file of an earlier run.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from test_part_nc import TINY

from afpsim.app.cli import main
from afpsim.app.part import run_part
from afpsim.app.part_plan import first_courses
from afpsim.config import load_config
from afpsim.layup import build_plies

SHORT = "[course]\nalpha_deg = 45.0\ns0_m = 0.6\nphi0_deg = -30.0\ntrim_end_m = 0.6216\n"


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


@pytest.fixture(scope="module")
def tiny_part(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("tinypart")
    (root / "tiny.toml").write_text(TINY)
    cfg = load_config(root / "tiny.toml")
    run_part(cfg, root / "part", plies=[first_courses(p, 2) for p in build_plies(cfg)], simulate=False)
    return root / "tiny.toml", root / "part"


@pytest.mark.slow
def test_post_part_into_the_part_folder_keeps_the_part(
    tiny_part: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config, source = tiny_part
    part = tmp_path / "part"
    shutil.copytree(source, part)
    before = _files(part)
    assert {"part_program.csv", "events.csv", "report.json"} <= set(before)
    assert set(json.loads(before["report.json"])["manifest"]["files"]) >= {"part_program.csv", "events.csv"}
    for _ in range(2):  # the second run replaces the first one's part.nc, and still keeps the part
        assert main(["post", "--config", str(config), "--part", str(part), "--out", str(part), "--quiet"]) == 0
        after = _files(part)
        assert {n: after[n] for n in before} == before
        assert set(after) == set(before) | {"part.nc", "post.json"}
    assert capsys.readouterr().err == ""


def _replay_keeps_its_program(out: Path, program: str, replay: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    """Replay ``out/program`` into ``out`` (an earlier manifest lists it): kept, listed, post.json removed."""
    (out / "report.json").write_text(json.dumps({"manifest": {"files": [program, "post.json", "report.json"]}}))
    before = (out / program).read_bytes()
    code = main([*replay, "--program", str(out / program), "--out", str(out), "--quiet"])
    assert code == 0, capsys.readouterr().err
    assert (out / program).read_bytes() == before
    manifest = json.loads((out / "report.json").read_text())["manifest"]
    assert manifest["kept_inputs"] == [program] and manifest["removed"] == ["post.json"]


@pytest.mark.slow
def test_run_program_from_its_out_keeps_the_program(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "c.toml").write_text(SHORT)
    out = tmp_path / "out"
    assert main(["post", "--config", str(tmp_path / "c.toml"), "--out", str(out), "--quiet"]) == 0
    _replay_keeps_its_program(out, "course.nc", ["run", "--config", str(tmp_path / "c.toml")], capsys)


@pytest.mark.slow
def test_part_program_from_its_out_keeps_the_program(
    tiny_part: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config, source = tiny_part
    out = tmp_path / "out"
    assert main(["post", "--config", str(config), "--part", str(source), "--out", str(out), "--quiet"]) == 0
    _replay_keeps_its_program(out, "part.nc", ["part", "--config", str(config)], capsys)
