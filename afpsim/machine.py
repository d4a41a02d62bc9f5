"""The machine file: Table 1's chain, limits, drives and head, read once.

``models/machine.toml`` is the one source of truth for the cell; the MJCF
scene, the analytic kinematics, the planner's limits and cost weights all come
from the :class:`Machine` this module returns.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from afpsim.cell import Cell, Head, parse_cell, parse_head
from afpsim.cell import check_keys as _check_keys
from afpsim.cell import number as _number
from afpsim.contracts import JOINT_NAMES
from afpsim.errors import ConfigError, MachineFileError
from afpsim.reading import read_toml as read_toml_file

if TYPE_CHECKING:
    from afpsim.config import Config

"""Joint names in chain order: MJCF joint names, CSV columns and report keys."""

_JOINT_KEYS = {
    "name",
    "kind",
    "a_prev_m",
    "alpha_prev_deg",
    "d_m",
    "theta_deg",
    "range_deg",
    "range_m",
    "velocity_limit",
    "acceleration_limit",
    "cost_weight",
    "armature",
    "link_mass_kg",
    "servo_kp",
    "servo_dampratio",
}
_TOOL_KEYS = {"length_m", "mount_tilt_deg", "mount_azimuth_deg", "mass_kg", "roller_radius_m", "max_roller_width_m"}
_TOP_KEYS = {"name", "axis_height_m", "mandrel_mass_kg", "joint", "tool", "cell", "head"}


@dataclass(frozen=True)
class Joint:
    """One joint of the chain (modified D-H) with its limits and drive.

    Attributes:
        name: Joint name (see :data:`JOINT_NAMES`).
        kind: ``"revolute"`` or ``"prismatic"``.
        a_prev: a_{i-1} [m].
        alpha_prev: alpha_{i-1} [rad].
        d: Fixed d_i of a revolute joint, home offset of a prismatic one [m].
        theta: Fixed theta_i of a prismatic joint, offset of a revolute one [rad].
        lower, upper: Joint range [rad or m]; infinite for a continuous axis.
        velocity_limit: [rad/s or m/s].
        acceleration_limit: [rad/s^2 or m/s^2].
        cost_weight: Weight of this joint's motion in the planner's cost [1/rad or 1/m].
        armature: Reflected drive inertia [kg m^2 or kg].
        link_mass: Mass of the link this joint moves [kg].
        servo_kp: Position-servo stiffness [N m/rad or N/m].
        servo_dampratio: Position-servo damping ratio [-].
    """

    name: str
    kind: str
    a_prev: float
    alpha_prev: float
    d: float
    theta: float
    lower: float
    upper: float
    velocity_limit: float
    acceleration_limit: float
    cost_weight: float
    armature: float
    link_mass: float
    servo_kp: float
    servo_dampratio: float

    @property
    def revolute(self) -> bool:
        return self.kind == "revolute"

    @property
    def limited(self) -> bool:
        return math.isfinite(self.lower) and math.isfinite(self.upper)


@dataclass(frozen=True)
class Tool:
    """The AFP head on flange 7.

    Attributes:
        length: Wrist centre to nip point along z_T [m].
        mount_tilt: Angle between z_T and the last wrist axis z7 [rad].
        mount_azimuth: Where z7 leans round z_T, from the feed direction [rad].
        mass: Head mass [kg].
        roller_radius: Compaction roller radius [m].
        roller_width: Compaction roller width [m]: the course width
            (``process.tow_count x process.tow_width_m``) once
            :func:`machine_for` has applied a configuration, else the widest.
        max_roller_width: The widest roller (course) the head takes [m].
    """

    length: float
    mount_tilt: float
    mount_azimuth: float
    mass: float
    roller_radius: float
    roller_width: float
    max_roller_width: float

    @property
    def R_flange_tool(self) -> NDArray[np.float64]:
        """Rotation of the tool frame T in flange frame 7, ``(3, 3)``.

        z7 written in T is ``cos(tilt) z + sin(tilt) (cos(az) x - sin(az) y)``:
        with the tool pointing down, ``-sin(az)`` along y_T is ``+sin(az)``
        along the world's left of the feed, so ``az`` reads as a world azimuth.
        x7 is the part of z_T normal to z7 (zero theta7 has the tool axis in
        the z7-x7 plane).
        """
        ct, st = math.cos(self.mount_tilt), math.sin(self.mount_tilt)
        ca, sa = math.cos(self.mount_azimuth), math.sin(self.mount_azimuth)
        z7 = np.array([st * ca, -st * sa, ct])
        ez = np.array([0.0, 0.0, 1.0])
        x7 = ez - ct * z7
        x7 /= np.linalg.norm(x7)
        y7 = np.cross(z7, x7)
        R_tool_flange = np.column_stack([x7, y7, z7])
        return R_tool_flange.T

    @property
    def T_flange_tool(self) -> NDArray[np.float64]:
        """Homogeneous transform of T in flange frame 7, ``(4, 4)`` [m]."""
        T = np.eye(4)
        R = self.R_flange_tool
        T[:3, :3] = R
        T[:3, 3] = self.length * R[:, 2]
        return T


@dataclass(frozen=True)
class Machine:
    """The AFP cell: seven joints, the head, and where the mandrel axis is.

    Attributes:
        name: Human-readable name.
        joints: The seven joints in :data:`JOINT_NAMES` order.
        tool: The head.
        axis_height: Height of the mandrel axis above the floor (world z) [m].
        mandrel_mass: Mass of the rotating mandrel [kg].
        source: The file it was read from.
        cell: Frame, fixtures and arm housings of the scene (``[cell]``).
        head: The head's envelope and the clearances of every body (``[head]``).
    """

    name: str
    joints: tuple[Joint, ...]
    tool: Tool
    axis_height: float
    mandrel_mass: float
    source: str
    cell: Cell
    head: Head

    @property
    def lower(self) -> NDArray[np.float64]:
        """Lower joint limits ``(7,)`` [rad or m]."""
        return np.array([j.lower for j in self.joints])

    @property
    def upper(self) -> NDArray[np.float64]:
        """Upper joint limits ``(7,)`` [rad or m]."""
        return np.array([j.upper for j in self.joints])

    @property
    def velocity_limits(self) -> NDArray[np.float64]:
        """``(7,)`` [rad/s or m/s]."""
        return np.array([j.velocity_limit for j in self.joints])

    @property
    def acceleration_limits(self) -> NDArray[np.float64]:
        """``(7,)`` [rad/s^2 or m/s^2]."""
        return np.array([j.acceleration_limit for j in self.joints])

    @property
    def cost_weights(self) -> NDArray[np.float64]:
        """``(7,)`` [1/rad or 1/m]."""
        return np.array([j.cost_weight for j in self.joints])

    def theta6(self, q: ArrayLike) -> NDArray[np.float64]:
        """D-H theta6 [rad] of joint vectors ``q (..., 7)``: wrist2's value plus its machine-file offset.

        The wrist is singular at sin(theta6) = 0 and the sign of theta6 is the
        wrist branch, whatever ``theta_deg`` the machine file gives wrist2.
        """
        out: NDArray[np.float64] = np.asarray(q, dtype=float)[..., 5] + self.joints[5].theta
        return out

    def with_continuous_mandrel(self) -> Machine:
        """The same machine with the mandrel axis unlimited (hoop courses)."""
        mandrel = replace(self.joints[0], lower=-math.inf, upper=math.inf)
        return replace(self, joints=(mandrel, *self.joints[1:]))


def models_dir() -> Path:
    """The ``models/`` folder: beside the package in a checkout, packaged data in a wheel."""
    checkout = Path(__file__).resolve().parent.parent / "models"
    if (checkout / "machine.toml").is_file():
        return checkout
    return Path(str(resources.files("afpsim.models")))


def default_machine_path() -> Path:
    """Path of the packaged ``models/machine.toml``."""
    return models_dir() / "machine.toml"


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """A TOML file under ``models/`` (or a user's copy) as a dict (:func:`afpsim.reading.read_toml`).

    Raises:
        MachineFileError: one line, for every refusal of the reading rules.
    """
    try:
        return read_toml_file(path, what)
    except ConfigError as exc:
        raise MachineFileError(str(exc)) from None


@contextmanager
def naming_file(what: str, path: Path) -> Iterator[None]:
    """A :class:`MachineFileError` raised while a file's content is validated names the file too (one line)."""
    try:
        yield
    except MachineFileError as exc:
        if str(path) in str(exc):
            raise
        raise MachineFileError(f"{what} {path}: {exc}") from None


def _joint(i: int, t: dict[str, Any]) -> Joint:
    name = t.get("name")
    where = f"joint[{i}] ({name})"
    _check_keys(f"joint[{i}]", t, _JOINT_KEYS)
    if name != JOINT_NAMES[i]:
        raise MachineFileError(
            f"joint[{i}].name = {name!r}; allowed: {JOINT_NAMES[i]!r} (order {', '.join(JOINT_NAMES)})"
        )
    kind = t.get("kind")
    if kind not in ("revolute", "prismatic"):
        raise MachineFileError(f"{where}.kind = {kind!r}; allowed: 'revolute', 'prismatic'")
    range_key, scale = ("range_deg", math.pi / 180.0) if kind == "revolute" else ("range_m", 1.0)
    other = "range_m" if kind == "revolute" else "range_deg"
    if other in t:
        raise MachineFileError(f"{where}.{other} is not valid for a {kind} joint; use '{range_key}'")
    rng = t.get(range_key)
    if (
        not isinstance(rng, list)
        or len(rng) != 2
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in rng)
    ):
        raise MachineFileError(f"{where}.{range_key} = {rng!r} must be [lower, upper]")
    if not rng[0] < rng[1]:
        raise MachineFileError(f"{where}.{range_key} = {rng!r} is in the wrong order; allowed: lower < upper")
    return Joint(
        name=name,
        kind=kind,
        a_prev=_number(where, t, "a_prev_m"),
        alpha_prev=math.radians(_number(where, t, "alpha_prev_deg")),
        d=_number(where, t, "d_m"),
        theta=math.radians(_number(where, t, "theta_deg")),
        lower=float(rng[0]) * scale,
        upper=float(rng[1]) * scale,
        velocity_limit=_number(where, t, "velocity_limit", positive=True),
        acceleration_limit=_number(where, t, "acceleration_limit", positive=True),
        cost_weight=_number(where, t, "cost_weight", nonneg=True),
        armature=_number(where, t, "armature", nonneg=True),
        link_mass=_number(where, t, "link_mass_kg", positive=True) if "link_mass_kg" in t else 0.0,
        servo_kp=_number(where, t, "servo_kp", positive=True),
        servo_dampratio=_number(where, t, "servo_dampratio", positive=True),
    )


