"""``afpsim post --part DIR``: a part program (``part_program.csv``, ``events.csv``) as ``part.nc``.

The part program of ``afpsim part`` is cut where its phase changes; each run
becomes one section of the program:

- ``layup``: blocks placed as for one course (:func:`afpsim.output.nc_blocks.place_blocks`):
  the controller's motion between them (linear joint interpolation with the
  profile's blends, rounded to the written resolution, timed by the written
  feeds) keeps the TCP within ``post.chord_tolerance_m`` and the tool axis
  within ``post.angle_tolerance_deg`` of the course being laid, checked every
  ``post.check_spacing_m``. The course comes from the ply book the
  configuration describes (:func:`afpsim.layup.build_plies`, as ``afpsim part``
  builds it); the lay-up rows' forward kinematics must be those courses'
  poses at their ``s`` (else a :class:`ConfigError`: the directory was written
  with another configuration). Every tow event of ``events.csv`` is a block
  point; its M-code (``M`` add / cut with the tow number, tows 1-based in the
  program, 0-based in ``events.csv``) follows the block that ends there.
- ``retract``, ``transit``, ``approach``: the joint-space rule: from each
  block point, the farthest row such that every program row in between lies
  within the joint tolerance of the block's linear-in-time interpolation
  (linear axes ``post.chord_tolerance_m``, rotary axes ``post.angle_tolerance_deg``;
  checked at every 1 kHz row, so position and timing both follow the rows).
- ``settle``: a dwell (G4) of the settle time; compaction goes on before it
  and off after the lay-up's last cuts.

The written program is read back with the dialect's reader and checked before
it is published: every block point equals the one placed to the written
resolution, block times to the feed resolution, every event at its instant
(same bound), and the controller's velocities and accelerations over the
whole program within the machine's limits.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from afpsim.config import Config
from afpsim.contracts import (
    EVENTS_FILE,
    JOINT_NAMES,
    PART_NC_FILE,
    PART_PROGRAM_FILE,
    PART_PROGRAM_HEADER,
    POST_REPORT_FILE,
)
from afpsim.errors import AfpsimError, ConfigError, InfeasiblePathError
from afpsim.files import OutputDir, write_json, write_text
from afpsim.kinematics import T_mandrel_tcp
from afpsim.machine import Machine
from afpsim.nc_profile import NCProfile, load_nc_profile
from afpsim.output.chord import CourseReference
from afpsim.output.controller import BlendedMotion
from afpsim.output.nc import Function, Move, Section, feed_resolution, format_program, inverse_time
from afpsim.output.nc_blocks import Tolerance, motion_deviation, place_blocks, shrink_until_clear, written_motion
from afpsim.output.nc_read import NCProgram, parse_program
from afpsim.reading import Column, read_table

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

PHASE_NAMES = ("layup", "retract", "transit", "approach", "settle")


@dataclass(frozen=True)
class PartRows:
    """``part_program.csv`` and ``events.csv`` read back."""

    t: FloatArray
    q: FloatArray
    ply: IntArray
    course: IntArray
    phase: tuple[str, ...]
    s: FloatArray
    ev_t: FloatArray
    ev_ply: IntArray
    ev_course: IntArray
    ev_tow: IntArray
    ev_add: NDArray[np.bool_]


PART_PROGRAM_COLUMNS = (
    *(Column(name) for name in PART_PROGRAM_HEADER[:8]),
    Column("ply", kind="int"),
    Column("course", kind="int"),
    Column("phase", kind="choice", choices=PHASE_NAMES),
    Column("s", empty=True),
)
"""How ``part_program.csv`` is read (:func:`afpsim.reading.read_table`): numbers, ply and course indices, phases."""

EVENTS_COLUMNS = (
    Column("t"),
    Column("ply", kind="int"),
    Column("course", kind="int"),
    Column("tow", kind="int", hi=63),
    Column("event", kind="choice", choices=("add", "cut")),
)
"""How ``events.csv`` is read: 0-based tows (at most 64 per course), ``add`` or ``cut``."""


def read_part_dir(path: str | Path) -> PartRows:
    """Read a directory written by ``afpsim part`` by the rules of :mod:`afpsim.reading`.

    Both tables are afpsim's own, so a last row without its line end (a file
    cut short) is refused too.

    Raises:
        ConfigError: one line naming the file, the line and the column.
    """
    d = Path(path)
    if not d.is_dir():
        raise ConfigError(f"--part {d}: not a folder; allowed: a folder from afpsim part")
    rows = read_table(d / PART_PROGRAM_FILE, PART_PROGRAM_FILE, PART_PROGRAM_COLUMNS, final_newline=True)
    events = read_table(d / EVENTS_FILE, EVENTS_FILE, EVENTS_COLUMNS, final_newline=True)
    if len(rows) < 2:
        raise ConfigError(f"--part {d}: {PART_PROGRAM_FILE} has no rows; allowed: a folder from afpsim part")
    return PartRows(
        t=rows["t"],
        q=np.column_stack([rows[name] for name in JOINT_NAMES]),
        ply=rows["ply"],
        course=rows["course"],
        phase=tuple(str(p) for p in rows["phase"]),
        s=rows["s"],
        ev_t=events["t"],
        ev_ply=events["ply"],
        ev_course=events["course"],
        ev_tow=events["tow"],
        ev_add=events["event"] == "add",
    )


def runs(phase: tuple[str, ...]) -> list[tuple[str, int, int]]:
    """``(phase, first row, end row)`` of every run of one phase, in order."""
    p = np.array(phase)
    cut = np.flatnonzero(p[1:] != p[:-1]) + 1
    edges = [0, *cut.tolist(), len(p)]
    return [(str(p[a]), a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def joint_tolerance(cfg: Config, machine: Machine) -> FloatArray:
    """The transit rule's tolerance per joint: ``chord_tolerance_m`` (linear), ``angle_tolerance_deg`` (rotary)."""
    rot = math.radians(cfg.post.angle_tolerance_deg)
    return np.array([rot if j.revolute else cfg.post.chord_tolerance_m for j in machine.joints])


