"""Read an NC program back in the profile's dialect: words, modal state, block points, events.

The dialect (what :mod:`afpsim.output.nc` writes, and nothing else):

- ``%`` lines, an ``O`` program number, comments in parentheses;
- ``N`` block numbers; G0 (only before the first G1), G1, G4 (dwell, seconds
  in the profile's dwell word), G21 (mm; set before any motion), G90, G64,
  G93 (inverse time: an F on every G1 block, ``60 / F`` s per block), G94;
- the seven axis addresses of the profile, absolute, in mm and deg, modal
  (a missing address keeps its value), each inside its joint's range;
- the profile's tow add / cut codes with the tow number, compaction on / off,
  and M30 / M2 to end;
- a header comment ``AFPSIM <version> PROFILE <name> <version>`` naming this
  profile, and ``SECTION <phase> <label>`` comments that label the blocks.

Each word at most once in a block, except G and M (``G21 G90 G64``); every
number finite. Anything else is a :class:`NCProgramError` (exit 2) naming the
file, the line and the word. The file is read by the rules of
:mod:`afpsim.reading` (at most :data:`afpsim.reading.MAX_PROGRAM_BYTES`, UTF-8,
no NUL byte). The program's name comment (``O0001 (AFPSIM COURSE)``) says
what wrote it: a reader that expects a course program refuses a part program
on that line, pointing to the command that replays it. The result is the program's block points on its own clock
(t = 0 at the end of the first positioning): the joint vector at the end of
every G1 block and dwell, the block's line, its section, and the machine
functions with their times.
"""

from __future__ import annotations

import io
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from afpsim.contracts import JOINT_NAMES
from afpsim.errors import ConfigError
from afpsim.machine import Machine
from afpsim.nc_profile import NCProfile
from afpsim.output.controller import BlendedMotion
from afpsim.reading import MAX_PROGRAM_BYTES, read_text

FloatArray = NDArray[np.float64]

G_CODES = (0, 1, 4, 21, 64, 90, 93, 94)
END_CODES = ("M30", "M2")
_WORD = re.compile(r"\s*([A-Z])\s*([+-]?(?:\d+\.?\d*|\.\d+))")
_PROFILE = re.compile(r"\bPROFILE\s+(\S+)\s+(\S+)")
REPEATABLE = ("G", "M")
"""Words a block may hold more than once; every other letter (N, F, an axis, a parameter) once."""
KINDS = {"course": ("AFPSIM COURSE", "afpsim run --program"), "part": ("AFPSIM PART", "afpsim part --program")}
"""What wrote a program (its ``O`` line's comment) and the command that replays it."""


class NCProgramError(ConfigError):
    """A program that the profile's dialect does not allow; names the file, the line and the problem."""

    def __init__(self, source: str, line: int, problem: str) -> None:
        self.source, self.line, self.problem = source, line, problem
        super().__init__(f"program {source}: line {line}: {problem}")


@dataclass(frozen=True)
class ProgramEvent:
    """A machine function: ``kind`` one of ``tow_add, tow_cut, compaction_on, compaction_off, dwell``."""

    t: float
    line: int
    kind: str
    tow: int
    section: str


@dataclass(frozen=True)
class NCProgram:
    """A program read back.

    Attributes:
        source: The file.
        profile: ``name version`` of the profile it was written with.
        T: Times of the block points [s], ``(n,)``; 0 is the end of the first positioning.
        Q: Joint vectors there [rad or m], ``(n, 7)``; row 0 is the G0 target.
        lines: Line of the block that ends at each point (row 0: the G0's line), ``(n,)``.
        phase: Section phase of the block that ends at each point.
        label: Section label of that block.
        events: The machine functions in program order.
        motion_blocks: Number of G1 blocks.
    """

    source: str
    profile: str
    T: FloatArray
    Q: FloatArray
    lines: NDArray[np.int64]
    phase: tuple[str, ...]
    label: tuple[str, ...]
    events: tuple[ProgramEvent, ...]
    motion_blocks: int

    def points(self, phase: str) -> NDArray[np.int64]:
        """Indices of the block points ending blocks of one phase, ``(m,)``."""
        return np.flatnonzero(np.array(self.phase) == phase)

    def motion(self, machine: Machine, blend_fraction: float, first: int = 0, last: int | None = None) -> BlendedMotion:
        """The controller's motion through block points ``first..last`` (from rest to rest)."""
        stop = len(self.T) if last is None else last + 1
        return BlendedMotion(self.T[first:stop], self.Q[first:stop], machine.acceleration_limits, blend_fraction)


