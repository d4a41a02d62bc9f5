"""The built wheel holds the whole source tree: every file under afpsim/, every file under models/ (as afpsim.models).

The wheel is built once per session with ``pip wheel --no-deps`` from a copy of the files a build
reads, so stale build folders of a working checkout cannot leak into it. A wheel that lacks a
subpackage or a model file (made from the real one) must be caught.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# what a build of afpsim reads (those present); a build that needs more fails loudly here
BUILD_INPUTS = ("pyproject.toml", "setup.py", "README.md", "afpsim", "models")
# source folders and where their files land in the wheel
SOURCES = {"afpsim": "afpsim", "models": "afpsim/models"}


def source_files(root: Path) -> set[str]:
    """Every file the wheel must hold, as its path inside the wheel (bytecode and numba caches left out)."""
    out = set()
    for folder, target in SOURCES.items():
        for path in (root / folder).rglob("*"):
            rel = path.relative_to(root / folder)
            if path.is_file() and "__pycache__" not in rel.parts and path.suffix != ".pyc":
                out.add(f"{target}/{rel.as_posix()}")
    return out


def wheel_files(wheel: Path) -> set[str]:
    """The files of ``wheel`` outside its ``.dist-info`` folder."""
    with zipfile.ZipFile(wheel) as zf:
        return {n for n in zf.namelist() if not n.endswith("/") and ".dist-info/" not in n}


def wheel_mismatch(wheel: Path, root: Path) -> tuple[list[str], list[str]]:
    """``(missing, extra)``: source files the wheel lacks, and wheel files with no source, sorted."""
    want, have = source_files(root), wheel_files(wheel)
    return sorted(want - have), sorted(have - want)


@pytest.fixture(scope="session")
def built_wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wheel of this checkout, built once per session."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    for name in BUILD_INPUTS:
        path = ROOT / name
        if not path.exists():
            continue
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            src.mkdir(exist_ok=True)
            shutil.copy2(path, src / name)
    done = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp / "dist"), str(src)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    (wheel,) = (tmp / "dist").glob("afpsim-*.whl")
    return wheel


def _without(wheel: Path, prefix: str, out: Path) -> Path:
    """A copy of ``wheel`` without the files whose path starts with ``prefix``."""
    with zipfile.ZipFile(wheel) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.infolist():
            if not item.filename.startswith(prefix):
                dst.writestr(item, src.read(item))
    return out


def _deepest_subpackage(root: Path) -> str:
    """The most deeply nested package under afpsim/ (ties: the first by name), as ``afpsim/a/b/``."""
    packages = sorted(p.parent.relative_to(root).as_posix() for p in (root / "afpsim").rglob("__init__.py"))
    return max(packages, key=lambda p: p.count("/")) + "/"


def assert_wheel_complete(wheel: Path, root: Path) -> None:
    """Fail naming every source file ``wheel`` lacks and every file it has with no source."""
    missing, extra = wheel_mismatch(wheel, root)
    assert not missing, f"the wheel lacks {missing}"
    assert not extra, f"the wheel has files with no source: {extra}"


def test_wheel_holds_every_module_and_model_file(built_wheel: Path) -> None:
    assert_wheel_complete(built_wheel, ROOT)
    names = wheel_files(built_wheel)
    assert "afpsim/py.typed" in names and "afpsim/models/machine.toml" in names


def test_wheel_entry_point_is_the_cli(built_wheel: Path) -> None:
    with zipfile.ZipFile(built_wheel) as zf:
        (entry,) = [n for n in zf.namelist() if n.endswith(".dist-info/entry_points.txt")]
        text = zf.read(entry).decode()
    assert "afpsim = afpsim.app.cli:main" in text


@pytest.mark.parametrize("dropped", ["subpackage", "model file"])
def test_a_wheel_missing_files_is_caught(built_wheel: Path, tmp_path: Path, dropped: str) -> None:
    if dropped == "subpackage":
        prefix = _deepest_subpackage(ROOT)
    else:
        data = sorted(p.name for p in (ROOT / "models").iterdir() if p.is_file() and p.suffix != ".py")
        prefix = f"afpsim/models/{data[0]}"
    broken = _without(built_wheel, prefix, tmp_path / built_wheel.name)
    with pytest.raises(AssertionError, match="the wheel lacks"):
        assert_wheel_complete(broken, ROOT)
    missing, extra = wheel_mismatch(broken, ROOT)
    assert missing and all(m.startswith(prefix) for m in missing), (prefix, missing)
    assert missing == sorted(f for f in source_files(ROOT) if f.startswith(prefix))
    assert not extra
