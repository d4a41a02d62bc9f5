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

Where two sections meet, the controller blends the last block of one into the
first of the next; where that blend would exceed a limit the longer block is
capped and its section placed again (:func:`post_part`). Tow events laid within
the chord tolerance of each other share one block point
(:func:`afpsim.output.nc_blocks.merge_events`). The written program is read back
with the dialect's reader and checked before it is published: every block point equals the one placed to the written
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
from afpsim.output.nc_blocks import (
    BlockPlacementError,
    Tolerance,
    motion_deviation,
    place_blocks,
    resolution_floor,
    shrink_until_clear,
    written_motion,
)
from afpsim.output.nc_read import NCProgram, parse_program
from afpsim.reading import Column, read_table

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

PHASE_NAMES = ("layup", "retract", "transit", "approach", "settle")

#: Rounds of capping the end blocks where two sections meet (each round only shortens).
BOUNDARY_ROUNDS = 12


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
        if lo == n - 1 and len(out) > 1 and 2 * (lo - i) < i - out[-2]:
            # a short last block beside a long one: two halves instead (the blend between them fits)
            mid = (out[-2] + lo) // 2
            if _within(t, q, out[-2], mid, tol) and _within(t, q, mid, lo, tol):
                out[-1] = mid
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
    end_caps: tuple[float, float] = (math.inf, math.inf),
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
    where a row leaves ``tol`` the durations there shrink by 15 %, where a
    blend exceeds a limit the longer of its blocks does, never below the
    written resolution's floor. A block point between rows is the rows'
    cubic spline in time (a linear interpolation between 1 kHz rows
    would be off by up to ``a h^2 / 8``, 1e-6 rad at 10 rad/s^2, which a blend
    of a few milliseconds reads as a few per cent of the acceleration limit).

    ``end_caps``: the longest first and last block [s] (where the section
    meets its neighbours).

    Returns:
        Block times [s] (on the rows' clock) and joints ``(n, 7)``.
    """
    idx = place_joint_blocks(t, q, tol)
    if len(idx) == 2 and not np.isfinite(end_caps).any():
        return t[idx], q[idx]
    mids = 0.5 * (t[idx[:-1]] + t[idx[1:]])
    rows = _RowTrajectory(t, q)

    def failures(times: FloatArray) -> tuple[FloatArray, BlendedMotion, float]:
        motion = written_motion(profile, machine, times, rows.sample(times)[0])
        line = np.column_stack([np.interp(t, motion.T + times[0], motion.Q[:, j]) for j in range(q.shape[1])])
        share = np.abs(line - q) / tol
        return t[(share > 1.0).any(axis=1)], motion, float(share.max())

    floor = resolution_floor(profile, machine, t, q)
    times = shrink_until_clear(
        t, mids, np.diff(t[idx]), machine, slope, max_rounds, failures, floor=floor, end_caps=end_caps
    )
    return times, rows.sample(times)[0]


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


@dataclass(frozen=True)
class _Run:
    """One run of the part program and where it is placed: rows ``lo..hi`` (shared ends included)."""

    phase: str
    label: str
    a: int  # the run's own rows a..b-1
    b: int
    lo: int
    hi: int
    events: IntArray  # rows of events.csv laid in this run (lay-up only)


def _part_runs(rows: PartRows) -> list[_Run]:
    """The runs with their row spans: a settle is a dwell up to the next run's first row, where that run starts."""
    run_list = runs(rows.phase)
    used = np.zeros(rows.ev_t.size, dtype=bool)
    out = []
    t = rows.t
    for r, (phase, a, b) in enumerate(run_list):
        nxt = run_list[r + 1][0] if r + 1 < len(run_list) else ""
        prev = run_list[r - 1][0] if r else ""
        lo = a if prev == "settle" or phase == "settle" else max(a - 1, 0)
        hi = (b if b < len(t) else b - 1) if phase == "settle" or nxt == "settle" else b - 1
        mine = np.zeros(0, dtype=np.int64)
        if phase == "layup":
            ply, course = int(rows.ply[a]), int(rows.course[a])
            mine = np.flatnonzero(
                (rows.ev_ply == ply) & (rows.ev_course == course)
                & (rows.ev_t >= t[lo] - 1e-9) & (rows.ev_t <= t[hi] + 1e-9) & ~used
            )  # fmt: skip
            used[mine] = True
        out.append(_Run(phase, f"ply {rows.ply[a]} course {rows.course[a]}", a, b, lo, hi, mine))
    if not used.all():
        k = int(np.flatnonzero(~used)[0])
        raise ConfigError(f"--part: the tow event at t = {rows.ev_t[k]:g} s is on no lay-up; allowed: afpsim part's")
    return out


def post_part(cfg: Config, machine: Machine, rows: PartRows, profile: NCProfile, plies: Any) -> tuple[str, dict]:
    """The part program text and the ``post.json`` facts (see the module docstring).

    Every run is placed on its own, from rest to rest; where two runs meet,
    the controller blends the last block of one into the first of the next,
    capped by the shorter of the two. Where that blend would exceed a limit
    the longer block is capped to the shorter and its run placed again
    (:data:`BOUNDARY_ROUNDS` rounds at most), so the whole program, not only
    each run, is inside the limits.
    """
    from afpsim.mandrel import SDuct
    from afpsim.planning.part_program import desired_poses

    p = cfg.post
    tol = Tolerance(p.chord_tolerance_m, math.radians(p.angle_tolerance_deg), p.check_spacing_m)
    jtol = joint_tolerance(cfg, machine)
    duct = SDuct.from_config(cfg.mandrel)
    t, q = rows.t, rows.q
    the_runs = _part_runs(rows)
    timings = {"layup_place_s": 0.0, "joint_place_s": 0.0}
    refs: dict[int, CourseReference] = {}
    for k, run in enumerate(the_runs):
        if run.phase == "layup":
            a, b = run.a, run.b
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
            refs[k] = CourseReference(course, spacing=min(1.0e-4, 0.5 * p.check_spacing_m))
    cache: dict[tuple[int, float, float], tuple[FloatArray, FloatArray]] = {}

    def place(k: int, caps: tuple[float, float]) -> tuple[FloatArray, FloatArray]:
        """Block times (rows' clock) and joints of run k with its end blocks at most ``caps`` [s]."""
        key = (k, *caps)
        if key in cache:
            return cache[key]
        run = the_runs[k]
        lo, hi = run.lo, run.hi
        t0 = time.perf_counter()
        if run.phase == "settle":
            if np.abs(q[run.a : run.b] - q[run.a]).max(initial=0.0) > 0.0:
                raise ConfigError(f"--part: the settle rows {run.a}..{run.b - 1} move; allowed: afpsim part's")
            out = (t[[lo, hi]], q[[run.b - 1, run.b - 1]])
        elif run.phase == "layup":
            tt, qq = t[lo : hi + 1] - t[lo], q[lo : hi + 1]
            traj = _RowTrajectory(tt, qq)
            try:
                T = place_blocks(refs[k], machine, profile, traj, tt, qq, tol, forced=rows.ev_t[run.events] - t[lo],
                                 end_caps=caps)[0]  # fmt: skip
            except BlockPlacementError as exc:
                raise placement_error(exc, run.label, p) from None
            out = (T + t[lo], traj.sample(T)[0])
            timings["layup_place_s"] += time.perf_counter() - t0
        else:
            try:
                out = place_joint_times(profile, machine, t[lo : hi + 1], q[lo : hi + 1], jtol, end_caps=caps)
            except BlockPlacementError as exc:
                raise placement_error(exc, f"{run.phase} {run.label}", p) from None
            timings["joint_place_s"] += time.perf_counter() - t0
        cache[key] = out
        return out

    caps = [[math.inf, math.inf] for _ in the_runs]
    for _ in range(BOUNDARY_ROUNDS):
        placed_runs = [place(k, (caps[k][0], caps[k][1])) for k in range(len(the_runs))]
        failed = False
        for k in range(len(the_runs) - 1):
            (Ta, Qa), (Tb, Qb) = placed_runs[k], placed_runs[k + 1]
            three = written_motion(profile, machine, np.array([Ta[-2], Ta[-1], Ta[-1] + Tb[1] - Tb[0]]),
                                   np.vstack([Qa[-2], Qa[-1], Qb[1]]))  # fmt: skip
            if np.all(np.abs(three.blend_acceleration[1]) <= machine.acceleration_limits * (1.0 + 1e-9)):
                continue
            failed = True
            da, db = float(Ta[-1] - Ta[-2]), float(Tb[1] - Tb[0])
            if da >= db:
                caps[k][1] = min(caps[k][1], db if da > 1.02 * db else 0.85 * da)
            else:
                caps[k + 1][0] = min(caps[k + 1][0], da if db > 1.02 * da else 0.85 * db)
        if not failed:
            break
    else:
        raise InfeasiblePathError(
            f"afpsim post: no block placement where two sections meet within the acceleration limits after "
            f"{BOUNDARY_ROUNDS} rounds; allowed: a part program whose sections start and end at rest"
        )

    placed = _Placed()
    # the program clock runs on the written feeds; block times are placed on the rows' clock
    sections: list[Section] = []
    worst = {"layup_chord_mm": 0.0, "layup_tool_axis_deg": 0.0, "joint_deviation_share_of_tolerance": 0.0,
             "event_shift_mm": 0.0}  # fmt: skip
    counts = dict.fromkeys(PHASE_NAMES, 0)
    window = 0.0  # how far a tow event may sit from its block point (merged events)
    for k, (run, (T, Q)) in enumerate(zip(the_runs, placed_runs, strict=True)):
        phase, label, lo, hi = run.phase, run.label, run.lo, run.hi
        if phase == "settle":
            items: list[Move | Function] = [
                Function("compaction_on", comment="compaction on"),
                Function("dwell", seconds=float(T[1] - T[0]), comment="settle"),
            ]
            placed.T.append(float(T[1]))
            placed.Q.append(Q[1])
            placed.kind.append("dwell")
            sections.append(Section(phase, label, items))
            continue
        items = []
        motion = written_motion(profile, machine, T, Q)
        if phase == "layup":
            tt, qq = t[lo : hi + 1], q[lo : hi + 1]
            _, dist, angle = motion_deviation(refs[k], machine, motion, 0.5 * p.check_spacing_m)
            worst["layup_chord_mm"] = max(worst["layup_chord_mm"], float(dist.max() * 1e3))
            worst["layup_tool_axis_deg"] = max(worst["layup_tool_axis_deg"], float(np.degrees(angle.max())))
            mine = run.events
            at = np.abs(rows.ev_t[mine][:, None] - T[None, :])
            nearest = np.argmin(at, axis=1) if T.size else np.zeros(0, dtype=np.int64)
            if mine.size:
                # merged or snapped events (nc_blocks.place_blocks): how far each moved, in time and along the course
                floor = resolution_floor(profile, machine, tt - tt[0], qq)
                shift = at[np.arange(mine.size), nearest]
                p_tcp = T_mandrel_tcp(machine, qq)[:, :3, 3]
                travel = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p_tcp, axis=0), axis=1))])
                moved = np.abs(np.interp(rows.ev_t[mine], tt, travel) - np.interp(T[nearest], tt, travel))
                if np.any((shift > floor + 1e-9) & (moved > tol.distance + 1e-9)):
                    raise AfpsimError("afpsim post: a tow event is not at a block point (internal error)")
                window = max(window, float(shift.max()))
                worst["event_shift_mm"] = max(worst["event_shift_mm"], float(moved.max() * 1e3))
            items += _event_functions(rows, mine[nearest == 0])
        else:
            line = np.column_stack([np.interp(t[lo : hi + 1], motion.T + T[0], motion.Q[:, j]) for j in range(7)])
            dev = float((np.abs(line - q[lo : hi + 1]) / jtol).max())
            worst["joint_deviation_share_of_tolerance"] = max(worst["joint_deviation_share_of_tolerance"], dev)
        for i in range(1, len(T)):
            items.append(Move(Q[i], float(T[i] - T[i - 1])))
            placed.T.append(float(T[i]))
            placed.Q.append(Q[i])
            placed.kind.append(phase)
            if phase == "layup":
                items += _event_functions(rows, run.events[nearest == i])
        if phase == "layup":
            items.append(Function("compaction_off", comment="compaction off"))
        counts[phase] += len(T) - 1
        sections.append(Section(phase, label, items))
    run_list = runs(rows.phase)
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
    check = _round_trip(program, profile, machine, placed, rows, window)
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
    program: NCProgram, profile: NCProfile, machine: Machine, placed: _Placed, rows: PartRows, window: float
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
    # per tow and kind, in time order (events merged into one block point share a time there)
    ev_err = 0.0
    for tow in np.unique(rows.ev_tow):
        for add in (True, False):
            want = np.sort(rows.ev_t[(rows.ev_tow == tow) & (rows.ev_add == add)])
            kind = "tow_add" if add else "tow_cut"
            got = np.sort([e.t for e in ev if e.tow == tow + 1 and e.kind == kind])
            if got.size != want.size:
                raise AfpsimError("afpsim post: the written tow events differ from events.csv (internal error)")
            ev_err = max(ev_err, float(np.abs(got - want).max(initial=0.0)))
    ok = np.all(joint_err <= resolution * (1 + 1e-9) + 1e-9) and np.all(time_err <= bound + 1e-9)
    if not ok or ev_err > float(bound[-1]) + window + 1e-9:
        raise AfpsimError("afpsim post: the written part program does not read back as placed (internal error)")
    return {
        "max_axis_error_program_units": float(joint_err.max()),
        "max_block_time_error_s": float(time_err.max()),
        "block_time_error_bound_s": float(bound[-1]),
        "max_event_time_error_s": ev_err,
    }