def load_machine(path: str | Path | None = None, *, continuous_mandrel: bool = False) -> Machine:
    """Read and validate a machine file (default: the packaged one).

    Args:
        path: TOML machine file; ``None`` or ``""`` for ``models/machine.toml``.
        continuous_mandrel: Lift the mandrel's Table 1 range (hoop courses).

    Raises:
        MachineFileError: one-line message naming the key and the allowed values.
    """
    p = Path(path) if path else default_machine_path()
    data = read_toml(p, "machine file")
    with naming_file("machine file", p):
        return _machine(p, data, continuous_mandrel)


def _machine(p: Path, data: dict[str, Any], continuous_mandrel: bool) -> Machine:
    _check_keys("machine", data, _TOP_KEYS)
    joints_t = data.get("joint")
    if not isinstance(joints_t, list) or len(joints_t) != len(JOINT_NAMES):
        raise MachineFileError(
            f"machine file {p}: needs {len(JOINT_NAMES)} [[joint]] tables ({', '.join(JOINT_NAMES)})"
        )
    joints = tuple(_joint(i, t) for i, t in enumerate(joints_t))
    kinds = tuple(j.kind for j in joints)
    expected = ("revolute", "prismatic", "prismatic", "prismatic", "revolute", "revolute", "revolute")
    if kinds != expected:
        raise MachineFileError(f"machine file {p}: joint kinds {kinds}; allowed: {expected} (Table 1)")
    tool_t = data.get("tool")
    if not isinstance(tool_t, dict):
        raise MachineFileError(f"machine file {p}: missing [tool] table")
    _check_keys("tool", tool_t, _TOOL_KEYS)
    tool = Tool(
        length=_number("tool", tool_t, "length_m", positive=True),
        mount_tilt=math.radians(_number("tool", tool_t, "mount_tilt_deg")),
        mount_azimuth=math.radians(_number("tool", tool_t, "mount_azimuth_deg")),
        mass=_number("tool", tool_t, "mass_kg", positive=True),
        roller_radius=_number("tool", tool_t, "roller_radius_m", positive=True),
        roller_width=_number("tool", tool_t, "max_roller_width_m", positive=True),
        max_roller_width=_number("tool", tool_t, "max_roller_width_m", positive=True),
    )
    if not 0.0 < tool.mount_tilt < math.pi:
        raise MachineFileError(
            f"tool.mount_tilt_deg = {math.degrees(tool.mount_tilt):g} is out of range; allowed: 0 < value < 180"
        )
    machine = Machine(
        name=str(data.get("name", p.stem)),
        joints=joints,
        tool=tool,
        axis_height=_number("machine", data, "axis_height_m", positive=True),
        mandrel_mass=_number("machine", data, "mandrel_mass_kg", positive=True),
        source=str(p),
        cell=parse_cell(data.get("cell")),
        head=parse_head(data.get("head")),
    )
    return machine.with_continuous_mandrel() if continuous_mandrel else machine


