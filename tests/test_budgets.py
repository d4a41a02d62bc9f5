"""Work budgets (afpsim.budgets): every key that scales work is refused before the work, naming the largest value.

The unit tests hold the mechanism (the largest value allowed is the boundary
of the estimate, the machine's memory caps any budget); the command-line
tests hold one key of every command that has one, each refused with exit 2
and one line within seconds.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import pytest

from afpsim import budgets
from afpsim.app.cli import main
from afpsim.budgets import Budget, check_scaling
from afpsim.config import Config
from afpsim.errors import BudgetError


def _budget(gb: float, seconds: float = math.inf) -> Budget:
    return Budget(gb * 1e9, seconds, gb, math.inf)


def test_the_largest_value_allowed_is_the_boundary_of_the_estimate() -> None:
    def cost(n: float) -> tuple[float, float]:
        return n * 1e6, 0.0  # 1 MB per unit

    check_scaling("k", 1000, cost, _budget(1.0), 1)  # 1 GB fits exactly
    with pytest.raises(BudgetError) as info:
        check_scaling("k", 1001, cost, _budget(1.0), 1)
    assert info.value.key == "k" and info.value.largest.startswith("<= 1000 ")
    assert "k = 1001 needs about 1 GB" in str(info.value) and "plan.memory_budget_gb = 1" in str(info.value)


def test_a_cell_size_is_bounded_from_below() -> None:
    def cost(cell: float) -> tuple[float, float]:
        return 1.0 / cell**2, 0.0

    with pytest.raises(BudgetError) as info:
        check_scaling("cell", 1e-5, cost, _budget(1.0), 0.01, integer=False)
    smallest = float(info.value.largest.split()[1])
    assert info.value.largest.startswith(">= ")
    assert cost(smallest)[0] <= 1e9 < cost(smallest * 0.99)[0]


def test_time_is_budgeted_like_memory() -> None:
    with pytest.raises(BudgetError, match=r"--seeds = 1000 needs about 1e\+03 s.*allowed: <= 120 "):
        check_scaling("--seeds", 1000, lambda n: (0.0, n), _budget(1.0, 120.0), 1)


def test_a_400_digit_value_is_refused_with_the_true_largest_value() -> None:
    with pytest.raises(BudgetError) as info:
        check_scaling("--seeds", 10**400, lambda n: (0.0, 0.5 * n), _budget(1.0, 120.0), 1)
    assert str(info.value).startswith("--seeds = <an integer of 401 digits> needs more than any machine has")
    assert info.value.largest.startswith("<= 240 ")


def test_no_budget_goes_beyond_the_machines_memory(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(budgets, "physical_memory_bytes", lambda: 2e9)
    cfg = Config()
    cfg = dataclasses.replace(cfg, plan=dataclasses.replace(cfg.plan, memory_budget_gb=1e6))
    budget = Budget.of(cfg)
    assert budget.memory_bytes == 2e9
    with pytest.raises(BudgetError, match=r"the machine's memory \(2 GB; plan.memory_budget_gb = 1e\+06\)"):
        check_scaling("k", 3000, lambda n: (n * 1e6, 0.0), budget, 1)


def test_physical_memory_is_read_from_the_system() -> None:
    memory = budgets.physical_memory_bytes()
    assert memory > 1e8


@pytest.mark.parametrize(
    ("case", "args", "words"),
    [
        ("raster", ["ply", "--config", "{c}", "--out", "{o}"], ("part.raster_cell_m = 0.0001 needs about", ">= ")),
        ("plies", ["ply", "--config", "{c}", "--out", "{o}"], ("part.plies_deg (plies) = 2000", "allowed: <= ")),
        ("seeds", ["selfmotion", "--pose", "0", "--seeds", "1000000", "--out", "{o}"], ("--seeds = 1000000",)),
        (
            "full",
            ["plan", "--config", "{c}", "--out", "{o}"],
            ("psi_samples = 100000", "machine's memory (16 GB"),
        ),
    ],
)
def test_keys_that_scale_work_are_refused_at_once(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    case: str,
    args: list[str],
    words: tuple[str, ...],
) -> None:
    monkeypatch.setattr(budgets, "physical_memory_bytes", lambda: 16e9)  # the same refusal on any machine
    text = {
        "raster": "[part]\nraster_cell_m = 1e-4\n",
        "plies": "[part]\nplies_deg = [" + ", ".join(["45.0"] * 2000) + "]\n",
        "seeds": "",
        "full": "[plan]\npsi_samples = 100000\nsearch = 'full'\nmemory_budget_gb = 1e6\ntime_budget_s = 1e9\n",
    }[case]
    (tmp_path / "c.toml").write_text(text)
    out = tmp_path / "out"
    t0 = time.perf_counter()
    code = main([a.format(c=tmp_path / "c.toml", o=out) for a in args])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and err.startswith("afpsim: error: "), err
    assert all(w in err for w in words), err
    assert time.perf_counter() - t0 < 30.0 and not out.exists()