def _within(t: FloatArray, q: FloatArray, i: int, j: int, tol: FloatArray) -> bool:
    u = (t[i : j + 1] - t[i]) / (t[j] - t[i])
    line = q[i] + u[:, None] * (q[j] - q[i])
    return bool(np.all(np.abs(q[i : j + 1] - line) <= tol))


def place_joint_blocks(t: FloatArray, q: FloatArray, tol: FloatArray) -> IntArray:
    """Row indices of the block points of a non-lay-up section (first and last included).

    From each block point the farthest row whose time-linear chord holds every
    row in between within ``tol`` (galloping search, then bisection).
    """
    n = len(t)
    out = [0]
    while out[-1] < n - 1:
        i = out[-1]
        lo, hi = i + 1, i + 2
        while hi <= n - 1 and _within(t, q, i, hi, tol):
            lo, hi = hi, i + 2 * (hi - i)
        hi = min(hi, n)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if _within(t, q, i, mid, tol):
                lo = mid
            else:
                hi = mid
        out.append(lo)
    return np.array(out, dtype=np.int64)


def place_joint_times(
    profile: NCProfile,
    machine: Machine,
    t: FloatArray,
    q: FloatArray,
    tol: FloatArray,
    slope: float = 0.05,
    max_rounds: int = 40,
) -> tuple[FloatArray, FloatArray]:
    """Block times and joints of a non-lay-up section, rest to rest (retract, transit, approach all are).

    The greedy placement (:func:`place_joint_blocks`) gives the longest
    blocks; as on the lay-up, the durations then follow them through a cone
    envelope (change by at most ``slope`` per second), so the controller's
    blends fit between neighbouring blocks at the acceleration limits
    (a blend needs ``|dv| / a_max``, at most the shorter block; on rows
    accelerating at ``limit_fraction`` of the limit that holds while
    neighbours differ by less than ``2 / limit_fraction - 1``). The written
    blocks (rounded, timed by their feed words) are checked at every row;
    where a row leaves ``tol`` or a blend exceeds a limit the durations there
    shrink by 15 %. A block point between rows is their linear interpolation
    in time (1 kHz rows: below 1e-6 rad or m from the sampled move).

    Returns:
        Block times [s] (on the rows' clock) and joints ``(n, 7)``.
    """
    idx = place_joint_blocks(t, q, tol)
    if len(idx) == 2:
        return t[idx], q[idx]
    mids = 0.5 * (t[idx[:-1]] + t[idx[1:]])

    def joints_at(times: FloatArray) -> FloatArray:
        return np.column_stack([np.interp(times, t, q[:, j]) for j in range(q.shape[1])])

    def failures(times: FloatArray) -> tuple[FloatArray, BlendedMotion]:
        motion = written_motion(profile, machine, times, joints_at(times))
        line = np.column_stack([np.interp(t, motion.T + times[0], motion.Q[:, j]) for j in range(q.shape[1])])
        return t[(np.abs(line - q) > tol).any(axis=1)], motion

    times = shrink_until_clear(t, mids, np.diff(t[idx]), machine, slope, max_rounds, failures)
    return times, joints_at(times)


