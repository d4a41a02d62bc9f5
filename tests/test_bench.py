"""``afpsim bench``: the quick suite end to end, its files, and bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

import afpsim.app.bench as bench
from afpsim.config import Config

pytestmark = pytest.mark.slow  # planning + MuJoCo pipelines


def afpsim(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "afpsim", *args], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[subprocess.CompletedProcess[str], Path]:
    out = tmp_path_factory.mktemp("bench")
    return afpsim("bench", "--quick", "--out", str(out)), out


def test_quick_bench_runs_end_to_end_and_writes_its_three_files(
    quick: tuple[subprocess.CompletedProcess[str], Path],
) -> None:
    res, out = quick
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in out.iterdir()) == ["bench.json", "bench.md", "bench.png"]
    assert (out / "bench.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "bench.md").read_text()
    for heading in ("## Machine", "## Suite", "## Results", "## Summary", "## Targets", "## Diagnosis"):
        assert heading in md
    assert "| course | method |" in md and "| course | method |" in res.stdout


def test_bench_json_has_one_record_per_course_and_method_with_the_required_fields(
    quick: tuple[subprocess.CompletedProcess[str], Path],
) -> None:
    _, out = quick
    records = json.loads((out / "bench.json").read_text())
    assert isinstance(records, list)
    courses = {r["course"] for r in records}
    assert len(courses) == len(bench.suite(Config(), quick=True))
    assert sorted((r["course"], r["method"]) for r in records) == sorted(
        (c, m) for c in courses for m in ("manifold", "mink")
    )
    for r in records:
        assert set(bench.REQUIRED_FIELDS) <= set(r)
        assert isinstance(r["success"], bool) and r["plan_time_s"] > 0.0
        assert all(r[f] is None for f in bench.SIM_FIELDS)
    # the quick courses are easy: both methods lay them, at their own accuracy
    for r in records:
        assert r["success"], r
        assert r["limit_violations"] == 0
        limit = 1e-9 if r["method"] == "manifold" else 1e-3
        assert r["max_pos_err_mm"] < limit
    assert any(r["continuous_mandrel"] for r in records)


def test_a_bad_config_exits_2_with_one_line_and_no_files(tmp_path: Path) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[baseline]\nmax_iterations = 0\n")
    out = tmp_path / "out"
    res = afpsim("bench", "--quick", "--config", str(cfg), "--out", str(out))
    assert res.returncode == 2
    assert "baseline.max_iterations" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not out.exists() or not any(out.iterdir())


def test_a_simulation_step_fills_the_sim_fields(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    one = bench.suite(Config(), quick=True)[:1]
    monkeypatch.setattr(bench, "suite", lambda base, quick=False: one)
    calls: list[str] = []

    def fake(cfg: Config, machine: Any, model: Any, plan: Any) -> dict[str, Any]:
        assert model.njnt >= 7
        calls.append(plan.report["method"])
        return {"sim_max_in_plane_err_mm": 0.5, "sim_mean_force_n": 300.0}

    records = bench.run_bench(Config(), tmp_path, simulate=fake)
    assert sorted(calls) == ["manifold", "mink"]
    assert all(r["simulated"] and r["sim_max_in_plane_err_mm"] == 0.5 for r in records)
    assert all(r["sim_rms_in_plane_err_mm"] is None for r in records)


def test_summary_counts_targets_from_the_records() -> None:
    base = {"n_poses": 10, "max_ang_err_deg": 0.0, "limit_violations": 0}
    man = {**base, "course": "c", "method": "manifold", "success": True, "plan_time_s": 1.0}
    man |= {"max_pos_err_mm": 1e-12, "layup_time_s": 2.0}
    mk = {**base, "course": "c", "method": "mink", "success": False, "plan_time_s": 3.0}
    mk |= {"max_pos_err_mm": 1e-4, "layup_time_s": 2.001}
    s = bench.summary([man, mk])
    assert s["manifold_success"] == 1 and s["mink_success"] == 0
    assert s["plan_time_ratio_total"] == pytest.approx(3.0)
    assert all(met for met, _ in s["targets"].values())
    s2 = bench.summary([{**man, "layup_time_s": 2.1}, mk])
    assert not s2["targets"]["manifold lay-up time no longer than mink's"][0]
