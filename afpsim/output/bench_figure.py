"""``bench.png``: plan time, planned pose error and lay-up time per course and method (from the records alone)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from afpsim.files import atomic_path
from afpsim.planning.registry import METHODS


def plot_bench(records: list[dict[str, Any]], path: str | Path) -> None:
    """``bench.png``: plan time, max position error (log scales) and lay-up time per course and method."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    courses: dict[str, dict[str, dict[str, Any]]] = {}
    for r in records:
        courses.setdefault(r["course"], {})[r["method"]] = r
    methods = [m for m in METHODS if any(m in c for c in courses.values())]
    names = list(courses)
    x = np.arange(len(names))
    width = 0.8 / max(len(methods), 1)
    fig = Figure(figsize=(max(10.0, 0.12 * len(names) * len(methods) + 3.0), 11.0), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    panels = (
        ("plan_time_s", "plan time [s]", True),
        ("max_pos_err_mm", "max planned position error [mm]", True),
        ("layup_time_s", "lay-up time [s]", False),
    )
    colors = dict(zip(METHODS, ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown"), strict=False))
    for ax, (key, label, log) in zip(axes, panels, strict=True):
        for i, method in enumerate(methods):
            recs = [c.get(method) for c in courses.values()]
            vals = np.array([np.nan if r is None or r[key] is None else r[key] for r in recs], dtype=float)
            if log:
                vals = np.where(vals > 0, vals, 1e-16)
            offset = (i - (len(methods) - 1) / 2) * width
            ax.bar(x + offset, np.nan_to_num(vals, nan=0.0), width, label=method, color=colors.get(method))
            fail = [j for j, r in enumerate(recs) if r is not None and not r["success"]]
            if fail:
                top = np.nanmax(vals) if np.isfinite(vals).any() else 1.0
                ax.plot(x[fail] + offset, np.full(len(fail), top), "x", color="red", ms=6)
        if log:
            ax.set_yscale("log")
        ax.set_ylabel(label)
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].legend(loc="upper left")
    axes[0].set_title("manifold planner vs numerical baselines (red x: method failed on the course)")
    axes[-1].set_xticks(x, names, rotation=60, ha="right", fontsize=8)
    FigureCanvasAgg(fig)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
