"""The names two or more modules share: files, CSV headers, MJCF names, joint order.

Every file name, CSV header and MuJoCo body/site/sensor name that more than
one module (or a user script) relies on is defined here once
(DESIGN.md sections 2, 5 and 7). Change one only together with its tests,
the README and docs/DESIGN.md.
"""

from __future__ import annotations

# ------------------------------------------------------------ joints (DESIGN.md 2)
JOINT_NAMES: tuple[str, ...] = ("mandrel", "x", "y", "z", "wrist1", "wrist2", "wrist3")
"""MJCF joint names, CSV columns and report keys, in chain order."""

# ------------------------------------------------------------ files (DESIGN.md 5)
SCENE_FILE = "scene.xml"
MESH_FILE = "mandrel.stl"
DESIRED_PATH_FILE = "desired_path.csv"
TRAJECTORY_FILE = "joint_trajectory.csv"
SIMULATED_PATH_FILE = "simulated_path.csv"
REPORT_FILE = "report.json"
RECORDING_FILE = "recording.rrd"
PATHS_FIGURE = "paths.png"
MANIFOLD_FIGURE = "manifold.png"
MANIFOLD_JSON = "manifold.json"
SELFMOTION_FIGURE = "selfmotion.png"
SELFMOTION_JSON = "selfmotion.json"
SELFMOTION_FAMILY_FIGURE = "selfmotion_family.png"
SELFMOTION_FAMILY_JSON = "selfmotion_family.json"
COURSE_FIGURE = "course.png"
BENCH_JSON = "bench.json"
BENCH_MARKDOWN = "bench.md"
BENCH_FIGURE = "bench.png"
PROGRAM_FILE = "course.nc"
"""The NC program of one course (``afpsim post``, DESIGN.md section 8)."""
PART_NC_FILE = "part.nc"
"""The NC program of a part (``afpsim post --part DIR``)."""
POST_REPORT_FILE = "post.json"

# ------------------------------------------------------------ plies (DESIGN.md 7)
COURSES_FILE = "courses.csv"
TOWS_FILE = "tows.csv"
COVERAGE_FIGURE = "coverage.png"
PLY_FILES: tuple[str, ...] = (COURSES_FILE, TOWS_FILE, COVERAGE_FIGURE, REPORT_FILE)
"""What ``afpsim ply`` writes."""

RUN_FILES: tuple[str, ...] = (
    SCENE_FILE,
    MESH_FILE,
    DESIRED_PATH_FILE,
    TRAJECTORY_FILE,
    SIMULATED_PATH_FILE,
    REPORT_FILE,
    RECORDING_FILE,
    PATHS_FIGURE,
    MANIFOLD_FIGURE,
)
"""What ``afpsim run`` writes (DESIGN.md section 5)."""

# ------------------------------------------------------------ part files (DESIGN.md 7)
PART_PROGRAM_FILE = "part_program.csv"
EVENTS_FILE = "events.csv"
PART_FIGURE = "part.png"
PART_PROGRAM_HEADER: tuple[str, ...] = ("t", *JOINT_NAMES, "ply", "course", "phase", "s")
EVENTS_HEADER: tuple[str, ...] = ("t", "ply", "course", "tow", "event")
PART_PHASES: tuple[str, ...] = ("layup", "retract", "transit", "approach", "settle")
"""The ``phase`` values of ``part_program.csv``."""

# ------------------------------------------------------------ CSV headers
DESIRED_PATH_HEADER: tuple[str, ...] = ("s", "x", "y", "z", "qw", "qx", "qy", "qz")
TRAJECTORY_HEADER: tuple[str, ...] = ("t", *JOINT_NAMES)
SIMULATED_PATH_HEADER: tuple[str, ...] = ("t", "x", "y", "z", "qw", "qx", "qy", "qz", "force")
COURSES_HEADER: tuple[str, ...] = ("ply", "course", *DESIRED_PATH_HEADER)
TOWS_HEADER: tuple[str, ...] = ("ply", "course", "tow", "s_start", "s_end")

# ------------------------------------------------------------ MJCF names
MANDREL_BODY = "mandrel"
"""The body the ``mandrel`` hinge turns; its frame is M (DESIGN.md section 1)."""
MANDREL_MESH = "mandrel"
FLANGE_BODY = "flange"
ROLLER_CARRIER_BODY = "roller_carrier"
ROLLER_GEOM = "roller"
ROLLER_VISUAL_GEOM = "roller_visual"
COMPACTION_JOINT = "compaction"
TCP_SITE = "tcp"
TCP_POS_SENSOR = "tcp_pos"
TCP_QUAT_SENSOR = "tcp_quat"
NIP_CONTACT_SENSOR = "nip_contact"
SLAB_PREFIX = "mandrel_slab_"
NOSE_GEOM = "nose"
HEAD_BODY_GEOM = "head_body"
"""The head's envelope geoms (boxes in the tool frame, models/machine.toml [head])."""
HOUSING_GEOMS: tuple[str, ...] = ("wrist1_housing", "wrist2_housing", "wrist3_housing", "ram_housing")
"""The arm's colliding housings, wrist1..3 and the ram."""

AFPSIM_FILES: tuple[str, ...] = (
    *RUN_FILES,
    COURSE_FIGURE,
    MANIFOLD_JSON,
    SELFMOTION_FIGURE,
    SELFMOTION_JSON,
    SELFMOTION_FAMILY_FIGURE,
    SELFMOTION_FAMILY_JSON,
    BENCH_JSON,
    BENCH_MARKDOWN,
    BENCH_FIGURE,
    PROGRAM_FILE,
    PART_NC_FILE,
    POST_REPORT_FILE,
    COURSES_FILE,
    TOWS_FILE,
    COVERAGE_FIGURE,
    PART_PROGRAM_FILE,
    EVENTS_FILE,
    PART_FIGURE,
)
"""Every name an afpsim command writes into ``--out``: a publish removes these when they are left from
an earlier run and the command does not write them. A new output name goes here (a test holds every
file-name constant of this module to this list)."""