class _RowTrajectory:
    """The lay-up rows as a :class:`~afpsim.sim.simulate.JointTrajectory` (cubic spline in time)."""

    def __init__(self, t: FloatArray, q: FloatArray) -> None:
        self._spline = CubicSpline(t, q, axis=0)
        self._t = t
        self.duration = float(t[-1] - t[0])

    @property
    def t_waypoints(self) -> FloatArray:
        return self._t

    def sample(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        tt = np.asarray(t, dtype=float).reshape(-1)
        s = self._spline
        return np.asarray(s(tt), dtype=float), np.asarray(s(tt, 1), dtype=float), np.asarray(s(tt, 2), dtype=float)


@dataclass
class _Placed:
    """Block points as placed (the reader's points: every G1 end and every dwell end), in program order."""

    T: list[float] = dataclasses.field(default_factory=list)
    Q: list[FloatArray] = dataclasses.field(default_factory=list)
    kind: list[str] = dataclasses.field(default_factory=list)


def _event_functions(rows: PartRows, idx: IntArray) -> list[Function]:
    out = []
    for k in idx:
        add = bool(rows.ev_add[k])
        tow = int(rows.ev_tow[k]) + 1
        out.append(Function("tow_add" if add else "tow_cut", tow=tow, comment=f"{'add' if add else 'cut'} tow {tow}"))
    return out


def post_part(cfg: Config, machine: Machine, rows: PartRows, profile: NCProfile, plies: Any) -> tuple[str, dict]:
    """The part program text and the ``post.json`` facts (see the module docstring)."""
    from afpsim.mandrel import SDuct
    from afpsim.planning.part_program import desired_poses

    p = cfg.post
    tol = Tolerance(p.chord_tolerance_m, math.radians(p.angle_tolerance_deg), p.check_spacing_m)
    jtol = joint_tolerance(cfg, machine)
    duct = SDuct.from_config(cfg.mandrel)
    t, q = rows.t, rows.q
    placed = _Placed()
    # the program clock runs on the written feeds; block times are placed on the rows' clock
    sections: list[Section] = []
    used = np.zeros(rows.ev_t.size, dtype=bool)
    worst = {"layup_chord_mm": 0.0, "layup_tool_axis_deg": 0.0, "joint_deviation_share_of_tolerance": 0.0}
    counts = dict.fromkeys(PHASE_NAMES, 0)
    run_list = runs(rows.phase)
    timings = {"layup_place_s": 0.0, "joint_place_s": 0.0}
    for r, (phase, a, b) in enumerate(run_list):
        label = f"ply {rows.ply[a]} course {rows.course[a]}"
        nxt = run_list[r + 1][0] if r + 1 < len(run_list) else ""
        prev = run_list[r - 1][0] if r else ""
        # a settle is a dwell up to the next run's first row; the run after it starts there
        lo = a if prev == "settle" else max(a - 1, 0)
        if phase == "settle":
            if np.abs(q[a:b] - q[a]).max(initial=0.0) > 0.0:
                raise ConfigError(f"--part: the settle rows {a}..{b - 1} move; allowed: a part program of afpsim part")
            end = float(t[b]) if b < len(t) else float(t[b - 1])
            items: list[Move | Function] = [
                Function("compaction_on", comment="compaction on"),
                Function("dwell", seconds=end - float(t[a]), comment="settle"),
            ]
            placed.T.append(end)
            placed.Q.append(q[b - 1])
            placed.kind.append("dwell")
            sections.append(Section(phase, label, items))
            continue
        hi = b if nxt == "settle" else b - 1
        if phase == "layup":
            ply, course_i = int(rows.ply[a]), int(rows.course[a])
            course = plies[ply].courses[course_i]
            T_des = desired_poses(duct, course, rows.s[a:b])
            fk = T_mandrel_tcp(machine, q[a:b])
            off = float(np.linalg.norm(fk[:, :3, 3] - T_des[:, :3, 3], axis=1).max())
            if off > 1e-6:
                raise ConfigError(
                    f"--part: the lay-up rows of ply {ply} course {course_i} are {off * 1e3:.4f} mm off that course "
                    "of the configured ply book; allowed: the configuration the part was written with"
                )
            t0 = time.perf_counter()
            ref = CourseReference(course, spacing=min(1.0e-4, 0.5 * p.check_spacing_m))
            tt, qq = t[lo : hi + 1] - t[lo], q[lo : hi + 1]
            mine = np.flatnonzero(
                (rows.ev_ply == ply) & (rows.ev_course == course_i)
                & (rows.ev_t >= t[lo] - 1e-9) & (rows.ev_t <= t[hi] + 1e-9) & ~used
            )  # fmt: skip
            used[mine] = True
            ev_local = rows.ev_t[mine] - t[lo]
            T, _ = place_blocks(ref, machine, profile, _RowTrajectory(tt, qq), tt, qq, tol, forced=ev_local)
            Q = _RowTrajectory(tt, qq).sample(T)[0]
            motion = written_motion(profile, machine, T, Q)
            _, dist, angle = motion_deviation(ref, machine, motion, 0.5 * p.check_spacing_m)
            acc = (np.abs(motion.blend_acceleration) / machine.acceleration_limits).max()
            timings["layup_place_s"] += time.perf_counter() - t0
            if dist.max() > tol.distance or angle.max() > tol.angle or acc > 1.0 + 1e-9:
                raise InfeasiblePathError(
                    f"afpsim post: {label}: no block placement within post.chord_tolerance_m = "
                    f"{p.chord_tolerance_m:g} and the acceleration limits (worst {dist.max() * 1e3:.4f} mm, "
                    f"{math.degrees(angle.max()):.4f} deg, {acc:.3f} x a joint's limit); allowed: a larger tolerance"
                )
            worst["layup_chord_mm"] = max(worst["layup_chord_mm"], float(dist.max() * 1e3))
            worst["layup_tool_axis_deg"] = max(worst["layup_tool_axis_deg"], float(np.degrees(angle.max())))
            items = []
            at = np.abs(ev_local[:, None] - T[None, :])
            nearest = np.argmin(at, axis=1) if T.size else np.zeros(0, dtype=np.int64)
            if mine.size and at[np.arange(mine.size), nearest].max() > 1e-9:
                raise AfpsimError("afpsim post: a tow event is not a block point (internal error)")
            items += _event_functions(rows, mine[nearest == 0])
            for k in range(1, len(T)):
                items.append(Move(Q[k], float(T[k] - T[k - 1])))
                placed.T.append(float(T[k] + t[lo]))
                placed.Q.append(Q[k])
                placed.kind.append(phase)
                items += _event_functions(rows, mine[nearest == k])
            items.append(Function("compaction_off", comment="compaction off"))
            counts[phase] += len(T) - 1
            sections.append(Section(phase, label, items))
            continue
        t0 = time.perf_counter()
        tt, qq = t[lo : hi + 1], q[lo : hi + 1]
        T, Q = place_joint_times(profile, machine, tt, qq, jtol)
        timings["joint_place_s"] += time.perf_counter() - t0
        written = written_motion(profile, machine, T, Q)
        line = np.column_stack([np.interp(tt, written.T + T[0], written.Q[:, j]) for j in range(7)])
        dev = float((np.abs(line - qq) / jtol).max())
        if dev > 1.0 + 1e-9:
            raise InfeasiblePathError(
                f"afpsim post: {phase} {label}: no block placement within the joint tolerance ({dev:.3f} x)"
            )
        worst["joint_deviation_share_of_tolerance"] = max(worst["joint_deviation_share_of_tolerance"], dev)
        items = []
        for k in range(1, len(T)):
            items.append(Move(Q[k], float(T[k] - T[k - 1])))
            placed.T.append(float(T[k]))
            placed.Q.append(Q[k])
            placed.kind.append(phase)
        counts[phase] += len(T) - 1
        sections.append(Section(phase, label, items))
    if not used.all():
        k = int(np.flatnonzero(~used)[0])
        raise ConfigError(f"--part: the tow event at t = {rows.ev_t[k]:g} s is on no lay-up; allowed: afpsim part's")
    header = [
        f"PART {len({(int(a), int(b)) for a, b in zip(rows.ply, rows.course, strict=True)})} COURSES, "
        f"{sum(1 for ph, _, _ in run_list if ph == 'layup')} LAY-UP SEGMENTS, {rows.ev_t.size} TOW EVENTS",
        f"CHORD TOLERANCE {p.chord_tolerance_m * 1e3:g} MM {p.angle_tolerance_deg:g} DEG; WORST "
        f"{worst['layup_chord_mm']:.4f} MM {worst['layup_tool_axis_deg']:.4f} DEG",
        f"TRANSITS WITHIN {p.chord_tolerance_m * 1e3:g} MM / {p.angle_tolerance_deg:g} DEG PER AXIS OF THE ROWS",
    ]
    text, motion_blocks = format_program(profile, machine, Move(q[0], rapid=True, comment="start"), sections, header,
                                         "afpsim part")  # fmt: skip
    program = parse_program(text, profile, machine, PART_NC_FILE, cfg.process.tow_count)
    check = _round_trip(program, profile, machine, placed, rows)
    from afpsim.output.replay import controller_limits

    limits = controller_limits(program, machine, profile)
    report = {
        "profile": {"name": profile.name, "version": profile.version, "source": profile.source},
        "program": {
            "file": PART_NC_FILE,
            "bytes": len(text.encode()),
            "lines": text.count("\n"),
            "motion_blocks": motion_blocks,
            "blocks_by_phase": counts,
            "tow_events": int(rows.ev_t.size),
            "rows": int(t.size),
            "time_s": float(t[-1]),
        },
        "tolerance": {
            "chord_mm": p.chord_tolerance_m * 1e3,
            "tool_axis_deg": p.angle_tolerance_deg,
            "check_spacing_mm": p.check_spacing_m * 1e3,
            "transit_rule": "every row within the per-axis tolerance (linear axes chord_tolerance_m, rotary axes "
            "angle_tolerance_deg) of its block's linear-in-time interpolation",
        },
        "worst": worst,
        "round_trip": check,
        "controller": limits,
        "timings": timings,
    }
    return text, report


def _round_trip(
    program: NCProgram, profile: NCProfile, machine: Machine, placed: _Placed, rows: PartRows
) -> dict[str, float]:
    """The program read back: block points to the written resolution, times and events to the feed resolution."""
    Q_plan = np.array(placed.Q)
    T_plan = np.array(placed.T)
    if len(program.T) != len(T_plan) + 1:
        raise AfpsimError("afpsim post: the written part program has other block points (internal error)")
    scale = np.abs(profile.scale(machine))
    resolution = 0.5 * 10.0 ** -np.array(profile.decimals(machine), dtype=float)
    joint_err = np.abs(program.Q[1:] - Q_plan) * scale
    d = np.diff(np.concatenate([[0.0], T_plan]))
    bound = np.cumsum([feed_resolution(float(x), profile) if k != "dwell" else 0.5 * 10.0 ** -profile.time_decimals
                       for x, k in zip(d, placed.kind, strict=True)])  # fmt: skip
    time_err = np.abs(program.T[1:] - T_plan)
    ev = [e for e in program.events if e.kind in ("tow_add", "tow_cut")]
    if len(ev) != rows.ev_t.size:
        raise AfpsimError("afpsim post: the written part program has other tow events (internal error)")
    order = np.lexsort((rows.ev_tow, ~rows.ev_add, rows.ev_t))
    ev_err = 0.0
    for e, k in zip(sorted(ev, key=lambda e: (e.t, e.kind != "tow_add", e.tow)), order, strict=True):
        if e.tow != rows.ev_tow[k] + 1 or (e.kind == "tow_add") != bool(rows.ev_add[k]):
            raise AfpsimError("afpsim post: the written tow events differ from events.csv (internal error)")
        ev_err = max(ev_err, abs(e.t - float(rows.ev_t[k])))
    ok = np.all(joint_err <= resolution * (1 + 1e-9) + 1e-9) and np.all(time_err <= bound + 1e-9)
    if not ok or ev_err > float(bound[-1]) + 1e-9:
        raise AfpsimError("afpsim post: the written part program does not read back as placed (internal error)")
    return {
        "max_axis_error_program_units": float(joint_err.max()),
        "max_block_time_error_s": float(time_err.max()),
        "block_time_error_bound_s": float(bound[-1]),
        "max_event_time_error_s": ev_err,
    }


def write_part_post(cfg: Config, part_dir: str | Path, out_dir: str | Path) -> dict[str, Any]:
    """``afpsim post --part DIR --out DIR2``: write ``part.nc`` and ``post.json``."""
    from afpsim.app.part_plan import part_machine, with_part_machine
    from afpsim.layup import build_plies

    cfg = with_part_machine(cfg)
    machine = part_machine(cfg)
    profile = load_nc_profile(cfg.post.profile or None)
    rows = read_part_dir(part_dir)
    t0 = time.perf_counter()
    plies = build_plies(cfg)
    ply_s = time.perf_counter() - t0
    if rows.ply.max() >= len(plies):
        raise ConfigError(f"--part {part_dir}: ply {rows.ply.max()} is not in part.plies_deg of this configuration")
    text, report = post_part(cfg, machine, rows, profile, plies)
    report = {**report, "source": str(part_dir), "config": dataclasses.asdict(cfg)}
    report["timings"]["ply_book_s"] = ply_s
    with OutputDir(out_dir) as out:
        write_text(out.path(PART_NC_FILE), text)
        write_json(out.path(POST_REPORT_FILE), report)
    return report


__all__ = ["JOINT_NAMES", "inverse_time", "post_part", "read_part_dir", "write_part_post"]
