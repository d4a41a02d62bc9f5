"""The lowest-versions environment: every direct dependency at the lower bound pyproject.toml declares.

``python .ci/lowest.py bounds``  prints the bounds as ``name==version`` constraints (for ``uv pip compile -c``);
``python .ci/lowest.py oldest-python``  prints the oldest Python ``requires-python`` admits (``3.10``);
``python .ci/lowest.py check LOCK``  fails unless LOCK (a ``uv pip compile`` output) installs each direct
dependency at exactly its declared lower bound (so a bound raised or lowered without a new lock is caught),
and unless docs/ci.md's table of tested versions lists every bound.

The direct dependencies are ``[project].dependencies`` and the extras CI installs (EXTRAS); a requirement
pinned with ``==`` (the lint tools) is its own bound. docs/ci.md says how the lock is made.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import tomllib
from packaging.requirements import Requirement
from packaging.specifiers import SpecifierSet
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
EXTRAS = ("test", "ray")
DOC = ROOT / "docs" / "ci.md"


def project() -> dict[str, Any]:
    """The ``[project]`` table of pyproject.toml."""
    table: dict[str, Any] = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return table


def oldest_python() -> str:
    """The lower bound of ``requires-python`` (which must be a single ``>=``)."""
    spec = SpecifierSet(project()["requires-python"])
    (only,) = list(spec)
    if only.operator != ">=":
        sys.exit(f"lowest: requires-python = {str(spec)!r} must be one '>=' bound")
    return only.version


def direct_requirements() -> list[Requirement]:
    """The runtime requirements and those of EXTRAS, without the project's own extras (``afpsim[lint]``)."""
    table = project()
    extras = table["optional-dependencies"]
    reqs = [Requirement(r) for r in table["dependencies"]]
    pending = list(EXTRAS)
    seen: set[str] = set()
    while pending:
        extra = pending.pop()
        if extra in seen:
            continue
        seen.add(extra)
        for text in extras[extra]:
            req = Requirement(text)
            if canonicalize_name(req.name) == canonicalize_name(table["name"]):
                pending.extend(req.extras)
            else:
                reqs.append(req)
    return reqs


def lower_bound(req: Requirement) -> str:
    """The version of the requirement's ``>=`` or ``==`` specifier; a requirement without one has no bound."""
    versions = [s.version for s in req.specifier if s.operator in (">=", "==")]
    if len(versions) != 1:
        sys.exit(f"lowest: {req} needs exactly one '>=' or '==' bound in pyproject.toml")
    return versions[0]


def bounds() -> list[str]:
    """Each direct requirement pinned at its lower bound, its environment marker kept."""
    return [f"{r.name}=={lower_bound(r)}" + (f"; {r.marker}" if r.marker else "") for r in direct_requirements()]


def check(lock: Path) -> None:
    """Exit 1 unless ``lock`` was made for the oldest declared Python and pins each direct dependency at its bound."""
    text = lock.read_text()
    if f"--python-version {oldest_python()}" not in text:
        sys.exit(f"lowest: {lock} was not made for Python {oldest_python()} (requires-python); run .ci/lock")
    pinned: dict[str, str] = {}
    for line in text.splitlines():
        text = line.split("#", 1)[0].strip()
        if "==" in text:
            name, version = (part.strip() for part in text.split(";", 1)[0].split("==", 1))
            pinned[canonicalize_name(name)] = version
    wrong = []
    for req in direct_requirements():
        if req.marker is not None and "python_version" in str(req.marker) and canonicalize_name(req.name) not in pinned:
            continue  # a dependency of other Pythons than the lock's
        got, want = pinned.get(canonicalize_name(req.name)), lower_bound(req)
        if got is None or Version(got) != Version(want):
            wrong.append(f"{req.name}: lock {got}, bound {want}")
    if wrong:
        sys.exit(f"lowest: {lock} does not match pyproject.toml's lower bounds ({'; '.join(wrong)}); run .ci/lock")
    rows = {line.split("|")[1].strip(): line.split("|")[2].strip() for line in DOC.read_text().splitlines()
            if line.startswith("| ") and line.count("|") > 3}  # fmt: skip
    stale = [f"{r.name} {lower_bound(r)}" for r in direct_requirements() if rows.get(r.name) != lower_bound(r)]
    if rows.get("Python") != oldest_python():
        stale.append(f"Python {oldest_python()}")
    if stale:
        sys.exit(f"lowest: docs/ci.md's table of tested versions lacks {stale} (name | bound)")
    print(f"lowest: {lock.name} installs every direct dependency at its lower bound ({len(pinned)} packages)")


if __name__ == "__main__":
    if sys.argv[1:2] == ["bounds"]:
        print("\n".join(bounds()))
    elif sys.argv[1:2] == ["oldest-python"]:
        print(oldest_python())
    elif sys.argv[1:2] == ["check"] and len(sys.argv) == 3:
        check(Path(sys.argv[2]))
    else:
        sys.exit("usage: python .ci/lowest.py bounds | oldest-python | check LOCK")
