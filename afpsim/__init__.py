"""afpsim: automated fiber placement on a rotating S-inlet mandrel.

Plans tow courses on the RAE M2129 S-duct, resolves the 7-DOF cell's one
redundant degree of freedom through its parameterized self-motion manifold,
simulates the placement in MuJoCo and compares it with numerical IK (mink).

The public API is re-exported here (``__all__``) and imported lazily, so
``import afpsim`` stays cheap and a script imports only what it uses::

    import afpsim
    cfg = afpsim.Config()
    plan = afpsim.plan_course(cfg)
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from afpsim._version import __version__

_EXPORTS: dict[str, str] = {
    # configuration
    "Config": "afpsim.config",
    "CourseConfig": "afpsim.config",
    "MandrelConfig": "afpsim.config",
    "MachineConfig": "afpsim.config",
    "ProcessConfig": "afpsim.config",
    "PlanConfig": "afpsim.config",
    "BaselineConfig": "afpsim.config",
    "SimConfig": "afpsim.config",
    "PartConfig": "afpsim.config",
    "load_config": "afpsim.config",
    "config_from_dict": "afpsim.config",
    "config_to_toml": "afpsim.config",
    # errors
    "AfpsimError": "afpsim.errors",
    "ConfigError": "afpsim.errors",
    "MachineFileError": "afpsim.errors",
    "PlanFileError": "afpsim.errors",
    "InfeasiblePathError": "afpsim.errors",
    # the cell, the mandrel and courses
    "JOINT_NAMES": "afpsim.contracts",
    "Machine": "afpsim.machine",
    "load_machine": "afpsim.machine",
    "machine_for": "afpsim.machine",
    "T_mandrel_tcp": "afpsim.kinematics",
    "SDuct": "afpsim.mandrel",
    "Course": "afpsim.paths",
    "generate_course": "afpsim.paths",
    "course_for": "afpsim.paths",
    "build_model": "afpsim.scene",
    # plies
    "PlyLayout": "afpsim.layup",
    "TowSegments": "afpsim.layup",
    "PlyCoverage": "afpsim.layup",
    "build_ply": "afpsim.layup",
    "build_plies": "afpsim.layup",
    "analyse_coverage": "afpsim.layup",
    # planning
    "ClosedFormIK": "afpsim.planning.manifold",
    "IKSolutions": "afpsim.planning.manifold",
    "Plan": "afpsim.planning.planner",
    "plan_course": "afpsim.planning.planner",
    "pose_manifold": "afpsim.planning.planner",
    "psi_grid": "afpsim.planning.planner",
    "course_poses": "afpsim.planning.metrics",
    "PlanMetrics": "afpsim.planning.metrics",
    "MinkMetrics": "afpsim.planning.metrics",
    "plan_course_mink": "afpsim.planning.baseline",
    "CourseTopology": "afpsim.planning.topology",
    "course_topology": "afpsim.planning.topology",
    "TraceSettings": "afpsim.planning.numerical_ik",
    "SelfMotionComparison": "afpsim.planning.selfmotion",
    "compare_self_motion": "afpsim.planning.selfmotion",
    # simulation and outputs
    "simulate": "afpsim.sim.simulate",
    "sim_metrics": "afpsim.sim.simulate",
    "SimResult": "afpsim.sim.simulate",
    "write_recording": "afpsim.output.record",
    # applications
    "run_pipeline": "afpsim.app.run",
    "plan_batch": "afpsim.app.batch",
    "BatchResult": "afpsim.app.batch",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    """Import a public name's module on first use (PEP 562)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'afpsim' has no attribute {name!r}; public names: {', '.join(__all__)}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


if TYPE_CHECKING:
    from afpsim.app.batch import BatchResult, plan_batch
    from afpsim.app.run import run_pipeline
    from afpsim.config import (
        BaselineConfig,
        Config,
        CourseConfig,
        MachineConfig,
        MandrelConfig,
        PartConfig,
        PlanConfig,
        ProcessConfig,
        SimConfig,
        config_from_dict,
        config_to_toml,
        load_config,
    )
    from afpsim.contracts import JOINT_NAMES
    from afpsim.errors import AfpsimError, ConfigError, InfeasiblePathError, MachineFileError, PlanFileError
    from afpsim.kinematics import T_mandrel_tcp
    from afpsim.layup import PlyCoverage, PlyLayout, TowSegments, analyse_coverage, build_plies, build_ply
    from afpsim.machine import Machine, load_machine, machine_for
    from afpsim.mandrel import SDuct
    from afpsim.output.record import write_recording
    from afpsim.paths import Course, course_for, generate_course
    from afpsim.planning.baseline import plan_course_mink
    from afpsim.planning.manifold import ClosedFormIK, IKSolutions
    from afpsim.planning.metrics import MinkMetrics, PlanMetrics, course_poses
    from afpsim.planning.numerical_ik import TraceSettings
    from afpsim.planning.planner import Plan, plan_course, pose_manifold, psi_grid
    from afpsim.planning.selfmotion import SelfMotionComparison, compare_self_motion
    from afpsim.planning.topology import CourseTopology, course_topology
    from afpsim.scene import build_model
    from afpsim.sim.simulate import SimResult, sim_metrics, simulate
