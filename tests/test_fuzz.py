"""Fuzz the inputs: every numeric config key and machine-file key with awkward values, and unusable paths.

Each case runs the command line in-process and must either succeed or exit 2
with exactly one line on stderr and no file written. Which command runs
decides how deep a value goes:

- ``[mandrel]``, ``[course]``, ``[process]``: ``afpsim path`` (mandrel,
  course generation, output folder); its figure is replaced by a stub so the
  suite stays fast;
- machine-file keys: ``afpsim manifold --pose 0`` (machine file, closed-form
  inverse kinematics of one pose, output folder; figure stubbed);
- the other sections: ``afpsim config`` (loading and range checks).
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Any

import pytest

from afpsim._toml import tomllib
from afpsim.app import commands
from afpsim.app.cli import main
from afpsim.config import Config
from afpsim.machine import default_machine_path

VALUES: dict[str, str] = {
    "-1": "-1",
    "0": "0",
    "nan": "nan",
    "inf": "inf",
    "-inf": "-inf",
    "string 5": '"5"',
    "list": "[1.0]",
}
SHORT_COURSE = {"alpha_deg": "45.0", "s0_m": "0.6", "phi0_deg": "-30.0", "trim_end_m": "0.6216"}
DEEP = ("mandrel", "course", "process")


def _numeric_config_keys() -> list[tuple[str, str]]:
    keys = []
    for section in dataclasses.fields(Config):
        cls = typing.get_type_hints(Config)[section.name]
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            tp = hints[f.name]
            if tp in (int, float) or typing.get_origin(tp) is tuple:
                keys.append((section.name, f.name))
    return keys


def _machine_keys() -> list[tuple[str, int | None, str]]:
    """(table, joint index or None, key) of every numeric machine-file key; ranges on a revolute and a prismatic."""
    data = tomllib.loads(default_machine_path().read_text())
    keys: list[tuple[str, int | None, str]] = [("top", None, k) for k, v in data.items() if isinstance(v, float)]
    for table in ("tool", "cell", "head"):
        keys += [(table, None, k) for k, v in data[table].items() if isinstance(v, (int, float))]
    names = sorted({k for j in data["joint"] for k, v in j.items() if isinstance(v, (int, float)) and k != "name"})
    for n, key in enumerate(names):
        joint = next(i for i in range(n, n + 7) if key in data["joint"][i % 7]) % 7
        keys.append(("joint", joint, key))
    keys += [("joint", 0, "range_deg"), ("joint", 3, "range_m")]
    return keys


def _toml_value(value: Any) -> str:
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def _machine_text(table: str, joint: int | None, key: str, raw: str) -> str:
    data = tomllib.loads(default_machine_path().read_text())
    lines = []
    for k, v in data.items():
        if not isinstance(v, (dict, list)):
            lines.append(f"{k} = {raw if table == 'top' and k == key else _toml_value(v)}")
    for i, j in enumerate(data["joint"]):
        lines.append("[[joint]]")
        mine = table == "joint" and i == joint
        lines += [f"{k} = {raw if mine and k == key else _toml_value(v)}" for k, v in j.items()]
    for name, t in data.items():
        if isinstance(t, dict):
            lines.append(f"[{name}]")
            lines += [f"{k} = {raw if table == name and k == key else _toml_value(v)}" for k, v in t.items()]
    return "\n".join(lines) + "\n"


@pytest.fixture(autouse=True)
def _stub_figures(monkeypatch: pytest.MonkeyPatch) -> None:
    def stub(*args: Any, **kwargs: Any) -> None:
        path = next(a for a in (*args, *kwargs.values()) if isinstance(a, Path))
        path.write_bytes(b"\x89PNG stub")

    monkeypatch.setattr(commands, "plot_course", stub)
    monkeypatch.setattr(commands, "plot_pose_manifold", stub)


def _check(args: list[str], root: Path, capsys: pytest.CaptureFixture[str], case: str) -> int:
    before = sorted(p.name for p in root.iterdir())
    code = main(args)
    _, err = capsys.readouterr()
    lines = err.strip().splitlines()
    if code == 0:
        assert all(line.startswith("afpsim: warning: ") for line in lines), (case, err)
    else:
        assert code == 2, (case, code, err)
        assert len(lines) == 1 and lines[0].startswith("afpsim: error: "), (case, err)
        assert sorted(p.name for p in root.iterdir()) == before, (case, "files were written")
    return code


def test_every_numeric_config_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    outcomes: dict[int, int] = {}
    for section, key in _numeric_config_keys():
        for label, raw in VALUES.items():
            root = tmp_path / f"{section}.{key}.{label.replace(' ', '_')}"
            root.mkdir()
            course = {} if section == "course" and key in SHORT_COURSE else SHORT_COURSE
            text = "[course]\n" + "".join(f"{k} = {v}\n" for k, v in course.items() if k != key or section != "course")
            if section == "course":
                text += f"{key} = {raw}\n"
            else:
                text += f"[{section}]\n{key} = {raw}\n"
            (root / "c.toml").write_text(text)
            command = ["path", "--out", str(root / "out")] if section in DEEP else ["config"]
            code = _check([command[0], "--config", str(root / "c.toml"), *command[1:], "--quiet"], root, capsys,
                          f"{section}.{key} = {raw}")  # fmt: skip
            outcomes[code] = outcomes.get(code, 0) + 1
    assert outcomes.get(2, 0) > outcomes.get(0, 0) > 0, outcomes  # most of these values are bad somewhere


def test_every_machine_file_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    keys = _machine_keys()
    assert len(keys) >= 20
    outcomes: dict[int, int] = {}
    for table, joint, key in keys:
        for label, raw in VALUES.items():
            root = tmp_path / f"{table}{'' if joint is None else joint}.{key}.{label.replace(' ', '_')}"
            root.mkdir()
            (root / "m.toml").write_text(_machine_text(table, joint, key, raw))
            text = "".join(f"{k} = {v}\n" for k, v in SHORT_COURSE.items())
            (root / "c.toml").write_text(f'[machine]\nfile = "{root / "m.toml"}"\n[course]\n{text}')
            args = ["manifold", "--config", str(root / "c.toml"), "--out", str(root / "out"), "--quiet"]
            code = _check(args, root, capsys, f"{table}[{joint}].{key} = {raw}")
            outcomes[code] = outcomes.get(code, 0) + 1
    assert outcomes.get(0, 0) > 0 and outcomes.get(2, 0) > 0, outcomes


@pytest.mark.parametrize(
    "case", ["config not UTF-8", "config folder", "machine not UTF-8", "machine folder", "plan not UTF-8",
             "plan folder", "out is a file", "out under a file"],
)  # fmt: skip
def test_unusable_paths(tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str) -> None:
    (tmp_path / "bad.bin").write_bytes(b"\xff\xfe\x00 not text")
    (tmp_path / "folder").mkdir()
    (tmp_path / "afile").write_text("x")
    target = str(tmp_path / ("bad.bin" if "UTF-8" in case else "folder"))
    out = str(tmp_path / "out")
    args: list[str]
    if case.startswith("config"):
        args = ["path", "--config", target, "--out", out]
    elif case.startswith("machine"):
        (tmp_path / "c.toml").write_text(f'[machine]\nfile = "{target}"\n')
        args = ["manifold", "--config", str(tmp_path / "c.toml"), "--out", out]
    elif case.startswith("plan"):
        args = ["run", "--plan", target, "--out", out]
    else:
        out = str(tmp_path / "afile") if case == "out is a file" else str(tmp_path / "afile" / "o")
        args = ["path", "--out", out]
    assert _check(args, tmp_path, capsys, case) == 2
