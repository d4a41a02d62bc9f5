"""Every script under examples/ runs on the short course and uses only the public API."""

from __future__ import annotations

import ast
import runpy
from pathlib import Path

import pytest
from conftest import short_course_toml

import afpsim

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples").glob("*.py"))


def test_there_are_examples() -> None:
    assert len(EXAMPLES) >= 4


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_example_uses_only_the_public_api(path: Path) -> None:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    imported = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    imported += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    assert not [m for m in imported if m and m.startswith("afpsim.")]
    used = {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute) and getattr(n.value, "id", "") == "afpsim"}
    assert used <= set(afpsim.__all__), used - set(afpsim.__all__)
    assert len(path.read_text(encoding="utf-8").splitlines()) <= 60


@pytest.mark.slow
@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_example_runs_on_the_short_course(path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    config = tmp_path / "short.toml"
    config.write_text(short_course_toml(), encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    argv = ["--config", str(config)]
    if path.stem == "batch":
        argv += ["--angles", "-30", "0", "--workers", "2"]
    result = runpy.run_path(str(path), run_name="example")["main"](argv)
    assert result
    if path.stem == "plan_simulate_record":
        assert (tmp_path / "recording.rrd").stat().st_size > 0
        assert result["max_in_plane_err_mm"] < 0.1
