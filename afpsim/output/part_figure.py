"""``part.png``: a Gantt of the part program (lay-up and transits per ply) and the time shares."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import NDArray

from afpsim.files import atomic_path
from afpsim.planning.part_program import LAYUP, PartProgram


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    flags = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(flags == 1).tolist(), np.flatnonzero(flags == -1).tolist(), strict=True))


def plot_part(program: PartProgram, angles_deg: list[float], naive: dict[str, float], path: str | Path) -> None:
    """Gantt rows per ply (lay-up of each course coloured, transits grey) and a bar of time shares.

    Args:
        program: The part program.
        angles_deg: Fiber angle of each ply.
        naive: ``{"layup_time_s", "transit_time_s"}`` of the naive order, for the shares panel.
        path: Target PNG.
    """
    fig = Figure(figsize=(13, 6.5))
    FigureCanvasAgg(fig)
    ax, ax2 = fig.subplots(2, 1, gridspec_kw={"height_ratios": [3, 1]})
    h = program.timestep
    cmap = matplotlib.colormaps["tab20"]
    n_plies = len(angles_deg)
    for p in range(n_plies):
        rows = program.ply == p
        for a, b in _runs(rows & (program.phase == LAYUP)):
            ax.broken_barh([(a * h, (b - a) * h)], (p - 0.4, 0.8), color=cmap(int(program.course[a]) % 20))
        for a, b in _runs(rows & (program.phase != LAYUP)):
            ax.broken_barh([(a * h, (b - a) * h)], (p - 0.15, 0.3), color="0.6")
    ax.set_yticks(range(n_plies), [f"ply {p}: {a:+g} deg" for p, a in enumerate(angles_deg)])
    ax.invert_yaxis()
    ax.set_xlabel("time [s]")
    ax.set_title("part program: lay-up of each course (coloured by course), transits grey")
    layup = float(np.count_nonzero(program.phase == LAYUP) * h)
    total = float(program.t.size * h)
    bars = {"sequenced": (layup, total - layup), "naive order": (naive["layup_time_s"], naive["transit_time_s"])}
    for i, (lay, tra) in enumerate(bars.values()):
        ax2.barh(i, lay, color="tab:blue", label="lay-up" if i == 0 else None)
        ax2.barh(i, tra, left=lay, color="0.6", label="transit" if i == 0 else None)
        ax2.text(lay + tra, i, f"  {lay + tra:.0f} s, lay-up {100 * lay / (lay + tra):.0f} %", va="center")
    ax2.set_yticks(range(len(bars)), list(bars))
    ax2.set_xlabel("time [s]")
    ax2.legend(loc="lower right")
    ax2.set_xlim(0, 1.25 * max(sum(v) for v in bars.values()))
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
