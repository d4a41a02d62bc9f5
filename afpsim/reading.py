"""Every input file, read by one set of rules: bounded, strict, one line when refused.

Every reader of a user's file (``--config``, machine files, NC profiles, plan
files, NC programs, the part folder's tables, and any reader added later) goes
through this module, so the same input is refused the same way everywhere:

1. **Bounded**: the path must name a regular file no larger than the reader's
   limit, checked before a byte is read (:func:`afpsim.files.read_text_file`):
   a folder, FIFO, device, socket or a symlink to one is refused, and so is a
   path with a NUL character in it. The file is registered as an input, so no
   publish removes or replaces it.
2. **Text**: UTF-8, with no NUL byte (the message names the line).
3. **Numbers**: TOML integers must lie in TOML's 64-bit range
   (:data:`MAX_TOML_INT`; the message names the key); table cells are parsed
   by their column (:class:`Column`): a float column takes a decimal number
   (finite unless the column allows otherwise), an integer column an integer
   inside its range, a choice column one of its words.
4. **Rows**: a table has exactly its header, one row per line, each row
   exactly the header's columns; afpsim's own tables (``final_newline``) end
   with a line end, so a file cut mid-row is refused even where the cut falls
   between two cells.

A refusal is an :class:`afpsim.errors.InputFileError` (a
:class:`~afpsim.errors.ConfigError`, exit 2) naming the reader (``what``),
the file, the line and, in a table, the column and its name.

To add a reader: call :func:`read_text` (a format of its own) or
:func:`read_toml` / :func:`read_table` with a size limit that fits the
largest honest file, and raise :class:`~afpsim.errors.InputFileError` for
anything its own format forbids.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from afpsim._toml import tomllib
from afpsim.errors import InputFileError, InputPathError
from afpsim.files import read_text_file

if TYPE_CHECKING:
    from numpy.typing import NDArray

MAX_TOML_BYTES = 1_000_000
"""Largest TOML input (configuration, machine file, NC profile) [bytes]; an honest one is a few kB."""

MAX_TABLE_BYTES = 256_000_000
"""Largest CSV table (plan file, part program) [bytes]: about 2 million rows, over half an hour at 1 kHz."""

MAX_PROGRAM_BYTES = 256_000_000
"""Largest NC program [bytes]: about 4 million blocks."""

MAX_TOML_INT = 2**63 - 1
"""Largest TOML integer in magnitude (TOML's 64-bit integers); a larger one is refused naming its key."""


def read_text(path: str | Path, what: str, max_bytes: int) -> str:
    """A UTF-8 text input with no NUL byte (rules 1 and 2 of the module docstring).

    Args:
        path: The file.
        what: How the message names the input (``--config``, ``machine file``, ``plan file``).
        max_bytes: Largest size accepted [bytes], checked before reading.

    Raises:
        InputPathError: the path cannot be read as a regular file of at most ``max_bytes``, or is not UTF-8.
        InputFileError: the text holds a NUL byte (names the line).
    """
    if "\x00" in str(path):
        raise InputPathError(what, repr(str(path)), "a NUL character in the path")
    text = read_text_file(path, what, max_bytes)
    nul = text.find("\x00")
    if nul >= 0:
        raise InputFileError(what, str(path), "a NUL byte; allowed: text", line=text.count("\n", 0, nul) + 1)
    return text


def read_toml(path: str | Path, what: str, max_bytes: int = MAX_TOML_BYTES) -> dict[str, Any]:
    """A TOML input as a dict, every integer within :data:`MAX_TOML_INT`.

    Raises:
        InputPathError, InputFileError: see :func:`read_text`; not valid TOML
            (names TOML's line and column); an integer beyond 64 bits (names the key).
    """
    text = read_text(path, what, max_bytes)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputFileError(what, str(path), f"not valid TOML ({exc})") from None
    _check_integers(what, str(path), data, "")
    return data


def _check_integers(what: str, path: str, value: Any, key: str) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _check_integers(what, path, v, f"{key}.{k}" if key else str(k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _check_integers(what, path, v, f"{key}[{i}]")
    elif isinstance(value, int) and not isinstance(value, bool) and abs(value) > MAX_TOML_INT:
        digits = len(str(abs(value)))
        raise InputFileError(
            what, path, f"{key} is an integer of {digits} digits; allowed: -{MAX_TOML_INT} .. {MAX_TOML_INT}"
        )


@dataclass(frozen=True)
class Column:
    """One column of a table and how its cells are read.

    Attributes:
        name: The header's name for it.
        kind: ``float`` (a decimal number), ``int`` (an integer in ``lo..hi``) or
            ``choice`` (one of ``choices``).
        finite: A float cell must be finite.
        empty: A float cell may be empty (read as NaN).
        lo, hi: An integer cell's range.
        choices: A choice cell's words.
    """

    name: str
    kind: str = "float"
    finite: bool = True
    empty: bool = False
    lo: int = 0
    hi: int = 2**31 - 1
    choices: tuple[str, ...] = ()


@dataclass(frozen=True)
class Table:
    """A table read back: one array per column, rows in file order.

    Attributes:
        source: The file.
        columns: Column name -> ``(n,)`` array: float64 for ``float``, int64 for
            ``int``, str for ``choice``.
        lines: The 1-based line of each row, ``(n,)``.
    """

    source: str
    columns: dict[str, NDArray[Any]] = field(repr=False)
    lines: NDArray[Any] = field(repr=False)

    def __getitem__(self, name: str) -> NDArray[Any]:
        return self.columns[name]

    def __len__(self) -> int:
        return len(self.lines)


def read_table(
    path: str | Path,
    what: str,
    columns: Sequence[Column],
    *,
    max_bytes: int = MAX_TABLE_BYTES,
    final_newline: bool = False,
) -> Table:
    """A comma-separated table with exactly the header ``columns`` (rules 1-4 of the module docstring).

    Blank lines at the end are allowed; a blank line between rows is not. Cells
    are not quoted (afpsim writes none that need it).

    Args:
        path: The file.
        what: How the message names the input.
        columns: The header, in order, with how each column is read.
        max_bytes: Largest size accepted [bytes].
        final_newline: The last row must end with a line end (a file afpsim
            wrote; a missing one means the file was cut).

    Raises:
        InputPathError, InputFileError: naming the file, the line and, for a
            cell, the column (1-based) and its name.
    """
    import numpy as np  # here, not at the top: the configuration reader imports this module before numpy

    source = str(path)
    text = read_text(path, what, max_bytes)
    header = ",".join(c.name for c in columns)

    def refuse(problem: str, line: int, column: int = 0) -> InputFileError:
        name = columns[column - 1].name if 0 < column <= len(columns) else ""
        return InputFileError(what, source, problem, line=line, column=column, column_name=name)

    # lines are taken one at a time and counted before they are split, so a file of
    # nothing but line ends or commas never becomes a list of millions of strings
    body = text.rstrip("\r\n")
    ended = len(body) < len(text)
    lines = io.StringIO(body)
    first = lines.readline().rstrip("\r\n")
    if first != header:
        raise refuse(f"header {first[:80]!r}; allowed: {header!r}", 1)
    cells: list[list[str]] = []
    width = len(columns)
    n = 1
    for n, raw in enumerate(lines, start=2):
        line = raw.rstrip("\r\n")
        commas = line.count(",")
        if commas != width - 1:
            if not line.strip():
                raise refuse("an empty line; allowed: one row per line", n)
            raise refuse(f"{commas + 1} columns; allowed: {width} ({header})", n)
        cells.append(line.split(","))
    if final_newline and n > 1 and not ended:
        raise refuse("the last row has no line end (the file was cut); allowed: whole rows", n)
    line_numbers = np.arange(2, 2 + len(cells), dtype=np.int64)
    out: dict[str, NDArray[Any]] = {}
    for j, col in enumerate(columns):
        column_cells = [r[j] for r in cells]
        out[col.name] = _parse_column(column_cells, col, lambda problem, i, c=j + 1: refuse(problem, int(i) + 2, c))
    return Table(source, out, line_numbers)


def _parse_column(raw: list[str], col: Column, refuse: Any) -> NDArray[Any]:
    """The cells of one column as an array; ``refuse(problem, row index)`` builds the error of the first bad one."""
    import numpy as np

    if col.kind == "choice":
        words = np.array(raw, dtype=str) if raw else np.zeros(0, dtype=str)
        bad = np.flatnonzero(~np.isin(words, col.choices))
        if bad.size:
            i = int(bad[0])
            raise refuse(f"{raw[i][:40]!r}; allowed: one of {', '.join(col.choices)}", i)
        return words
    if col.kind == "int":
        ints = np.zeros(len(raw), dtype=np.int64)
        for i, cell in enumerate(raw):
            text = cell.strip()
            if not (text.isascii() and text.lstrip("+-").isdigit()) or len(text) > 20:
                what = "an integer of more than 19 digits" if text.lstrip("+-").isdigit() else repr(text[:40])
                raise refuse(f"{what}; allowed: an integer {col.lo} .. {col.hi}", i)
            v = int(text)
            if not col.lo <= v <= col.hi:
                raise refuse(f"{v}; allowed: an integer {col.lo} .. {col.hi}", i)
            ints[i] = v
        return ints
    blank = np.array([not c.strip() for c in raw], dtype=bool) if col.empty else np.zeros(len(raw), dtype=bool)
    numbers = [("nan" if b else c) for c, b in zip(raw, blank, strict=True)]
    try:
        values = np.array(numbers, dtype=np.float64) if raw else np.zeros(0)
    except ValueError:
        for i, cell in enumerate(numbers):
            try:
                float(cell)
            except ValueError:
                raise refuse(f"{cell[:40]!r} is not a number", i) from None
        raise  # numpy and float() agree on what a number is; unreachable
    if col.finite:
        idx = np.flatnonzero(~np.isfinite(values) & ~blank)
        if idx.size:
            raise refuse(f"{raw[int(idx[0])][:40]!r}; allowed: a finite number", int(idx[0]))
    return values
