"""The benchmark's courses and where it ran: the suite, its rationale and the machine info."""

from __future__ import annotations

import dataclasses
import os
import platform
import time
from dataclasses import dataclass
from importlib import metadata
from typing import Any

from afpsim.config import Config, CourseConfig

SCALES = (3.0, 2.5)
HOOP_INSET_M = 0.2
"""Hoops sit this far from the entry or the engine face, where the centreline is nearly parallel to the axis."""

RATIONALE = """\
- Fiber angles 0, +-30, +-45, 60 and 90 deg (hoop) on the S-inlet at two scales
  (k = 3.0, L = 1.372 m and k = 2.5, L = 1.143 m), full length between the trim
  limits (hoops: one turn).
- Start angles: 0 and +-30 deg courses wind at most ~210 deg round the part, so
  three start angles each (mirrored for -30: 175, 90, 0; -90 deg lets the -30
  course run the mandrel past its -180 deg stop, so it is not used).
- A 45 deg course winds ~360 deg round the part between the trims: with the
  Table 1 mandrel range of +-180 deg it can only be laid when it starts about
  +-175 deg, so the +-45 deg courses use phi0 = -175 and +175 deg.
- 60 deg courses wind ~600 deg: they need the continuous mandrel option
  (`machine.continuous_mandrel`), which is what a cell laying them has. A
  one-turn hoop winds 360 deg: like the 45 deg courses it fits the Table 1
  range when it starts near +-175 deg (s0 = 0.05 or 0.2 m, phi0 = -175 deg
  plans without the option; phi0 = 0 is refused, exit 3). The suite's hoops
  use the option so that their start angle is free
  (`tests/test_cli_defects.py::test_7_hoop_claim_in_docs_matches_the_planner`).
- Hoops sit 0.2 m from the entry or the engine face. At mid-duct the section is
  tilted 25 deg to the axis, so a hoop there crosses the head's wrist1 seam
  (fiber angle 112.5 deg for the 157.5 deg head mount) and cannot be laid by
  this cell with either method.
"""


@dataclass(frozen=True)
class BenchCase:
    """One course of the suite.

    Attributes:
        name: Label in the table, e.g. ``k3 +45 phi-175``.
        scale: Mandrel scale factor k.
        course: The course configuration.
        continuous_mandrel: Whether the mandrel axis is unlimited.
    """

    name: str
    scale: float
    course: CourseConfig
    continuous_mandrel: bool = False

    def config(self, base: Config) -> Config:
        """``base`` with this case's mandrel scale, machine option and course."""
        return dataclasses.replace(
            base,
            mandrel=dataclasses.replace(base.mandrel, scale=self.scale),
            machine=dataclasses.replace(base.machine, continuous_mandrel=self.continuous_mandrel),
            course=self.course,
        )


def make_case(base: CourseConfig, scale: float, alpha: float, phi0: float, **course: Any) -> BenchCase:
    continuous = abs(alpha) >= 60.0
    hoop = abs(alpha) == 90.0
    kind = "hoop" if hoop else f"{alpha:+g}"
    where = f" s0={course['s0_m']:.2f}" if hoop else ""
    name = f"k{scale:g} {kind}{where} phi{phi0:+g}{' cont' if continuous else ''}"
    fields: dict[str, Any] = {"kind": "constant_angle", "alpha_deg": alpha, "phi0_deg": phi0, "turns": 0.0}
    fields.setdefault("s0_m", base.trim_start_m)
    fields.update(course)
    return BenchCase(name, scale, dataclasses.replace(base, **fields), continuous)


def suite(base: Config, quick: bool = False) -> list[BenchCase]:
    """The benchmark's courses (see :data:`RATIONALE`); ``quick`` is a tiny suite of short ones."""
    c = base.course
    if quick:
        L3 = base.mandrel.base_length_m * 3.0
        L25 = base.mandrel.base_length_m * 2.5
        return [
            make_case(c, 3.0, 0.0, 0.0, s0_m=0.5, trim_end_m=L3 - 0.7),
            make_case(c, 2.5, 30.0, -90.0, s0_m=0.3, trim_end_m=L25 - 0.45),
            make_case(c, 3.0, 90.0, -175.0, s0_m=HOOP_INSET_M, turns=0.1),
        ]
    cases: list[BenchCase] = []
    for k in SCALES:
        L = base.mandrel.base_length_m * k
        for phi0 in (-175.0, -90.0, 0.0):
            cases.append(make_case(c, k, 0.0, phi0))
        for phi0 in (-175.0, -90.0, 0.0):
            cases.append(make_case(c, k, 30.0, phi0))
        for phi0 in (175.0, 90.0, 0.0):
            cases.append(make_case(c, k, -30.0, phi0))
        for alpha in (45.0, -45.0):
            for phi0 in (-175.0, 175.0):
                cases.append(make_case(c, k, alpha, phi0))
        for phi0 in (-175.0, -90.0, 0.0):
            cases.append(make_case(c, k, 60.0, phi0))
        cases.append(make_case(c, k, 90.0, -175.0, s0_m=HOOP_INSET_M, turns=1.0))
        cases.append(make_case(c, k, 90.0, 0.0, s0_m=L - HOOP_INSET_M, turns=1.0))
    return cases


def machine_info() -> dict[str, Any]:
    """Where the benchmark ran: platform, CPU and the versions that decide the timings."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    versions = {}
    for pkg in ("numpy", "scipy", "numba", "mujoco", "mink", "daqp", "qpsolvers", "toppra"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = "missing"
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "platform": platform.platform(),
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "cpus_available": affinity,
        "python": platform.python_version(),
        "versions": versions,
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "load_average_start": load_average(),
    }


def load_average() -> list[float] | None:
    """1, 5 and 15 minute load averages (other work on the machine skews the timings)."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None