def placement_error(exc: BlockPlacementError, where: str, post: Any) -> AfpsimError:
    """The one-line error of a section that no block placement passes.

    Where every failing block is already at the written resolution's floor
    and the motion still strays, the tolerance is below what the program can
    write: a :class:`ConfigError` (exit 2) naming the key and the deviation
    that the shortest blocks reach, the smallest tolerance that works there.
    Otherwise the plan itself is beyond the controller: an
    :class:`InfeasiblePathError` (exit 3).
    """
    if exc.at_floor and exc.share > 1.0:
        need = _round_up(exc.share * post.chord_tolerance_m)
        need_deg = _round_up(exc.share * post.angle_tolerance_deg)
        return ConfigError(
            f"post.chord_tolerance_m = {post.chord_tolerance_m:g} / post.angle_tolerance_deg = "
            f"{post.angle_tolerance_deg:g}: {where}: below what the written resolution allows (the shortest blocks it "
            f"allows stray {exc.share:.3g} x the tolerance); allowed: post.chord_tolerance_m >= {need:g} and "
            f"post.angle_tolerance_deg >= {need_deg:g}"
        )
    return InfeasiblePathError(
        f"afpsim post: {where}: no block placement within post.chord_tolerance_m = {post.chord_tolerance_m:g} and "
        f"the acceleration limits (worst {exc.share:.3f} x the tolerance, {exc.acceleration:.3f} x a joint's limit); "
        "allowed: a plan inside the limits"
    )


def _round_up(x: float) -> float:
    """``x`` rounded up to two significant digits."""
    e = math.floor(math.log10(x)) - 1 if x > 0 else 0
    return math.ceil(x / 10.0**e) * 10.0**e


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