def machine_for(cfg: Config) -> Machine:
    """The machine a configuration names (``machine.file``), with its options applied.

    The roller is as wide as the course, ``process.tow_count x process.tow_width_m``.

    Raises:
        ConfigError: the course is wider than the machine file's ``tool.max_roller_width_m``.
    """
    machine = load_machine(cfg.machine.file or None, continuous_mandrel=cfg.machine.continuous_mandrel)
    width = cfg.process.tow_count * cfg.process.tow_width_m
    if width > machine.tool.max_roller_width * (1.0 + 1e-12):
        raise ConfigError(
            f"process.tow_count x process.tow_width_m = {cfg.process.tow_count} x {cfg.process.tow_width_m:g} m "
            f"= {width:g} m is wider than the head's roller; allowed: <= tool.max_roller_width_m = "
            f"{machine.tool.max_roller_width:g} m ({machine.source})"
        )
    return replace(machine, tool=replace(machine.tool, roller_width=width))


_T = TypeVar("_T")


def per_machine(
    cache: dict[Hashable, tuple[Machine, _T]], machine: Machine, key: Hashable, build: Callable[[], _T]
) -> _T:
    """What ``build()`` makes for ``machine`` (and ``key``), kept in ``cache`` for the last 8 machines.

    A batch plans many courses on one cell. Keyed by the machine's identity and
    ``key``; the machine is kept with the value, so a new machine that reuses a
    dead one's id never gets its value.
    """
    slot = (id(machine), key)
    hit = cache.get(slot)
    if hit is not None and hit[0] is machine:
        return hit[1]
    value = build()
    if len(cache) >= 8:
        cache.pop(next(iter(cache)))
    cache[slot] = (machine, value)
    return value
