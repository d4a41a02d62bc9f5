"""The shared names: one source, and the modules read them from it."""

from __future__ import annotations

import ast
from pathlib import Path

from afpsim import contracts

PACKAGE = Path(__file__).resolve().parents[1] / "afpsim"


def test_headers_follow_design_md() -> None:
    assert contracts.DESIRED_PATH_HEADER == ("s", "x", "y", "z", "qw", "qx", "qy", "qz")
    assert contracts.TRAJECTORY_HEADER == ("t", "mandrel", "x", "y", "z", "wrist1", "wrist2", "wrist3")
    assert contracts.SIMULATED_PATH_HEADER == ("t", "x", "y", "z", "qw", "qx", "qy", "qz", "force")
    assert contracts.RUN_FILES[-1] == contracts.MANIFOLD_FIGURE and contracts.REPORT_FILE in contracts.RUN_FILES


def test_no_module_repeats_a_contract_string() -> None:
    """A file name, MJCF name or header defined in contracts.py is not written as a literal elsewhere."""
    names = {v for k, v in vars(contracts).items() if k.isupper() and isinstance(v, str) and ("." in v or "_" in v)}
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        if path.name in ("contracts.py", "__init__.py"):
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Constant) and node.value in names:
                offenders.append(f"{path.relative_to(PACKAGE)}:{node.lineno} {node.value!r}")
    assert offenders == []


def test_every_output_name_is_known_to_the_publish() -> None:
    """Each file name contracts.py defines is in AFPSIM_FILES, so a publish removes a stale copy of any of them."""
    names = {
        v
        for k, v in vars(contracts).items()
        if k.endswith(("_FILE", "_FIGURE", "_JSON", "_MARKDOWN")) and isinstance(v, str)
    }
    assert names - set(contracts.AFPSIM_FILES) == set()

