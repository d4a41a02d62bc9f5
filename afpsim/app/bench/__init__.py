"""``afpsim bench``: the parameterized self-motion manifold against numerical baselines.

- :mod:`afpsim.app.bench.suite`: the courses, their rationale, the machine info;
- :mod:`afpsim.app.bench.runner`: every course with every planner of
  :mod:`afpsim.planning.registry`, in one process;
- :mod:`afpsim.app.bench.records`: the typed records and their one JSON form;
- :mod:`afpsim.app.bench.report`: ``bench.md`` (table, summary, targets, diagnosis);
- :mod:`afpsim.output.bench_figure`: ``bench.png``.
"""

from afpsim.app.bench.records import REQUIRED_FIELDS, SIM_FIELDS, record_keys
from afpsim.app.bench.report import bench_markdown, bench_table, method_table, summary
from afpsim.app.bench.runner import find_simulator, run_bench
from afpsim.app.bench.suite import suite

__all__ = [
    "REQUIRED_FIELDS",
    "SIM_FIELDS",
    "bench_markdown",
    "bench_table",
    "find_simulator",
    "method_table",
    "record_keys",
    "run_bench",
    "suite",
    "summary",
]
