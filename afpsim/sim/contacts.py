"""Contacts the simulation did not plan: every pair other than the roller on the mandrel."""

from __future__ import annotations

import math

import mujoco

from afpsim.contracts import MANDREL_BODY, ROLLER_GEOM


class ContactLog:
    """Contacts other than the planned roller-mandrel one, gathered step by step.

    A contact is what MuJoCo holds in ``data.contact`` (within the geoms'
    margins); the roller touching a mandrel slab is the planned one.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        self.roller = model.geom(ROLLER_GEOM).id
        self.mandrel = model.body(MANDREL_BODY).id
        self.pairs: dict[str, dict[str, float]] = {}

    def _name(self, model: mujoco.MjModel, g: int) -> str:
        body = model.body(model.geom_bodyid[g]).name
        return f"{body}/{model.geom(g).name or g}"

    def record(self, model: mujoco.MjModel, data: mujoco.MjData, t: float) -> None:
        """Log this step's unplanned contacts at time ``t`` [s]."""
        for i in range(data.ncon):
            c = data.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            bodies = {int(model.geom_bodyid[g1]), int(model.geom_bodyid[g2])}
            if self.roller in (g1, g2) and self.mandrel in bodies:
                continue
            key = " - ".join(sorted((self._name(model, g1), self._name(model, g2))))
            entry = self.pairs.setdefault(key, {"steps": 0, "first_t_s": t, "last_t_s": t, "min_dist_mm": math.inf})
            entry["steps"] += 1
            entry["last_t_s"] = t
            entry["min_dist_mm"] = min(entry["min_dist_mm"], float(c.dist) * 1e3)
