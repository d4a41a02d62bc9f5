"""The NC machine profile: axis addresses, units, resolution, feed mode and machine codes.

``models/nc_profile.toml`` (beside the machine file) says how the cell is
programmed; :mod:`afpsim.output.nc` writes programs through it and
:mod:`afpsim.output.nc_read` reads them back with it. Read and validated once
here, like the machine file: a bad key or value is a one-line
:class:`~afpsim.errors.MachineFileError` naming the key, the value and what is
allowed.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from afpsim.contracts import JOINT_NAMES
from afpsim.errors import MachineFileError
from afpsim.machine import Machine, models_dir, naming_file, read_toml

PROFILE_FILE = "nc_profile.toml"
FEED_MODES = ("G93",)
"""Inverse time only: one F per block gives the block's time for any mix of linear and rotary axes."""
BLENDINGS = ("parabolic",)
ADDRESS_LETTERS = "ABCDEUVWXYZ"
"""Letters an axis may use: ISO 841's linear X Y Z, U V W and rotary A B C, D E."""
RESERVED_LETTERS = "FGMNOP"
"""Feed, preparatory and machine functions, block and program numbers, parameters."""

_TOP_KEYS = {
    "name",
    "version",
    "linear_unit",
    "rotary_unit",
    "linear_decimals",
    "rotary_decimals",
    "feed_decimals",
    "time_decimals",
    "feed_mode",
    "block_numbers",
    "block_number_step",
    "blending",
    "blend_fraction",
    "program_start",
    "program_end",
    "codes",
    "axis",
}
_CODE_KEYS = ("tow_add", "tow_cut", "tow_word", "compaction_on", "compaction_off", "dwell", "dwell_word")
_AXIS_KEYS = {"joint", "address", "sign"}
_CODE_RE = re.compile(r"^[GM]\d{1,3}$")


@dataclass(frozen=True)
class NCCodes:
    """Machine functions (each a G or M code, or a word letter)."""

    tow_add: str
    tow_cut: str
    tow_word: str
    compaction_on: str
    compaction_off: str
    dwell: str
    dwell_word: str


@dataclass(frozen=True)
class NCProfile:
    """How programs for the cell are written.

    Attributes:
        name, version: Written into every program's header and checked on reading.
        addresses: NC address of each joint, in :data:`JOINT_NAMES` order.
        signs: +1 or -1 per joint: the program value is ``sign * joint`` (mm or deg).
        linear_decimals, rotary_decimals: Digits after the point of X Y Z and of A B C D.
        feed_decimals: Digits of the inverse-time F [1/min].
        time_decimals: Digits of the dwell time [s].
        feed_mode: ``'G93'`` (inverse time).
        block_numbers: Write N words; ``block_number_step`` apart.
        blending: The controller's corner blend, ``'parabolic'``.
        blend_fraction: Blend length as a share of the shorter neighbouring block, 0 < value <= 1.
        program_start, program_end: Blocks written at the start and the end.
        codes: The machine functions.
        source: The file it was read from.
    """

    name: str
    version: str
    addresses: tuple[str, ...]
    signs: tuple[int, ...]
    linear_decimals: int
    rotary_decimals: int
    feed_decimals: int
    time_decimals: int
    feed_mode: str
    block_numbers: bool
    block_number_step: int
    blending: str
    blend_fraction: float
    program_start: tuple[str, ...]
    program_end: tuple[str, ...]
    codes: NCCodes
    source: str

    @property
    def tag(self) -> str:
        """``name version``, as the program header writes it."""
        return f"{self.name} {self.version}"

    def scale(self, machine: Machine) -> NDArray[np.float64]:
        """Program units per joint unit, signs included ``(7,)``: mm per m, deg per rad."""
        unit = np.array([180.0 / math.pi if j.revolute else 1000.0 for j in machine.joints])
        out: NDArray[np.float64] = unit * np.array(self.signs, dtype=float)
        return out

    def decimals(self, machine: Machine) -> tuple[int, ...]:
        """Digits after the point of each joint's address."""
        return tuple(self.rotary_decimals if j.revolute else self.linear_decimals for j in machine.joints)


def default_profile_path() -> Path:
    """Path of the packaged ``models/nc_profile.toml``."""
    return models_dir() / PROFILE_FILE


def _int(where: str, t: dict[str, Any], key: str, lo: int, hi: int) -> int:
    v = t.get(key)
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise MachineFileError(f"{where}.{key} = {v!r} is not allowed; allowed: an integer {lo} <= value <= {hi}")
    return v


def _choice(where: str, t: dict[str, Any], key: str, allowed: tuple[str, ...]) -> str:
    v = t.get(key)
    if v not in allowed:
        raise MachineFileError(f"{where}.{key} = {v!r} is not allowed; allowed: {', '.join(map(repr, allowed))}")
    return str(v)


def _unknown(where: str, t: dict[str, Any], allowed: set[str] | tuple[str, ...]) -> None:
    for key in t:
        if key not in allowed:
            raise MachineFileError(f"unknown key '{where}.{key}'; valid keys: {', '.join(sorted(allowed))}")


