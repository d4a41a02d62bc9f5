"""Figures are pure functions of arrays and result objects: they never recompute a manifold."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from afpsim.config import Config
from afpsim.machine import Machine
from afpsim.mandrel import SDuct
from afpsim.output import figures
from afpsim.planning import manifold, planner
from afpsim.planning.planner import Plan, plan_course


@pytest.fixture(scope="module")
def plan(short_cfg: Config) -> Plan:
    return plan_course(short_cfg)


def _png(path: Path) -> bool:
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_manifold_map_draws_from_the_plan_alone(
    plan: Plan, machine: Machine, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def forbidden(*args: object, **kwargs: object) -> None:
        raise AssertionError("a figure recomputed the manifold")

    monkeypatch.setattr(manifold.ClosedFormIK, "manifold", forbidden)
    monkeypatch.setattr(manifold.ClosedFormIK, "solve", forbidden)
    monkeypatch.setattr(planner, "pose_manifold", forbidden)
    figures.plot_manifold_map(machine, plan, tmp_path / "map.png")
    assert _png(tmp_path / "map.png")


def test_plan_carries_a_bounded_manifold_map(plan: Plan) -> None:
    mmap = plan.manifold_map
    assert mmap is not None and plan.tightest is not None
    assert mmap.cost.size <= planner.MAP_CELLS
    assert mmap.cost.shape == (mmap.s.size, mmap.psi.size)
    assert plan.tightest.pose == plan.metrics.tightest_pose.index  # type: ignore[union-attr]


def test_pose_manifold_and_course_figures(plan: Plan, machine: Machine, duct: SDuct, tmp_path: Path) -> None:
    t = plan.tightest
    assert t is not None
    figures.plot_pose_manifold(t.psi, t.solutions, t.feasible, machine, tmp_path / "pose.png", mark=plan.q[t.pose])
    figures.plot_course(duct, plan.course, tmp_path / "course.png")
    assert _png(tmp_path / "pose.png") and _png(tmp_path / "course.png")


def test_a_numerical_plan_has_no_manifold_map(plan: Plan, machine: Machine, tmp_path: Path) -> None:
    import dataclasses

    numeric = dataclasses.replace(plan, route=None, manifold_map=None)
    with pytest.raises(ValueError, match="manifold plan"):
        figures.plot_manifold_map(machine, numeric, tmp_path / "x.png")


def test_the_collision_overlay_is_drawn_on_at_most_overlay_cells_a_side() -> None:
    """A 100000-angle plan's blocked mask (957 stages x M) is pooled to at most OVERLAY_CELLS cells a side before
    pcolormesh (drawn node by node it took 90 s and 12 GB): a cell is blocked iff a node in it is, at the
    nodes' mean position; a mask already small enough is left as it is."""
    from afpsim.output.figures import OVERLAY_CELLS, _blocked_cells

    rng = np.random.default_rng(5)
    x, y = np.linspace(0.0, 1.9, 957), np.linspace(-180.0, 180.0, 20_000, endpoint=False)
    mask = rng.random((957, 20_000)) < 2e-5
    px, py, pm = _blocked_cells(x, y, mask)
    assert pm.shape == (px.size, py.size) and max(pm.shape) <= OVERLAY_CELLS and pm.shape[1] > OVERLAY_CELLS // 2
    bx, by = -(-957 // OVERLAY_CELLS), -(-20_000 // OVERLAY_CELLS)
    for i, j in zip(*np.nonzero(mask), strict=True):
        assert pm[i // bx, j // by]
    assert pm.sum() <= mask.sum()
    np.testing.assert_allclose(py[0], y[:by].mean())
    np.testing.assert_allclose(px[-1], x[(957 // bx) * bx :].mean())
    small = mask[:50, :300]
    sx, sy, sm = _blocked_cells(x[:50], y[:300], small)
    assert sm is small and sx.size == 50 and sy.size == 300