def _words(where: str, n: int, text: str) -> list[tuple[str, float, str]]:
    pos, out = 0, []
    seen: dict[str, str] = {}
    while pos < len(text):
        if text[pos:].strip() == "":
            break
        m = _WORD.match(text, pos)
        if m is None:
            bad = text[pos:].strip().split()[0]
            raise NCProgramError(where, n, f"unknown word {bad!r}; allowed: a letter and a number, e.g. 'X12.5'")
        letter, word = m.group(1), m.group(1) + m.group(2)
        value = float(m.group(2))
        if not math.isfinite(value) or abs(value) >= 1e15:
            raise NCProgramError(where, n, f"word {word[:24]!r} has too many digits; allowed: |value| < 1e15")
        if letter in seen and letter not in REPEATABLE:
            raise NCProgramError(
                where, n, f"address {letter} twice in one block ({seen[letter]!r}, {word!r}); allowed: once per block"
            )
        seen[letter] = word
        out.append((letter, value, word))
        pos = m.end()
    return out


class _Reader:
    def __init__(self, profile: NCProfile, machine: Machine, source: str, max_tows: int) -> None:
        self.profile, self.machine, self.source, self.max_tows = profile, machine, source, max_tows
        self.scale = profile.scale(machine)
        self.half_step = 0.5 * 10.0 ** -np.array(profile.decimals(machine), dtype=float)
        self.address = {a: j for j, a in enumerate(profile.addresses)}
        c = profile.codes
        self.m_codes = {c.tow_add: "tow_add", c.tow_cut: "tow_cut", c.compaction_on: "compaction_on"}
        self.m_codes[c.compaction_off] = "compaction_off"
        self.value = np.full(len(JOINT_NAMES), np.nan)
        self.motion, self.feed_mode, self.metric, self.started, self.ended = 0, 94, False, False, False
        self.t = 0.0
        self.T: list[float] = []
        self.Q: list[FloatArray] = []
        self.lines: list[int] = []
        self.phase: list[str] = []
        self.label: list[str] = []
        self.events: list[ProgramEvent] = []
        self.section = ("", "")
        self.tag = ""
        self.motion_blocks = 0

    def fail(self, n: int, problem: str) -> NCProgramError:
        return NCProgramError(self.source, n, problem)

    def point(self, n: int) -> None:
        self.T.append(self.t)
        self.Q.append(self.value / self.scale)
        self.lines.append(n)
        self.phase.append(self.section[0])
        self.label.append(self.section[1])

    def comment(self, text: str) -> None:
        m = _PROFILE.search(text)
        if m and not self.tag:
            self.tag = f"{m.group(1)} {m.group(2)}".lower()
        if text.startswith("SECTION"):
            parts = text.split(maxsplit=2)[1:]
            self.section = (parts[0].lower() if parts else "", parts[1].lower() if len(parts) > 1 else "")

    def block(self, n: int, words: list[tuple[str, float, str]]) -> None:
        if self.ended:
            raise self.fail(n, "a block after the program end; allowed: nothing after M30 / M2")
        g = [int(v) for k, v, _ in words if k == "G"]
        m_words = [f"M{int(v)}" for k, v, _ in words if k == "M"]
        for k, v, text in words:
            if k == "G" and (v != int(v) or int(v) not in G_CODES):
                raise self.fail(n, f"unknown word {text!r}; allowed G codes: {', '.join(f'G{c}' for c in G_CODES)}")
            if k == "M" and f"M{int(v)}" not in (*self.m_codes, *END_CODES):
                raise self.fail(n, f"unknown word {text!r}; allowed M codes: {', '.join([*self.m_codes, *END_CODES])}")
        c = self.profile.codes
        param_ok = (c.dwell_word if 4 in g else None, c.tow_word if {c.tow_add, c.tow_cut} & set(m_words) else None)
        for k, _, text in words:
            if k not in ("G", "M", "N", "F", *self.address) and k not in param_ok:
                raise self.fail(n, f"unknown word {text!r}; allowed: N G M F {' '.join(self.address)}")
        for code in g:
            if code == 21:
                self.metric = True
            elif code in (93, 94):
                self.feed_mode = code
            elif code in (0, 1):
                self.motion = code
        axes = [(k, v, text) for k, v, text in words if k in self.address]
        feed = [v for k, v, _ in words if k == "F"]
        if axes or (feed and self.motion == 1 and 4 not in g):
            self.move(n, axes, feed)
        if 4 in g:
            self.dwell(n, words)
        for m_code in m_words:
            self.function(n, m_code, words)

    def move(self, n: int, axes: list[tuple[str, float, str]], feed: list[float]) -> None:
        if not self.metric:
            raise self.fail(n, "motion before G21; allowed: units set to mm (G21) first")
        for k, v, text in axes:
            j = self.address[k]
            lo, hi = (self.machine.lower[j] * self.scale[j], self.machine.upper[j] * self.scale[j])
            lo, hi = min(lo, hi) - self.half_step[j], max(lo, hi) + self.half_step[j]
            if not lo <= v <= hi:
                rng = f"{min(lo, hi) + self.half_step[j]:g} <= value <= {max(lo, hi) - self.half_step[j]:g}"
                raise self.fail(n, f"axis {text!r} ({JOINT_NAMES[j]}) is beyond its range; allowed: {rng}")
            self.value[j] = v
        if self.motion == 0:
            if self.started:
                raise self.fail(n, "G0 after the first G1; allowed: transits as timed G1 blocks")
            if np.isnan(self.value).any():
                missing = [a for a, v in zip(self.profile.addresses, self.value, strict=True) if math.isnan(v)]
                raise self.fail(n, f"the first positioning lacks {' '.join(missing)}; allowed: every axis")
            self.T, self.Q, self.lines, self.phase, self.label = [], [], [], [], []
            self.point(n)
            return
        if not self.T:
            raise self.fail(n, "G1 before the first positioning; allowed: a G0 with every axis first")
        if self.feed_mode != 93:
            raise self.fail(n, "G1 in feed-per-minute mode (G94); allowed: inverse time (G93) with F on the block")
        if not feed:
            raise self.fail(n, "G1 block without a feed (F); allowed: an F word on every G1 block in G93")
        if not feed[0] > 0.0:
            raise self.fail(n, f"feed F{feed[0]:g}; allowed: F > 0 (1 / block time in minutes)")
        self.started = True
        self.t += 60.0 / feed[0]
        self.motion_blocks += 1
        self.point(n)

    def dwell(self, n: int, words: list[tuple[str, float, str]]) -> None:
        word = self.profile.codes.dwell_word
        p = [v for k, v, _ in words if k == word]
        if not p or not p[0] >= 0.0:
            raise self.fail(n, f"dwell without a time; allowed: {self.profile.codes.dwell} {word}<seconds >= 0>")
        if not self.T:
            raise self.fail(n, "dwell before the first positioning; allowed: a G0 with every axis first")
        self.events.append(ProgramEvent(self.t, n, "dwell", 0, self.section[0]))
        if p[0] > 0.0:
            self.t += p[0]
            self.point(n)

    def function(self, n: int, code: str, words: list[tuple[str, float, str]]) -> None:
        if code in END_CODES:
            self.ended = True
            return
        kind = self.m_codes[code]
        tow = 0
        if kind in ("tow_add", "tow_cut"):
            word = self.profile.codes.tow_word
            p = [v for k, v, _ in words if k == word]
            if not p or p[0] != int(p[0]) or not 1 <= p[0] <= self.max_tows:
                raise self.fail(n, f"{code} needs the tow number; allowed: {word}1 .. {word}{self.max_tows}")
            tow = int(p[0])
        self.events.append(ProgramEvent(self.t, n, kind, tow, self.section[0]))


