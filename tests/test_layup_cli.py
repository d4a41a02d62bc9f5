"""``afpsim ply``: the files of DESIGN.md section 7, exit codes."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from afpsim.app.cli import main


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def test_ply_writes_the_contract_files(tmp_path: Path) -> None:
    cfg = _write(tmp_path / "hoop.toml", "[part]\nplies_deg = [45.0, 90.0]\nraster_cell_m = 0.002\n")
    out = tmp_path / "out"
    assert main(["ply", "--config", str(cfg), "--out", str(out), "--ply", "1", "--quiet"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["courses.csv", "coverage.png", "report.json", "tows.csv"]
    with open(out / "courses.csv", encoding="utf-8") as f:
        assert next(csv.reader(f)) == ["ply", "course", "s", "x", "y", "z", "qw", "qx", "qy", "qz"]
    with open(out / "tows.csv", encoding="utf-8") as f:
        assert next(csv.reader(f)) == ["ply", "course", "tow", "s_start", "s_end"]
    tows = np.loadtxt(out / "tows.csv", delimiter=",", skiprows=1)
    assert np.all(tows[:, 0] == 1) and np.all(tows[:, 4] > tows[:, 3])
    plies = json.loads((out / "report.json").read_text())["part"]["plies"]
    assert len(plies) == 1
    keys = {
        "angle_deg",
        "courses",
        "gap_area_share",
        "overlap_area_share",
        "max_gap_width_mm",
        "max_overlap_width_mm",
        "max_angle_deviation_deg",
        "tow_cuts",
        "layup_time_s",
        "transit_time_s",
    }
    assert keys <= set(plies[0])
    assert plies[0]["angle_deg"] == 90.0 and plies[0]["layup_time_s"] is None
    assert plies[0]["courses"] == int(tows[:, 1].max()) + 1


def test_ply_strict_exits_3_on_a_steering_violation(tmp_path: Path, capsys: object) -> None:
    cfg = _write(tmp_path / "zero.toml", '[part]\nplies_deg = [0.0]\nstrategy = "rotational"\nraster_cell_m = 0.003\n')
    out = tmp_path / "out"
    assert main(["ply", "--config", str(cfg), "--out", str(out), "--quiet"]) == 0
    assert main(["ply", "--config", str(cfg), "--out", str(out), "--quiet", "--strict"]) == 3
    err = capsys.readouterr().err  # type: ignore[attr-defined]
    assert "min_steering_radius_m" in err and err.count("\n") == 1


def test_ply_bad_index_exits_2(tmp_path: Path) -> None:
    assert main(["ply", "--out", str(tmp_path / "o"), "--ply", "9", "--quiet"]) == 2
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


@pytest.mark.parametrize(("angle", "start", "end"), [(45.0, 0.67, 0.72), (-45.0, 0.67, 0.77), (0.0, 0.66, 0.76)])
def test_ply_with_overlapping_trims_exits_2_naming_both_keys(
    angle: float, start: float, end: float, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Trims that meet on the duct leave no ply: refused before any course is integrated."""
    cfg = _write(
        tmp_path / "c.toml",
        f"[course]\ns0_m = {start}\ntrim_start_m = {start}\ntrim_end_m = {end}\n[part]\nplies_deg = [{angle}]\n",
    )
    assert main(["ply", "--config", str(cfg), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "course.trim_start_m" in err and "course.trim_end_m" in err and "overlap" in err
    assert not (tmp_path / "o").exists()