def _codes(t: Any) -> NCCodes:
    if not isinstance(t, dict):
        raise MachineFileError("nc profile: missing [codes] table")
    _unknown("codes", t, _CODE_KEYS)
    values: dict[str, str] = {}
    for key in _CODE_KEYS:
        v = t.get(key)
        word = key.endswith("_word")
        ok = isinstance(v, str) and (len(v) == 1 and v in "PQRLHKST" if word else bool(_CODE_RE.match(v)))
        if not ok:
            allowed = "one letter of P Q R L H K S T" if word else "a G or M code such as 'M110'"
            raise MachineFileError(f"codes.{key} = {v!r} is not allowed; allowed: {allowed}")
        values[key] = str(v)
    functions = [values[k] for k in _CODE_KEYS if not k.endswith("_word")]
    for i, code in enumerate(functions):
        if code in functions[:i]:
            raise MachineFileError(f"codes: {code!r} is used twice; allowed: a different code per function")
    return NCCodes(**values)


def _axes(rows: Any) -> tuple[tuple[str, ...], tuple[int, ...]]:
    if not isinstance(rows, list) or len(rows) != len(JOINT_NAMES):
        raise MachineFileError(f"nc profile: needs {len(JOINT_NAMES)} [[axis]] tables ({', '.join(JOINT_NAMES)})")
    addresses, signs = [], []
    for i, row in enumerate(rows):
        _unknown(f"axis[{i}]", row, _AXIS_KEYS)
        if row.get("joint") != JOINT_NAMES[i]:
            raise MachineFileError(
                f"axis[{i}].joint = {row.get('joint')!r}; allowed: {JOINT_NAMES[i]!r} (order {', '.join(JOINT_NAMES)})"
            )
        address = row.get("address")
        if not isinstance(address, str) or len(address) != 1 or address not in ADDRESS_LETTERS:
            raise MachineFileError(
                f"axis[{i}].address = {address!r} is not allowed; allowed: one of {' '.join(ADDRESS_LETTERS)}"
            )
        if address in addresses:
            raise MachineFileError(f"axis[{i}].address = {address!r} is used twice; allowed: one address per joint")
        sign = row.get("sign")
        if sign not in (1, -1) or isinstance(sign, bool):
            raise MachineFileError(f"axis[{i}].sign = {sign!r} is not allowed; allowed: 1, -1")
        addresses.append(address)
        signs.append(int(sign))
    return tuple(addresses), tuple(signs)


def _blocks(key: str, v: Any) -> tuple[str, ...]:
    if not isinstance(v, list) or not all(isinstance(b, str) and b.strip() and "(" not in b for b in v):
        raise MachineFileError(f"{key} = {v!r} is not allowed; allowed: a list of blocks without comments")
    return tuple(b.strip() for b in v)


def load_nc_profile(path: str | Path | None = None) -> NCProfile:
    """Read and validate an NC profile (default: the packaged ``models/nc_profile.toml``).

    Raises:
        MachineFileError: one line naming the key, the value and what is allowed.
    """
    p = Path(path) if path else default_profile_path()
    data = read_toml(p, "nc profile")
    with naming_file("nc profile", p):
        return _profile(p, data)


def _profile(p: Path, data: dict[str, Any]) -> NCProfile:
    _unknown("profile", data, _TOP_KEYS)
    for key in ("name", "version"):
        v = data.get(key)
        if not isinstance(v, str) or not re.fullmatch(r"[A-Za-z0-9_.\-]+", v):
            raise MachineFileError(f"profile.{key} = {v!r} is not allowed; allowed: letters, digits, '.', '_', '-'")
    _choice("profile", data, "linear_unit", ("mm",))
    _choice("profile", data, "rotary_unit", ("deg",))
    blend = data.get("blend_fraction")
    if isinstance(blend, bool) or not isinstance(blend, (int, float)) or not 0.0 < blend <= 1.0:
        raise MachineFileError(f"profile.blend_fraction = {blend!r} is out of range; allowed: 0 < value <= 1")
    block_numbers = data.get("block_numbers")
    if not isinstance(block_numbers, bool):
        raise MachineFileError(f"profile.block_numbers = {block_numbers!r} must be true or false")
    addresses, signs = _axes(data.get("axis"))
    codes = _codes(data.get("codes"))
    clash = {codes.tow_word, codes.dwell_word} & set(addresses)
    if clash:
        raise MachineFileError(f"codes: word {sorted(clash)[0]!r} is also an axis address; allowed: a free letter")
    return NCProfile(
        name=str(data["name"]),
        version=str(data["version"]),
        addresses=addresses,
        signs=signs,
        linear_decimals=_int("profile", data, "linear_decimals", 0, 6),
        rotary_decimals=_int("profile", data, "rotary_decimals", 0, 6),
        feed_decimals=_int("profile", data, "feed_decimals", 0, 6),
        time_decimals=_int("profile", data, "time_decimals", 0, 6),
        feed_mode=_choice("profile", data, "feed_mode", FEED_MODES),
        block_numbers=block_numbers,
        block_number_step=_int("profile", data, "block_number_step", 1, 1000),
        blending=_choice("profile", data, "blending", BLENDINGS),
        blend_fraction=float(blend),
        program_start=_blocks("profile.program_start", data.get("program_start")),
        program_end=_blocks("profile.program_end", data.get("program_end")),
        codes=codes,
        source=str(p),
    )
