"""The transit clearance model: the part's section circles and every body's clearance at joint vectors.

What :mod:`afpsim.planning.transit` checks its joint moves against (the
collision issue's head-and-arm model, :mod:`afpsim.proxies`):

- the roller, a sphere round its centre (radius ``hypot(r, w/2)``), against
  the section circles of the analytic part, against ``part.clearance_m``;
- the tool-rigid bodies (nose, head body, wrist3 housing, the wrist2
  housing's sphere), :func:`afpsim.proxies.tool_clearance`, each against its
  own ``head.*_min_clearance_m``;
- the column (wrist1 housing, ram) up world z from the wrist centre at the
  sample's mandrel angle, :func:`afpsim.proxies.column_clearance`, against
  ``head.wrist_min_clearance_m`` / ``head.ram_min_clearance_m``.

Pure and vectorised over the samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from afpsim.kinematics import T_mandrel_tcp
from afpsim.machine import Machine
from afpsim.mandrel import SDuct
from afpsim.proxies import ClearanceModel, clearance_model, column_clearance, column_up, tool_clearance, wrist_centres

FloatArray = NDArray[np.float64]

ROLLER = "roller"
"""Name of the roller in the transit clearance (the other bodies are named as in the MJCF)."""


@dataclass(frozen=True)
class PartEnvelope:
    """The analytic part for clearance checks: circles of the sections, the swept radius, the body proxies.

    Attributes:
        centre: Section centres in M [m], ``(K, 3)``.
        tangent: Unit centreline tangents (section normals), ``(K, 3)``.
        radius: Section radii [m], ``(K,)``.
        swept_radius: Largest distance of the surface from the rotation axis (x of M) [m].
        duct: The part.
        model: The head and arm proxies of the machine against it (built from
            the machine on each check when None: pass ``machine`` to :meth:`of`).
    """

    centre: FloatArray
    tangent: FloatArray
    radius: FloatArray
    swept_radius: float
    duct: SDuct
    model: ClearanceModel | None = None

    @classmethod
    def of(cls, duct: SDuct, sections: int = 400, machine: Machine | None = None) -> PartEnvelope:
        s = np.linspace(0.0, duct.length_m, sections)
        c = duct.centreline(s)
        dz = np.gradient(c[:, 2], s)
        t = np.stack([np.ones_like(s), np.zeros_like(s), dz], axis=1)
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        r = duct.radius(s)
        model = clearance_model(machine, duct) if machine is not None else None
        return cls(c, t, r, float(np.max(np.hypot(c[:, 1], c[:, 2]) + r)), duct, model)

    def proxies(self, machine: Machine) -> ClearanceModel:
        """The head and arm proxies (:func:`afpsim.proxies.clearance_model`)."""
        return self.model if self.model is not None else clearance_model(machine, self.duct)

    def distance(self, p_mandrel: FloatArray) -> FloatArray:
        """Distance of points ``(n, 3)`` in M from the part's surface [m], negative inside, ``(n,)``.

        The nearest section circle; beyond the ends, the distance to the end rim.
        """
        rel = p_mandrel[:, None, :] - self.centre[None]  # (n, K, 3)
        a = np.einsum("nki,ki->nk", rel, self.tangent)
        rho = np.linalg.norm(rel - a[..., None] * self.tangent[None], axis=-1)
        d = np.hypot(a, rho - self.radius[None])
        k = np.argmin(d, axis=1)
        n = np.arange(len(k))
        inside = (rho[n, k] < self.radius[k]) & (np.abs(a[n, k]) < 1e-2)
        out: FloatArray = np.where(inside, -d[n, k], d[n, k])
        return out

    def distance_screen(self, p_mandrel: FloatArray) -> FloatArray:
        """:meth:`distance` from matrix products, for screening many points ``(n, 3)`` [m], ``(n,)``.

        The same figure up to rounding (the squared distance from the section
        centre is expanded, about 1e-15 m^2 off); a few times faster on large
        batches. For ranking candidates only: a decision is :meth:`distance`'s.
        """
        c, t, r = self.centre, self.tangent, self.radius
        a = p_mandrel @ t.T - np.einsum("ki,ki->k", c, t)[None]  # (n, K)
        rel2 = (
            np.einsum("ni,ni->n", p_mandrel, p_mandrel)[:, None] - 2.0 * (p_mandrel @ c.T) + np.einsum("ki,ki->k", c, c)
        )
        rho = np.sqrt(np.maximum(rel2 - a * a, 0.0))
        d = np.hypot(a, rho - r[None])
        k = np.argmin(d, axis=1)
        n = np.arange(len(k))
        inside = (rho[n, k] < r[k]) & (np.abs(a[n, k]) < 1e-2)
        out: FloatArray = np.where(inside, -d[n, k], d[n, k])
        return out


def roller_centres(machine: Machine, q: FloatArray) -> FloatArray:
    """Roller centres in M [m], ``(n, 3)``: the roller radius out from the nip along -z_T."""
    T = T_mandrel_tcp(machine, q)
    out: FloatArray = T[:, :3, 3] - machine.tool.roller_radius * T[:, :3, 2]
    return out


def roller_reach(machine: Machine) -> float:
    """Radius of the sphere round the roller centre that holds the roller [m]."""
    return math.hypot(machine.tool.roller_radius, 0.5 * machine.tool.roller_width)


@dataclass(frozen=True)
class MoveClearance:
    """Least clearance of every body over a joint move, and each body's minimum.

    Attributes:
        bodies: Body names: the roller, the tool-rigid bodies, the column.
        clearance_m: Least clearance of each body over the move's samples [m], ``(B,)``.
        minimum_m: Each body's minimum [m], ``(B,)``: ``part.clearance_m`` for
            the roller, ``head.*_min_clearance_m`` for the others.
    """

    bodies: tuple[str, ...]
    clearance_m: FloatArray
    minimum_m: FloatArray

    @property
    def margin_m(self) -> float:
        """Least excess of a body's clearance over its minimum [m]: clear when >= 0."""
        return float(np.min(self.clearance_m - self.minimum_m))

    @property
    def clear(self) -> bool:
        return self.margin_m >= 0.0

    @property
    def least(self) -> tuple[str, float]:
        """The body nearest the part and its clearance [m]."""
        b = int(np.argmin(self.clearance_m))
        return self.bodies[b], float(self.clearance_m[b])

    @property
    def critical(self) -> str:
        """The body with the least margin over its own minimum."""
        return self.bodies[int(np.argmin(self.clearance_m - self.minimum_m))]

    @staticmethod
    def worst(moves: list[MoveClearance]) -> MoveClearance:
        """Body by body, the least clearance over several legs."""
        return MoveClearance(moves[0].bodies, np.min([m.clearance_m for m in moves], axis=0), moves[0].minimum_m)


def pose_clearance(machine: Machine, envelope: PartEnvelope, q: FloatArray, roller_min: float) -> MoveClearance:
    """Clearance of every body at joint vectors ``(K, 7)``: ``clearance_m`` is ``(B, K)`` here [m].

    The roller sphere against the section circles; the tool-rigid bodies and
    the column (at each sample's mandrel angle) against the part and its axle
    stubs (:mod:`afpsim.proxies`). Vectorised over the samples.
    """
    model = envelope.proxies(machine)
    T = T_mandrel_tcp(machine, q)
    roller = envelope.distance(roller_centres(machine, q)) - roller_reach(machine)
    tool = tool_clearance(model, T, stride=1)
    column = column_clearance(model, wrist_centres(machine, T), column_up(machine, q[:, 0]))
    bodies = (ROLLER, *(b.name for b in model.tool_bodies), *(b.name for b in model.column_bodies))
    minimum = np.array([roller_min, *(b.min_clearance for b in model.tool_bodies + model.column_bodies)])
    return MoveClearance(bodies, np.vstack([roller[None], tool, column]), minimum)
