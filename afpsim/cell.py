"""The cell's frame, fixtures and arm housings: the ``[cell]`` section of the machine file.

The chain (D-H, limits, drives) fixes where every body is; this section fixes
what the scene draws and collides there: floor, head/tailstock, gantry rails
and columns, and the housings of the carriage, cross-slide, ram and wrist.
All lengths in metres, world axes at the home pose; masses are the joints'
``link_mass_kg``. :func:`parse_cell` reads and checks the table; the helpers
:func:`number` and :func:`check_keys` are the machine file's one validator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from afpsim.errors import MachineFileError


@dataclass(frozen=True)
class Cell:
    """Frame, fixtures and arm housings [m] (key ``<field>_m`` in ``[cell]``).

    Attributes:
        floor_half_size: Floor plane half extents along world x, y.
        stock_offset: Head/tailstock centre beyond each mandrel end along x.
        stock_half_size: Head/tailstock half extents along x, y (height: the axis height).
        axle_radius: Mandrel axle stubs between the part's ends and the stocks.
        axle_gap: Gap between the part's end face and its axle stub (the end
            adapter, not modelled): the head overhangs the trims by up to 15 mm.
        rail_height: Gantry rails above the mandrel axis.
        rail_span: Rails at world y = +-rail_span.
        rail_half_length: Rail half length along x (columns at its ends).
        rail_half_section: Rail cross-section half size.
        column_half_section: Column cross-section half size.
        carriage_offset: Carriage beam centre ahead of the cross-slide along x.
        carriage_half_size: Carriage beam half extents (x, overhang of y beyond the rails, z).
        cross_slide_drop: Cross-slide centre below the rails.
        cross_slide_half_size: Cross-slide half extents (x beyond a3 / 2, y, z).
        ram_length: Ram housing length above the wrist1 joint.
        ram_half_section: Ram cross-section half size.
        wrist1_radius: Wrist1 housing radius (a cylinder along the ram axis).
        wrist1_gap: Gap between the wrist1 housing and the wrist centre.
        wrist2_radius: Wrist2 housing radius (a cylinder about z6 at the wrist centre).
        wrist2_half_length: Wrist2 housing half length.
        wrist3_radius: Wrist3 housing radius (a cylinder along z7 from the wrist centre).
        wrist3_length: Wrist3 housing length.
    """

    floor_half_size: tuple[float, float]
    stock_offset: float
    stock_half_size: tuple[float, float]
    axle_radius: float
    axle_gap: float
    rail_height: float
    rail_span: float
    rail_half_length: float
    rail_half_section: float
    column_half_section: float
    carriage_offset: float
    carriage_half_size: tuple[float, float, float]
    cross_slide_drop: float
    cross_slide_half_size: tuple[float, float, float]
    ram_length: float
    ram_half_section: float
    wrist1_radius: float
    wrist1_gap: float
    wrist2_radius: float
    wrist2_half_length: float
    wrist3_radius: float
    wrist3_length: float


def number(where: str, table: dict[str, Any], key: str, *, positive: bool = False, nonneg: bool = False) -> float:
    """``table[key]`` as a finite float, or a one-line :class:`MachineFileError` naming ``where.key``."""
    if key not in table:
        raise MachineFileError(f"{where}: missing key '{key}'")
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise MachineFileError(f"{where}.{key} = {value!r} must be a finite number")
    if positive and value <= 0:
        raise MachineFileError(f"{where}.{key} = {value!r} is out of range; allowed: value > 0")
    if nonneg and value < 0:
        raise MachineFileError(f"{where}.{key} = {value!r} is out of range; allowed: value >= 0")
    return float(value)


def vector(where: str, table: dict[str, Any], key: str, size: int, *, positive: bool = False) -> tuple[float, ...]:
    """``table[key]`` as ``size`` finite floats (each > 0 with ``positive``)."""
    value = table.get(key)
    if not isinstance(value, list) or len(value) != size:
        raise MachineFileError(f"{where}.{key} = {value!r} must be a list of {size} numbers")
    return tuple(number(f"{where}.{key}", {str(i): v}, str(i), positive=positive) for i, v in enumerate(value))


def check_keys(where: str, table: dict[str, Any], allowed: set[str]) -> None:
    """Refuse a key ``where`` does not know, listing the valid ones."""
    for key in table:
        if key not in allowed:
            raise MachineFileError(f"unknown key '{where}.{key}'; valid keys: {', '.join(sorted(allowed))}")


def parse_section(where: str, table: object, cls: type[Any], *, nonneg: tuple[str, ...] = ()) -> Any:
    """A frozen dataclass of lengths from a TOML table: field ``f`` is key ``f_m``.

    Tuple fields are lists of that many positive numbers; scalar fields are
    positive, or non-negative when named in ``nonneg``.
    """
    if not isinstance(table, dict):
        raise MachineFileError(f"machine file: missing [{where}] table")
    keys = {f"{f.name}_m": f for f in fields(cls)}
    check_keys(where, table, set(keys))
    values: dict[str, Any] = {}
    for key, f in keys.items():
        size = str(f.type).count("float") if str(f.type).startswith("tuple") else 0
        if size:
            values[f.name] = vector(where, table, key, size, positive=True)
        else:
            values[f.name] = number(where, table, key, positive=f.name not in nonneg, nonneg=f.name in nonneg)
    return cls(**values)


def parse_cell(table: object) -> Cell:
    """The ``[cell]`` table, every length checked."""
    cell: Cell = parse_section(
        "cell", table, Cell, nonneg=("wrist1_gap", "cross_slide_drop", "carriage_offset", "axle_gap")
    )
    return cell


@dataclass(frozen=True)
class Head:
    """The AFP head's envelope in the tool frame T and the clearance each body needs [m].

    T: origin at the nip, x_T the feed direction, y_T the roller axis, z_T into
    the part, so the head lies at z < 0. Boxes are given by their corners.

    Attributes:
        nose_lo, nose_hi: Cutter/clamp/restart module just ahead of the roller,
            corners in the nose frame: T turned about y_T by ``nose_pitch``.
        nose_pitch: Tow feed angle [rad] (``nose_pitch_deg``): the nose's
            underside rises away from the nip at this angle.
        body_lo, body_hi: The head body (creel-side tow paths, drives, heater).
        nose_min, nose_soft: The nose's hard minimum and soft-penalty clearance.
        body_min, body_soft: The same for the head body.
        wrist_min, wrist_soft: The same for the wrist housings.
        ram_min, ram_soft: The same for the ram.
        sample_spacing: Spacing of the clearance proxies' sample points.
    """

    nose_lo: tuple[float, float, float]
    nose_hi: tuple[float, float, float]
    nose_pitch: float
    body_lo: tuple[float, float, float]
    body_hi: tuple[float, float, float]
    nose_min_clearance: float
    nose_soft_clearance: float
    body_min_clearance: float
    body_soft_clearance: float
    wrist_min_clearance: float
    wrist_soft_clearance: float
    ram_min_clearance: float
    ram_soft_clearance: float
    sample_spacing: float


def parse_head(table: object) -> Head:
    """The ``[head]`` table: box corners (lo < hi on every axis) and clearances."""
    if not isinstance(table, dict):
        raise MachineFileError("machine file: missing [head] table")
    keys = {f"{f.name}_deg" if f.name == "nose_pitch" else f"{f.name}_m": f for f in fields(Head)}
    check_keys("head", table, set(keys))
    values: dict[str, Any] = {}
    for key, f in keys.items():
        if f.name == "nose_pitch":
            values[f.name] = math.radians(number("head", table, key))
            if not 0.0 <= values[f.name] < 0.5 * math.pi:
                raise MachineFileError(f"head.{key} = {table[key]!r} is out of range; allowed: 0 <= value < 90")
        elif str(f.type).startswith("tuple"):
            values[f.name] = vector("head", table, key, 3)
        else:
            values[f.name] = number("head", table, key, nonneg=True)
    head = Head(**values)
    for box in ("nose", "body"):
        lo, hi = getattr(head, f"{box}_lo"), getattr(head, f"{box}_hi")
        if not all(a < b for a, b in zip(lo, hi, strict=True)) or hi[2] > 0.0:
            raise MachineFileError(
                f"head.{box}_lo_m = {list(lo)}, head.{box}_hi_m = {list(hi)}; allowed: lo < hi on every axis "
                "and hi z <= 0 (the head lies behind the nip plane)"
            )
    for name in ("nose", "body", "wrist", "ram"):
        lo_c, soft = getattr(head, f"{name}_min_clearance"), getattr(head, f"{name}_soft_clearance")
        if soft < lo_c:
            raise MachineFileError(
                f"head.{name}_soft_clearance_m = {soft:g} is out of range; "
                f"allowed: >= head.{name}_min_clearance_m = {lo_c:g}"
            )
    if head.sample_spacing <= 0.0:
        raise MachineFileError(f"head.sample_spacing_m = {head.sample_spacing:g} is out of range; allowed: value > 0")
    return head


def nose_rotation(pitch: float) -> NDArray[np.float64]:
    """Rotation of the nose frame in T, ``(3, 3)``: about y_T by ``pitch``, so the underside rises with x."""
    c, s = math.cos(pitch), math.sin(pitch)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