def _check_kind(source: str, n: int, title: str, expect: str | None) -> None:
    """Refuse a program whose name comment says another command wrote it than the one ``expect`` replays."""
    if expect is None:
        return
    for kind, (tag, command) in KINDS.items():
        if kind != expect and title.startswith(tag):
            raise NCProgramError(
                source, n, f"a {kind} program ({title!r}); replay it with {command}, not {KINDS[expect][1]}"
            )


def parse_program(
    text: str,
    profile: NCProfile,
    machine: Machine,
    source: str = "-",
    max_tows: int = 64,
    expect: str | None = None,
) -> NCProgram:
    """Parse program text in the profile's dialect.

    Args:
        expect: ``course`` or ``part``: refuse, on its ``O`` line, a program
            the other command wrote (None: either).

    Raises:
        NCProgramError: the first line the dialect does not allow (unknown word,
            a word twice in a block, axis beyond its joint's range, G1 without
            feed, other profile, another kind of program, ...).
    """
    r = _Reader(profile, machine, source, max_tows)
    n = 0
    for n, raw in enumerate(io.StringIO(text), start=1):  # one line at a time: no list of millions of lines
        line = raw.strip().upper()
        if not line or line == "%":
            continue
        body = ""
        rest = line
        titles: list[str] = []
        while rest:
            open_ = rest.find("(")
            if open_ < 0:
                body += rest
                break
            close = rest.find(")", open_)
            if close < 0:
                raise r.fail(n, "comment without ')'; allowed: comments in parentheses on one line")
            body += rest[:open_] + " "
            titles.append(rest[open_ + 1 : close].strip())
            r.comment(titles[-1])
            rest = rest[close + 1 :]
        words = _words(source, n, body)
        if words and words[0][0] == "O":
            if len(words) > 1:
                raise r.fail(n, f"unknown word {words[1][2]!r} after the program number; allowed: O alone")
            _check_kind(source, n, titles[0] if titles else "", expect)
            continue
        if words:
            r.block(n, words)
    if r.tag != profile.tag.lower():
        found = r.tag or "no 'PROFILE <name> <version>' header comment"
        raise NCProgramError(source, 1, f"written with {found}; allowed: profile {profile.tag}")
    if not r.ended:
        raise NCProgramError(source, n, "the program does not end; allowed: M30 or M2 as the last block")
    if len(r.T) < 2:
        raise NCProgramError(source, n, "no G1 block; allowed: a positioning and at least one timed move")
    return NCProgram(
        source=source,
        profile=r.tag,
        T=np.array(r.T),
        Q=np.array(r.Q),
        lines=np.array(r.lines, dtype=np.int64),
        phase=tuple(r.phase),
        label=tuple(r.label),
        events=tuple(r.events),
        motion_blocks=r.motion_blocks,
    )


def read_program(
    path: str | Path, profile: NCProfile, machine: Machine, max_tows: int = 64, expect: str | None = None
) -> NCProgram:
    """Read and parse a program file (see :func:`parse_program`) by the rules of :mod:`afpsim.reading`."""
    p = Path(path)
    text = read_text(p, "program", MAX_PROGRAM_BYTES)
    return parse_program(text, profile, machine, str(p), max_tows, expect)
