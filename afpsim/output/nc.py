"""``afpsim post``: a planned course as an NC program in the profile's dialect.

A program is a list of items (moves, machine functions, comments) written
through :class:`~afpsim.nc_profile.NCProfile`: axis addresses and signs, mm
and deg to the profile's decimals, inverse-time feeds (G93, F = 1 / block
time in minutes), block numbers. One course is

``start blocks, G0 to the approach point, G93, approach (G1 along the tool
axis), compaction on, dwell (settle), tow add per tow, the lay-up blocks,
tow cut per tow, compaction off, retract, end blocks``.

The lay-up blocks are placed adaptively (:mod:`afpsim.output.nc_blocks`): as few
plan waypoints as keep the controller's motion between them within the chord
tolerance of the course. A part program is the same items repeated per
course with transit sections between them and tow events at their own block
points (``Section`` carries the labels the reader reports back).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from afpsim._version import __version__
from afpsim.config import Config
from afpsim.contracts import JOINT_NAMES
from afpsim.errors import ConfigError
from afpsim.machine import Machine
from afpsim.nc_profile import NCProfile

FloatArray = NDArray[np.float64]

EVENT_KINDS = ("tow_add", "tow_cut", "compaction_on", "compaction_off", "dwell")


@dataclass(frozen=True)
class Move:
    """A motion block: all joints linearly to ``q`` [rad or m] ``(7,)`` in ``duration`` [s] (G1), or a rapid (G0)."""

    q: FloatArray
    duration: float = 0.0
    rapid: bool = False
    comment: str = ""


@dataclass(frozen=True)
class Function:
    """A machine function block: one of :data:`EVENT_KINDS`; ``tow`` 1-based, ``seconds`` for a dwell."""

    kind: str
    tow: int = 0
    seconds: float = 0.0
    comment: str = ""


@dataclass(frozen=True)
class Section:
    """A labelled run of items, e.g. ``Section('layup', 'ply 1 course 3', [...])``; the label becomes a comment."""

    phase: str
    label: str
    items: list[Move | Function] = field(default_factory=list)


def format_number(value: float, decimals: int) -> str:
    """A word value with a decimal point always written (``12.`` is 12 mm, not 12 increments)."""
    s = f"{value:.{decimals}f}"
    if float(s) == 0.0:
        s = f"{0.0:.{decimals}f}"
    return s.rstrip("0") if "." in s else s + "."


def round_joints(profile: NCProfile, machine: Machine, q: FloatArray) -> FloatArray:
    """Joint vectors ``(..., 7)`` as the program writes them (rounded to its resolution), back in joint units."""
    scale = profile.scale(machine)
    step = 10.0 ** -np.array(profile.decimals(machine), dtype=float)
    out: FloatArray = np.round(q * scale / step) * step / scale
    return out


class _Text:
    """Accumulates blocks with block numbers; axis words are modal (written when they change)."""

    def __init__(self, profile: NCProfile, machine: Machine) -> None:
        self.profile = profile
        self.scale = profile.scale(machine)
        self.decimals = profile.decimals(machine)
        self.lines: list[str] = []
        self.number = 0
        self.last: list[str | None] = [None] * len(JOINT_NAMES)
        self.motion_blocks = 0

    def comment(self, text: str) -> None:
        self.lines.append(f"({_clean(text)})")

    def block(self, words: str, comment: str = "") -> None:
        prefix = ""
        if self.profile.block_numbers:
            self.number += self.profile.block_number_step
            prefix = f"N{self.number} "
        tail = f" ({_clean(comment)})" if comment else ""
        self.lines.append(f"{prefix}{words}{tail}")

    def move(self, move: Move) -> None:
        axes = []
        for j, (address, scale, dec) in enumerate(zip(self.profile.addresses, self.scale, self.decimals, strict=True)):
            word = format_number(float(move.q[j] * scale), dec)
            if move.rapid or word != self.last[j]:
                axes.append(f"{address}{word}")
            self.last[j] = word
        if move.rapid:
            self.block(" ".join(["G0", *axes]), move.comment)
            return
        if not move.duration > 0.0:
            raise ConfigError(f"a move of {move.duration!r} s cannot be programmed in inverse time; allowed: > 0 s")
        feed = format_number(60.0 / move.duration, self.profile.feed_decimals)
        self.block(" ".join(["G1", *axes, f"F{feed}"]), move.comment)
        self.motion_blocks += 1

    def function(self, f: Function) -> None:
        c = self.profile.codes
        if f.kind in ("tow_add", "tow_cut"):
            code = c.tow_add if f.kind == "tow_add" else c.tow_cut
            self.block(f"{code} {c.tow_word}{f.tow}", f.comment)
        elif f.kind == "dwell":
            self.block(f"{c.dwell} {c.dwell_word}{format_number(f.seconds, self.profile.time_decimals)}", f.comment)
        else:
            self.block(c.compaction_on if f.kind == "compaction_on" else c.compaction_off, f.comment)


def _clean(text: str) -> str:
    """Comment text without parentheses (they would end the comment) or ';' (a comment to the line's end)."""
    return text.replace("(", "[").replace(")", "]").replace(";", ",").upper()


def format_program(
    profile: NCProfile, machine: Machine, start: Move, sections: list[Section], header: list[str], title: str
) -> tuple[str, int]:
    """The program text and its number of G1 blocks.

    Args:
        start: The first positioning (written as G0, before the feed mode is set).
        sections: Everything after it, in order.
        header: Comment lines after the profile line (run facts: course, tolerance, ...).
        title: The program name comment.
    """
    text = _Text(profile, machine)
    text.lines += ["%", f"O0001 ({_clean(title)})"]
    text.comment(f"AFPSIM {__version__} PROFILE {profile.tag}")
    text.comment(f"MACHINE {machine.name}")
    axes = " ".join(
        f"{a}={'-' if s < 0 else ''}{n}" for a, s, n in zip(profile.addresses, profile.signs, JOINT_NAMES, strict=True)
    )
    text.comment(f"AXES {axes}; MM AND DEG; {profile.feed_mode} INVERSE TIME, F = 1/MIN")
    cap = f"AT MOST {profile.blend_fraction:g} X THE SHORTER BLOCK"
    text.comment(f"BLENDING {profile.blending} AT THE ACCELERATION LIMITS, {cap}")
    for line in header:
        text.comment(line)
    for block in profile.program_start:
        text.block(block)
    text.move(start)
    text.block(profile.feed_mode)
    for section in sections:
        text.comment(f"SECTION {section.phase} {section.label}".strip())
        for item in section.items:
            if isinstance(item, Move):
                text.move(item)
            else:
                text.function(item)
    for block in profile.program_end:
        text.block(block)
    text.lines.append("%")
    return "\n".join(text.lines) + "\n", text.motion_blocks


def course_sections(
    cfg: Config, machine: Machine, T: FloatArray, Q: FloatArray, label: str = "course 1"
) -> tuple[Move, list[Section]]:
    """Approach, lay-up and retract of one course from its block points.

    Args:
        T: Block times on the plan's clock [s], ``(n,)``.
        Q: Block joint vectors, ``(n, 7)``.
        label: The lay-up section's label.

    Returns:
        The G0 start (the approach point) and the three sections. The stand-offs
        are those :func:`afpsim.sim.program.build_program` uses, so the replay's
        approach and retract are the programmed ones.
    """
    from afpsim.planning.transit import reachable_standoff, standoff_direction

    sim = cfg.sim
    if not sim.approach_time_s > 0.0:
        raise ConfigError(
            f"sim.approach_time_s = {sim.approach_time_s!r} cannot be programmed in inverse time; allowed: > 0"
        )
    tows = cfg.process.tow_count
    ends = []
    for q_end in (Q[0], Q[-1]):
        d = reachable_standoff(machine, q_end, sim.approach_m)
        ends.append(q_end + d * standoff_direction(machine, q_end))
    approach = Section(
        "approach",
        label,
        [
            Move(Q[0], sim.approach_time_s, comment="approach"),
            Function("compaction_on", comment="compaction on"),
            Function("dwell", seconds=sim.settle_time_s, comment="settle"),
            *(Function("tow_add", tow=k, comment=f"add tow {k}") for k in range(1, tows + 1)),
        ],
    )
    layup = Section("layup", label, [Move(Q[k], float(T[k] - T[k - 1])) for k in range(1, len(T))])
    retract = Section(
        "retract",
        label,
        [
            *(Function("tow_cut", tow=k, comment=f"cut tow {k}") for k in range(1, tows + 1)),
            Function("compaction_off", comment="compaction off"),
            Move(ends[1], sim.approach_time_s, comment="retract"),
        ],
    )
    return Move(ends[0], rapid=True, comment="approach point"), [approach, layup, retract]


def inverse_time(duration: float, profile: NCProfile) -> float:
    """The block time [s] that the written feed word of a ``duration`` [s] block gives back."""
    return 60.0 / float(format_number(60.0 / duration, profile.feed_decimals))


def feed_resolution(duration: float, profile: NCProfile) -> float:
    """Largest time error [s] of a ``duration`` block from rounding its F word."""
    f = 60.0 / duration
    return 60.0 * 0.5 * 10.0 ** (-profile.feed_decimals) / (f * f) if math.isfinite(f) else 0.0
