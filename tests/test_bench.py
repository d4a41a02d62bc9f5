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
from afpsim.planning.registry import METHODS

KEYS_BEFORE_THE_SPLIT = {
    "course", "method", "success", "failure", "alpha_deg", "phi0_deg", "s0_m", "turns", "scale",
    "continuous_mandrel", "n_poses", "length_m", "plan_time_s", "plan_times_s", "ik_time_s", "timings",
    "route_branch_switches", "max_pos_err_mm", "rms_pos_err_mm", "max_ang_err_deg", "rms_ang_err_deg",
    "limit_violations", "limit_violations_by_joint", "joint_travel", "weighted_travel", "min_sin_theta6",
    "branch_start", "branch_switches", "mandrel_range_deg", "mandrel_start_deg", "layup_time_s",
    "max_velocity_fraction", "plan_time_per_pose_ms", "iterations_mean", "iterations_max",
    "iterations_first_pose", "non_converged_poses", "stalled_poses", "capped_poses", "non_converged_intervals_m",
    "pressed_at_first_failure", "speed_bound_at_first_failure", "soft_steps", "mink_failure", "model_build_s",
    "simulated", "sim_failure", "first_failure_index", "manifold_at_first_failure", "mink_at_first_failure",
    "plan_time_ratio_mink_over_manifold", *bench.SIM_FIELDS,
}  # fmt: skip
"""Every key a bench.json record had before the bench became a package (issue 9: none may go)."""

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
    assert sorted((r["course"], r["method"]) for r in records) == sorted((c, m) for c in courses for m in METHODS)
    for r in records:
        assert set(bench.REQUIRED_FIELDS) <= set(r)
        assert KEYS_BEFORE_THE_SPLIT <= set(r) == bench.record_keys()
        assert isinstance(r["success"], bool) and r["plan_time_s"] > 0.0
        assert all(r[f] is None for f in bench.SIM_FIELDS)
    # the quick courses are easy: every method lays them, at its own accuracy
    for r in records:
        assert r["success"], r
        assert r["limit_violations"] == 0
        assert r["planner_work_s"] < r["plan_time_s"]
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


def test_a_simulation_step_fills_the_sim_fields(tmp_path: Path) -> None:
    one = bench.suite(Config(), quick=True)[:1]
    calls: list[str] = []

    def fake(cfg: Config, machine: Any, model: Any, plan: Any) -> dict[str, Any]:
        assert model.njnt >= 7
        calls.append(plan.report["method"])
        return {"sim_max_in_plane_err_mm": 0.5, "sim_mean_force_n": 300.0}

    records = bench.run_bench(Config(), tmp_path, simulate=fake, cases=one)
    assert sorted(calls) == sorted(METHODS)
    assert all(r["simulated"] and r["sim_max_in_plane_err_mm"] == 0.5 for r in records)
    assert all(r["sim_rms_in_plane_err_mm"] is None for r in records)


def test_summary_counts_targets_from_the_records() -> None:
    base = {"n_poses": 10, "max_ang_err_deg": 0.0, "limit_violations": 0}
    man = {**base, "course": "c", "method": "manifold", "success": True, "plan_time_s": 1.0}
    man |= {"max_pos_err_mm": 1e-12, "layup_time_s": 2.0}
    mk = {**base, "course": "c", "method": "mink", "success": False, "plan_time_s": 3.0}
    mk |= {"max_pos_err_mm": 1e-4, "layup_time_s": 2.001}
    man |= {"planner_work_s": 0.1}
    mk |= {"planner_work_s": 2.9}
    ms = {**mk, "method": "mink-multistart", "success": True, "layup_time_s": 2.0015}
    s = bench.summary([man, mk, ms])
    assert s["manifold_success"] == 1 and s["mink_success"] == 0 and s["mink-multistart_success"] == 1
    assert s["plan_time_ratio_total"] == pytest.approx(3.0)
    layup = "manifold lay-up no longer than every baseline's (within 0.1 %)"
    work = "manifold planner work >= 5x faster than mink's on every course mink lays"
    assert s["targets"][layup][0] and s["layup_no_longer"]["mink-multistart"] == [1, 1]
    assert not s["targets"][work][0]  # mink lays no course here: nothing to compare
    s2 = bench.summary([{**man, "layup_time_s": 2.1}, {**mk, "success": True}, ms])
    assert not s2["targets"][layup][0]
    assert s2["targets"][work][0] and s2["work_ratio_min"] == pytest.approx(29.0)
