"""Whole plies: time of the default ply book, and the course strategies side by side.

Run: ``python benchmarks/bench_ply.py [--repeat N] [--strategies] [--counts] [--json FILE]``.

1. Course generation + coverage analysis of the default four-ply book
   [45, -45, 0, 90] (~125 courses), target <= 5 s on 2 cores: wall time
   serially and on a two-process pool (plies are independent), the CPU time
   of the serial run, and a one-course reference (``generate_course`` of the
   default course, ~17 ms on an idle machine) measured in the same run, so a
   loaded machine shows as a slow reference.
2. ``--counts``: the share a +45 deg rotational ply of n - 5 .. n courses leaves
   bare before any tow is cut (n the rotational count: the first with none).
3. ``--strategies``: every ply angle with every course strategy (rotational,
   steered, offset, geodesic; hoops for 90 deg) at c = 0.5: courses, tow cuts
   and adds, gap and overlap shares and widths, fiber-angle deviation, steering.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from afpsim.config import Config
from afpsim.layup import PlyCoverage, analyse_coverage, build_ply
from afpsim.layup.plies import lay_courses
from afpsim.layup.strategies import course_count, rotational_courses
from afpsim.mandrel import SDuct
from afpsim.paths import SteeringRadiusWarning, generate_course

TARGET_S = 5.0


def ply_job(job: tuple[Config, int]) -> PlyCoverage:
    """Build and analyse one ply (a pool task)."""
    cfg, index = job
    return analyse_coverage(cfg, build_ply(cfg, index))


def course_reference_s(cfg: Config, repeat: int) -> float:
    duct = SDuct.from_config(cfg.mandrel)
    best = float("inf")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SteeringRadiusWarning)
        for _ in range(repeat):
            t0 = time.perf_counter()
            generate_course(duct, cfg.course, cfg.process)
            best = min(best, time.perf_counter() - t0)
    return best


def time_book(cfg: Config, repeat: int) -> dict[str, Any]:
    """Best wall time of the default book, serially and on two processes, with the serial CPU time."""
    jobs = [(cfg, i) for i in range(len(cfg.part.plies_deg))]
    serial = pool = cpu = float("inf")
    for _ in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        covs = [ply_job(j) for j in jobs]
        serial, cpu = min(serial, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    with ProcessPoolExecutor(max_workers=2) as ex:
        list(ex.map(ply_job, jobs[:2]))  # start the workers outside the clock
        for _ in range(repeat):
            t0 = time.perf_counter()
            list(ex.map(ply_job, jobs))
            pool = min(pool, time.perf_counter() - t0)
    return {
        "courses": sum(c.summary.courses for c in covs),
        "serial_wall_s": serial,
        "serial_cpu_s": cpu,
        "pool2_wall_s": pool,
        "one_course_reference_s": course_reference_s(cfg, 5 * repeat),
        "plies": [c.summary for c in covs],
    }


def strategies(cfg: Config) -> list[dict[str, Any]]:
    rows = []
    for angle in dict.fromkeys(cfg.part.plies_deg):
        kinds = ("hoop",) if abs(angle) == 90.0 else ("rotational", "steered", "offset", "geodesic")
        for kind in kinds:
            c = dataclasses.replace(
                cfg, part=dataclasses.replace(cfg.part, plies_deg=(angle,), strategy="auto" if kind == "hoop" else kind)
            )
            t0 = time.perf_counter()
            cov = ply_job((c, 0))
            rows.append({"time_s": time.perf_counter() - t0, **dataclasses.asdict(cov.summary)})
    return rows


def raw_gaps(cfg: Config, angle_deg: float, below: int) -> list[tuple[int, float]]:
    """Share of the ply left bare before any cut (c = 1) by rotational plies of n - below .. n courses."""
    duct = SDuct.from_config(cfg.mandrel)
    c = dataclasses.replace(cfg, part=dataclasses.replace(cfg.part, plies_deg=(angle_deg,), coverage=1.0))
    n = course_count(duct, c, angle_deg, "constant_angle")
    out = []
    for m in range(n - below, n + 1):
        courses = rotational_courses(duct, c, angle_deg, "constant_angle", count=m)
        out.append((m, analyse_coverage(c, lay_courses(c, 0, "rotational", courses)).summary.gap_area_share))
    return out


def _table(rows: list[dict[str, Any]]) -> str:
    head = (
        "| ply [deg] | strategy | courses | cuts / adds | gap % | overlap % | max gap / overlap [mm] "
        "| angle dev max / RMS [deg] | min radius [m] | violations | time [s] |"
    )
    lines = [head, "|" + "---|" * 11]
    for r in rows:
        lines.append(
            f"| {r['angle_deg']:+g} | {r['strategy']} | {r['courses']} | {r['tow_cuts']} / {r['tow_adds']} "
            f"| {100 * r['gap_area_share']:.2f} | {100 * r['overlap_area_share']:.2f} "
            f"| {r['max_gap_width_mm']:.1f} / {r['max_overlap_width_mm']:.1f} "
            f"| {r['max_angle_deviation_deg']:.2f} / {r['rms_angle_deviation_deg']:.2f} "
            f"| {r['min_steering_radius_m']:.3f} | {len(r['steering_violations'])} | {r['time_s']:.2f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=2, help="timed runs of the book (best is reported)")
    parser.add_argument("--strategies", action="store_true", help="also run every strategy on every ply angle")
    parser.add_argument("--counts", action="store_true", help="also the bare share of +45 deg plies of n-5..n courses")
    parser.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    args = parser.parse_args()

    cfg = Config()
    book = time_book(cfg, args.repeat)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"default book {list(cfg.part.plies_deg)}: {book['courses']} courses "
        f"(load average {load:.1f}, {os.cpu_count()} CPUs)"
    )
    print(f"  serial:        {book['serial_wall_s']:.2f} s wall, {book['serial_cpu_s']:.2f} s CPU")
    print(f"  2 processes:   {book['pool2_wall_s']:.2f} s wall   (target <= {TARGET_S:g} s on 2 cores)")
    print(f"  one course (generate_course, default): {1e3 * book['one_course_reference_s']:.1f} ms in this run")
    book_rows = [{"time_s": float("nan"), **dataclasses.asdict(p)} for p in book["plies"]]
    print(_table(book_rows))
    out: dict[str, Any] = {**book, "plies": [dataclasses.asdict(p) for p in book["plies"]], "load_average": load}
    if args.strategies:
        rows = strategies(cfg)
        print("\nstrategies side by side (c = 0.5):")
        print(_table(rows))
        out["strategies"] = rows
    if args.counts:
        out["raw_gaps_45"] = raw_gaps(cfg, 45.0, 5)
        print(
            "\n+45 deg rotational, bare before any cut: "
            + ", ".join(f"n = {m}: {100 * g:.3f} %" for m, g in out["raw_gaps_45"])
        )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(out, f, indent=2, default=str)


if __name__ == "__main__":
    main()
