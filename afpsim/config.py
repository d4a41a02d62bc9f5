"""Run configuration: frozen dataclasses whose defaults are the embedded demo.

A TOML file is read once at the edge (:func:`load_config`), every key checked
against the dataclass fields and every value against its allowed range, and
the result is a typed :class:`Config`; nothing inside afpsim reads dicts.

Units are SI (m, s, N) except where the key names its unit (``alpha_deg``):
fiber angles are entered in degrees as every AFP ply book writes them.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from afpsim.errors import ConfigError
from afpsim.reading import MAX_TOML_INT, read_toml


def _bounds(
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    choices: tuple[str, ...] | None = None,
    doc: str = "",
) -> dict[str, Any]:
    return {"lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open, "choices": choices, "doc": doc}


def _describe(meta: dict[str, Any]) -> str:
    if meta.get("choices"):
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    lo, hi = meta.get("lo"), meta.get("hi")
    lo_s = "" if lo is None else f"{lo:g} {'<' if meta['lo_open'] else '<='} "
    hi_s = "" if hi is None else f" {'<' if meta['hi_open'] else '<='} {hi:g}"
    return f"{lo_s}value{hi_s}"


@dataclass(frozen=True)
class MandrelConfig:
    """The RAE M2129 S-inlet, scaled (DESIGN.md section 3).

    The base sizes are the published unscaled duct; ``scale`` multiplies all of
    them. ``n_sections`` / ``n_around`` of 0 let the mesher pick the counts that
    meet ``chordal_error_m``.
    """

    scale: float = field(default=3.0, metadata=_bounds(0.0, 100.0, lo_open=True))
    base_length_m: float = field(default=0.4572, metadata=_bounds(0.0, None, lo_open=True))
    offset_ratio: float = field(default=0.3, metadata=_bounds(0.0, 10.0))
    base_throat_diameter_m: float = field(default=0.1288, metadata=_bounds(0.0, None, lo_open=True))
    base_face_diameter_m: float = field(default=0.1524, metadata=_bounds(0.0, None, lo_open=True))
    chordal_error_m: float = field(default=1.0e-4, metadata=_bounds(1.0e-7, 0.01))
    n_sections: int = field(default=0, metadata=_bounds(0, 100_000))
    n_around: int = field(default=0, metadata=_bounds(0, 100_000))


@dataclass(frozen=True)
class MachineConfig:
    """Which machine file to use and the machine options.

    ``file`` empty means the packaged ``models/machine.toml``.
    ``continuous_mandrel`` lifts the mandrel's +-180 deg limit of Table 1 for
    courses that wind round the part (hoop, steep helix).
    """

    file: str = ""
    continuous_mandrel: bool = False


@dataclass(frozen=True)
class ProcessConfig:
    """AFP process parameters (literature defaults, reference/facts.md)."""

    tow_width_m: float = field(default=0.00635, metadata=_bounds(0.0, 0.1, lo_open=True))
    tow_count: int = field(default=8, metadata=_bounds(1, 64))
    layup_speed_m_s: float = field(default=0.5, metadata=_bounds(0.0, 2.0, lo_open=True))
    compaction_force_n: float = field(default=300.0, metadata=_bounds(0.0, 2000.0, lo_open=True))
    min_steering_radius_m: float = field(default=1.0, metadata=_bounds(0.0, None, lo_open=True))


@dataclass(frozen=True)
class CourseConfig:
    """One desired course (tow-band centreline) on the mandrel.

    ``s0_m`` is the start station (0 at the entry, L at the engine face),
    ``phi0_deg`` the start angle round the section, ``alpha_deg`` the fiber
    angle from the local axial direction towards X_phi. The course stops at the
    trim limits ``[trim_start_m, L - trim_end_m]`` or after ``turns`` turns
    round the part when ``turns`` > 0.
    """

    kind: str = field(default="constant_angle", metadata=_bounds(choices=("constant_angle", "geodesic")))
    s0_m: float = field(default=0.05, metadata=_bounds(0.0, None))
    phi0_deg: float = field(default=-175.0, metadata=_bounds(-360.0, 360.0))
    alpha_deg: float = field(default=45.0, metadata=_bounds(-90.0, 90.0))
    spacing_m: float = field(default=0.002, metadata=_bounds(0.0, None, lo_open=True))
    trim_start_m: float = field(default=0.05, metadata=_bounds(0.0, None))
    trim_end_m: float = field(default=0.05, metadata=_bounds(0.0, None))
    turns: float = field(default=0.0, metadata=_bounds(0.0, 100.0))


@dataclass(frozen=True)
class PlanConfig:
    """The manifold planner: grid, route cost, smoothing and time parameterization.

    ``psi_samples`` mandrel angles over one turn (720 = 0.5 deg); the cost is
    weighted joint travel (weights in the machine file) plus
    ``margin_weight * (1 - margin/margin_threshold)^2`` per joint near a limit
    (margin as a fraction of the range) and
    ``singularity_weight * (1 - |sin theta6|/singularity_threshold)^2``; nodes
    with ``|sin theta6| < min_sin_theta6`` are excluded. The DP stages are
    spaced so the mandrel's band spans at least ``min_band`` samples (see
    plan.dp_stages). ``smoothing_m`` is the
    Gaussian width, in arc length, that turns the grid route into a smooth
    psi(s); ``limit_fraction`` the share of the velocity and acceleration
    limits the time parameterization may use. ``clearance`` sets how the
    machine-part clearance enters (afpsim.planning.clearance): ``lazy``
    evaluates the arm's clearance where the route needs it, ``full`` on every
    node (the same route), ``off`` ignores the part (the head's per-pose check
    stays); ``clearance_weight`` is the soft penalty at a body's minimum.

    ``time_weight`` [1/s] adds, per DP stage, the time the slowest joint needs
    for the stage's move at its velocity limit (0 gives the pure travel cost
    of earlier versions). ``search``: ``coarse_to_fine`` runs the DP on a
    ``coarse_psi_samples`` grid, then on grids twice as fine up to
    ``psi_samples``, each in a window of +-``search_window`` samples of the
    coarser level around its route; ``full`` runs it on the whole grid,
    streamed by blocks of stages (with ``time_weight = 0`` that is the route of
    earlier versions). A plan whose estimated peak memory or DP time exceeds
    ``memory_budget_gb`` / ``time_budget_s`` is refused before it starts.

    ``pace_iterations`` (0: off) caps the quasi-Newton iterations that reshape
    the refined psi(s) for a shorter lay-up under the velocity and
    acceleration limits (afpsim.planning.pace): psi changes by a cubic spline
    with knots every ``pace_knot_m`` of arc length (the route's end nodes
    kept, the slopes there free), the time estimate is evaluated on every ``pace_stride``-th course
    sample. ``time_weight = 0`` turns it off too (no time objective at all:
    the plan of earlier versions).
    """

    psi_samples: int = field(default=720, metadata=_bounds(8, 100_000))
    margin_weight: float = field(default=1.0, metadata=_bounds(0.0, None))
    margin_threshold: float = field(default=0.1, metadata=_bounds(0.0, 0.5, lo_open=True))
    singularity_weight: float = field(default=1.0, metadata=_bounds(0.0, None))
    singularity_threshold: float = field(default=0.5, metadata=_bounds(0.0, 1.0, lo_open=True))
    min_sin_theta6: float = field(default=0.05, metadata=_bounds(0.0, 1.0, hi_open=True))
    smoothing_m: float = field(default=0.02, metadata=_bounds(0.0, None))
    min_band: int = field(default=4, metadata=_bounds(1, 1000))
    limit_fraction: float = field(default=0.95, metadata=_bounds(0.0, 1.0, lo_open=True))
    control_rate_hz: float = field(default=1000.0, metadata=_bounds(1.0, 100_000.0))
    time_weight: float = field(default=1.0, metadata=_bounds(0.0, None))
    search: str = field(default="coarse_to_fine", metadata=_bounds(choices=("coarse_to_fine", "full")))
    coarse_psi_samples: int = field(default=90, metadata=_bounds(8, 100_000))
    search_window: int = field(default=3, metadata=_bounds(1, 1000))
    memory_budget_gb: float = field(default=4.0, metadata=_bounds(0.0, None, lo_open=True))
    time_budget_s: float = field(default=120.0, metadata=_bounds(0.0, None, lo_open=True))
    clearance: str = field(default="lazy", metadata=_bounds(choices=("lazy", "full", "off")))
    clearance_weight: float = field(default=1.0, metadata=_bounds(0.0, None))
    pace_iterations: int = field(default=20, metadata=_bounds(0, 1000))
    pace_knot_m: float = field(default=0.08, metadata=_bounds(0.005, None))
    pace_stride: int = field(default=8, metadata=_bounds(1, 1000))


@dataclass(frozen=True)
class BaselineConfig:
    """The numerical baseline: mink differential IK tracking the course pose by pose.

    Each pose is iterated to ``position_tolerance_m`` / ``orientation_tolerance_rad``
    or ``max_iterations``, seeded from the previous pose; the first pose starts
    from ``home`` (joint order mandrel, x, y, z, wrist1, wrist2, wrist3; rad / m),
    which is also the posture task's target. A pose whose error has not
    fallen by 1 % in ``stall_iterations`` iterations has stalled.
    ``free_mandrel`` leaves the mandrel out of the posture task, so it turns
    wherever the arm stays nearest home. ``limit_margin`` [rad or m] keeps the
    IK that far inside every joint range (mink's ``min_distance_from_limits``).
    ``multistart_seeds``: seeds of ``mink-multistart``, spread over the
    mandrel's range. ``ladder_psi_samples``: mandrel angles per pose of the
    ``ladder`` baseline (numerical IK per sample, dense DP).
    """

    position_tolerance_m: float = field(default=1.0e-7, metadata=_bounds(0.0, 0.01, lo_open=True))
    orientation_tolerance_rad: float = field(default=1.0e-6, metadata=_bounds(0.0, 0.1, lo_open=True))
    max_iterations: int = field(default=200, metadata=_bounds(1, 100_000))
    posture_cost: float = field(default=1.0e-3, metadata=_bounds(0.0, None))
    damping: float = field(default=1.0e-9, metadata=_bounds(0.0, None))
    home: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, -1.0471975511965976, 0.0)
    stall_iterations: int = field(default=10, metadata=_bounds(1, 100_000))
    free_mandrel: bool = True
    limit_margin: float = field(default=0.01, metadata=_bounds(0.0, 0.1))
    multistart_seeds: int = field(default=8, metadata=_bounds(1, 64))
    ladder_psi_samples: int = field(default=72, metadata=_bounds(4, 720))


@dataclass(frozen=True)
class SimConfig:
    """The MuJoCo placement simulation (compaction unit, contact, servos, moves).

    The compaction unit is a passive slide along the tool axis with
    ``compaction_stroke_m`` of travel, the nip on the surface at mid-stroke; a
    pneumatic cylinder pushes its ``compaction_mass_kg`` (roller and carrier)
    towards the part with ``process.compaction_force_n``. The mandrel collides
    as convex slabs whose surface stays within ``collision_tolerance_m`` of the
    analytic one; ``contact_timeconst_s`` / ``contact_dmax`` are MuJoCo's
    solref / solimp of the roller contact, which MuJoCo tracks from
    ``contact_margin_m`` away (the slabs are shrunk by it, so the contact
    still holds at the surface). ``approach_m`` is the stand-off
    along -z_T before the course and after it, crossed in
    ``approach_time_s``; ``settle_time_s`` holds at the first pose in contact.
    ``record_rate_hz`` is the rate of the body poses and paths in the rerun
    recording. ``plan_file``: a joint_trajectory.csv to simulate instead of
    planning the course (empty: plan it); it is verified first
    (:mod:`afpsim.sim.verify`): every course pose within
    ``plan_position_tolerance_m`` and ``plan_angle_tolerance_deg`` of the
    plan, in order, and the finite-difference joint rates within the
    machine's limits plus the share ``plan_limit_tolerance``.
    """

    compaction_stroke_m: float = field(default=0.02, metadata=_bounds(0.0, 0.2, lo_open=True))
    approach_m: float = field(default=0.03, metadata=_bounds(0.0, 0.5))
    approach_time_s: float = field(default=0.5, metadata=_bounds(0.0, 60.0))
    settle_time_s: float = field(default=0.3, metadata=_bounds(0.0, 60.0))
    compaction_mass_kg: float = field(default=0.5, metadata=_bounds(0.0, 20.0, lo_open=True))
    compaction_damping_n_s_m: float = field(default=200.0, metadata=_bounds(0.0, 1.0e5))
    collision_tolerance_m: float = field(default=2.0e-5, metadata=_bounds(1.0e-6, 1.0e-3))
    contact_timeconst_s: float = field(default=0.002, metadata=_bounds(0.0, 0.1, lo_open=True))
    contact_dmax: float = field(default=0.95, metadata=_bounds(0.5, 1.0, hi_open=True))
    contact_margin_m: float = field(default=5.0e-4, metadata=_bounds(0.0, 0.01))
    record_rate_hz: float = field(default=50.0, metadata=_bounds(1.0, 1000.0))
    plan_file: str = ""
    plan_position_tolerance_m: float = field(default=1.0e-5, metadata=_bounds(0.0, 0.01, lo_open=True))
    plan_angle_tolerance_deg: float = field(default=0.01, metadata=_bounds(0.0, 10.0, lo_open=True))
    plan_limit_tolerance: float = field(default=0.05, metadata=_bounds(0.0, 1.0))


@dataclass(frozen=True)
class SceneConfig:
    """MuJoCo scene options."""

    timestep_s: float = field(default=0.001, metadata=_bounds(1.0e-5, 0.01))


@dataclass(frozen=True)
class PartConfig:
    """The ply book: each ply's fiber angle in lay-up order, its courses and its tow cuts (DESIGN.md section 7).

    ``plies_deg`` entries in (-90, 90) are courses from trim to trim, +-90 are
    hoops. ``strategy``: ``rotational`` (constant angle), ``steered`` (constant
    angle held within ``process.min_steering_radius_m``), ``offset`` (geodesic
    parallels), ``geodesic``, or ``auto`` (steered, reported as rotational where
    no course needed the limit). ``coverage`` is the tow cut rule: the share
    of a tow's width allowed over other material (0 = no overlap .. 1 = no
    gap). ``raster_cell_m`` is the cell size of the coverage raster.

    Sequencing and execution (the part issue): courses are planned on
    ``executor`` ("serial", "pool": ``workers`` local processes, 0 = one per
    CPU; "ray": the cluster at ``ray_address``, else ``RAY_ADDRESS``, else a
    local Ray).
    ``bidirectional`` lets a course be laid from either end (head turned 180
    deg about z_T); ``self_motion_offsets_deg`` are the constant mandrel
    offsets along the self-motion tried on each course's DP route (the
    sequencer picks one per course). ``continuous_mandrel`` plans the part on
    the unlimited mandrel of production rotators (a ply needs courses at
    every start angle). ``clearance_m``: least roller-part gap on a transit
    (the head and arm bodies keep their ``head.*_min_clearance_m``).
    ``tow_areal_weight_kg_m2``: prepreg tow mass per area (fibre 190 g/m^2 +
    35 % resin) for the deposition rate. The recording re-logs the laminate at ``laminate_record_rate_hz`` and the
    plots at ``plot_rate_hz``.
    """

    plies_deg: tuple[float, ...] = field(default=(45.0, -45.0, 0.0, 90.0), metadata=_bounds(-90.0, 90.0))
    strategy: str = field(
        default="auto", metadata=_bounds(choices=("auto", "rotational", "steered", "offset", "geodesic"))
    )
    coverage: float = field(default=0.5, metadata=_bounds(0.0, 1.0))
    min_tow_length_m: float = field(default=0.1, metadata=_bounds(0.0, None))
    raster_cell_m: float = field(default=0.001, metadata=_bounds(1.0e-4, 0.01))

    # sequencing and execution (part issue)
    workers: int = field(default=0, metadata=_bounds(0, 1024, doc="planning processes; 0 = one per CPU"))
    executor: str = field(default="pool", metadata=_bounds(choices=("serial", "pool", "ray")))
    ray_address: str = ""
    bidirectional: bool = True
    continuous_mandrel: bool = True
    self_motion_offsets_deg: tuple[float, ...] = field(
        default=(-20.0, -10.0, 0.0, 10.0, 20.0), metadata=_bounds(-180.0, 180.0)
    )
    clearance_m: float = field(default=0.01, metadata=_bounds(0.0, 1.0))
    tow_areal_weight_kg_m2: float = field(default=0.29, metadata=_bounds(0.0, 10.0, lo_open=True))
    laminate_record_rate_hz: float = field(default=5.0, metadata=_bounds(0.1, 100.0))
    plot_rate_hz: float = field(default=100.0, metadata=_bounds(1.0, 1000.0))

    def __post_init__(self) -> None:
        if not self.plies_deg:
            raise ConfigError(key="part.plies_deg", value=[], allowed="at least one ply angle")


@dataclass(frozen=True)
class PostConfig:
    """Machine programs (``afpsim post``): block placement and the NC profile.

    Blocks are placed so that the controller's motion between them (linear
    joint interpolation with the profile's blending) keeps the TCP within
    ``chord_tolerance_m`` of the course and the tool axis within
    ``angle_tolerance_deg`` of the course's, checked every ``check_spacing_m``
    of chord. ``profile``: the NC profile TOML (empty: the packaged
    ``models/nc_profile.toml``).
    """

    chord_tolerance_m: float = field(default=5.0e-5, metadata=_bounds(1.0e-7, 0.01))
    angle_tolerance_deg: float = field(default=0.01, metadata=_bounds(1.0e-5, 5.0))
    check_spacing_m: float = field(default=2.0e-4, metadata=_bounds(1.0e-6, 0.01))
    profile: str = ""


@dataclass(frozen=True)
class Config:
    """Everything one run needs; the defaults are the embedded demo."""

    mandrel: MandrelConfig = field(default_factory=MandrelConfig)
    machine: MachineConfig = field(default_factory=MachineConfig)
    process: ProcessConfig = field(default_factory=ProcessConfig)
    course: CourseConfig = field(default_factory=CourseConfig)
    plan: PlanConfig = field(default_factory=PlanConfig)
    baseline: BaselineConfig = field(default_factory=BaselineConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    part: PartConfig = field(default_factory=PartConfig)
    post: PostConfig = field(default_factory=PostConfig)


def _coerce(key: str, value: Any, tp: Any) -> Any:
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > MAX_TOML_INT:
        raise ConfigError(
            key=key, value=f"<an integer of {len(str(abs(value)))} digits>", allowed=f"|value| <= {MAX_TOML_INT}"
        )
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(key=key, value=value, problem="must be true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(key=key, value=value, problem="must be an integer")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(key=key, value=value, problem="must be a number")
        if not math.isfinite(value):
            raise ConfigError(key=key, value=value, problem="must be finite")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(key=key, value=value, problem="must be a string")
        return value
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(key=key, value=value, problem="must be a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(f"{key}[{i}]", v, args[0]) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(key=key, value=value, problem=f"must have {len(args)} entries")
        return tuple(_coerce(f"{key}[{i}]", v, a) for i, (v, a) in enumerate(zip(value, args, strict=True)))
    raise TypeError(f"unsupported config field type {tp!r} for {key}")


def _check_range(key: str, value: Any, meta: dict[str, Any]) -> None:
    if not meta:
        return
    if meta.get("choices"):
        if value not in meta["choices"]:
            raise ConfigError(key=key, value=value, problem="is not allowed", allowed=_describe(meta))
        return
    if isinstance(value, tuple):
        for i, v in enumerate(value):
            _check_range(f"{key}[{i}]", v, meta)
        return
    lo, hi = meta.get("lo"), meta.get("hi")
    bad_lo = lo is not None and (value <= lo if meta["lo_open"] else value < lo)
    bad_hi = hi is not None and (value >= hi if meta["hi_open"] else value > hi)
    if bad_lo or bad_hi:
        raise ConfigError(key=key, value=value, allowed=_describe(meta))


def _build(cls: type[Any], data: dict[str, Any], prefix: str) -> Any:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        key = f"{prefix}{name}"
        if name not in fields:
            where = f"section [{prefix[:-1]}]" if prefix else "the top level"
            raise ConfigError(
                f"unknown key '{key}' in {where}; valid keys: {', '.join(fields)}", key=key, allowed=", ".join(fields)
            )
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            if not isinstance(value, dict):
                raise ConfigError(f"'{key}' must be a table [{key}]", key=key, value=value)
            kwargs[name] = _build(tp, value, f"{key}.")  # type: ignore[arg-type]
            continue
        coerced = _coerce(key, value, tp)
        _check_range(key, coerced, dict(fields[name].metadata))
        kwargs[name] = coerced
    return cls(**kwargs)


def config_from_dict(data: dict[str, Any]) -> Config:
    """Validate a parsed TOML document and return the typed configuration.

    Raises:
        ConfigError: on an unknown key (naming it and the valid keys), a value
            of the wrong type, or a value outside its allowed range.
    """
    cfg: Config = _build(Config, data, "")
    return cfg


def load_config(path: str | Path | None) -> Config:
    """Read and validate a TOML configuration file; ``None`` gives the default."""
    if path is None:
        return Config()
    return config_from_dict(read_toml(Path(path), "--config"))


def _toml_value(value: Any) -> str:
    if isinstance(value, tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, float):
        return repr(value)
    return str(value)


def config_to_toml(cfg: Config) -> str:
    """Render a configuration as TOML that :func:`load_config` reads back identically."""
    lines: list[str] = ["# afpsim configuration (SI units; *_deg keys in degrees)"]
    for section in dataclasses.fields(cfg):
        sub = getattr(cfg, section.name)
        lines.append("")
        if sub.__doc__:
            lines.append(f"# {sub.__doc__.strip().splitlines()[0]}")
        lines.append(f"[{section.name}]")
        for f in dataclasses.fields(sub):
            meta = dict(f.metadata)
            note = (
                f"  # {_describe(meta)}"
                if meta and (meta.get("lo") is not None or meta.get("hi") is not None or meta.get("choices"))
                else ""
            )
            lines.append(f"{f.name} = {_toml_value(getattr(sub, f.name))}{note}")
    return "\n".join(lines) + "\n"
