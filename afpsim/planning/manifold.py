"""Closed-form inverse kinematics and the parameterized self-motion manifold.

The cell has one redundant degree of freedom. Taking the mandrel angle
``psi = q1`` as the natural coordinate of the self-motion (the paper's method),
every other joint follows in closed form for a tool pose ``T_mandrel_tcp``:

1. ``T_1_tcp(psi) = R_MB^T RotX(psi) Trans(0, 0, -a0) T_mandrel_tcp``: turning the
   part turns the pose about the mandrel axis as seen from the fixed gantry base
   (frame 1); Table 1's a0 (a part mounted off-axis) only shifts the pose's
   position by -a0 along z_M before it turns.
2. The wrist centre lies ``length`` behind the nip along z_T; the three
   prismatic axes are fixed directions in frame 1, so ``x, y, z`` are the
   solution of one constant 3x3 linear system.
3. The wrist rotation ``R_4_7 = RotZ(theta5) RotY(-theta6) RotZ(theta7)`` (Table 1's
   alphas 0, +90, -90 deg) gives theta6 = atan2(+-sqrt(r02^2 + r12^2), r22) and
   theta5, theta7 by atan2: two wrist branches b = +1 / -1 (theta6 and its flip,
   theta5 and theta7 shifted by pi) and, for wrist3's +-260 deg range, the
   theta7 + 2 pi k alternatives, k in {-1, 0, 1}.

Every entry of ``T_1_tcp(psi)`` is affine in (1, cos psi, sin psi), so the whole
course's manifold over N poses x M mandrel angles is one (N, 8, 3) x (3, M)
product followed by a few element-wise atan2 -- no numerical iteration.

Slots: a solution is addressed by (branch index bi, wrap k), bi = 0 for b = +1,
1 for b = -1, k + 1 in 0..2; ``N_SLOTS = 6`` slots in the order (bi, k).
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from afpsim.errors import MachineFileError
from afpsim.intervals import true_runs, wrap_angle
from afpsim.kinematics import R_MANDREL_BASE, T_base_frames
from afpsim.machine import Machine, per_machine
from afpsim.planning.blocks import over_row_blocks

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

WRAPS: tuple[int, ...] = (-1, 0, 1)
"""theta7 alternatives theta7 + 2 pi k considered for every branch."""
N_SLOTS = 2 * len(WRAPS)
TWO_PI = 2.0 * math.pi

# Entries of R_4_7 the closed form needs, with the sign they enter atan2 with:
# rows -r02, -r12, r22, r20, -r21 so that theta5 = atan2(row1, row0),
# theta6 = atan2(hypot(row0, row1), row2), theta7 = atan2(row4, row3).
_R_ENTRIES = ((0, 2, -1.0), (1, 2, -1.0), (2, 2, 1.0), (2, 0, 1.0), (2, 1, -1.0))


def _rot_x_basis() -> FloatArray:
    """RotX(psi) = P[0] + P[1] cos(psi) + P[2] sin(psi), shape ``(3, 3, 3)``."""
    P = np.zeros((3, 3, 3))
    P[0, 0, 0] = 1.0
    P[1, 1, 1] = P[1, 2, 2] = 1.0
    P[2, 1, 2], P[2, 2, 1] = -1.0, 1.0
    return P


def _flip(angle: FloatArray) -> FloatArray:
    """angle + pi wrapped to [-pi, pi) for angles already in [-pi, pi]."""
    out: FloatArray = angle - np.copysign(math.pi, angle)
    return out


def _feasible_into(
    psi: FloatArray,
    gantry: FloatArray,
    wrist: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    out: BoolArray,
    theta6_offset: float = 0.0,
) -> None:
    """Write slot feasibility ``(N_SLOTS, n, M)`` of a block of poses into ``out``.

    ``psi`` is ``(M,)`` or ``(n, M)``; ``gantry`` and ``wrist`` are ``(3, n, M)``;
    ``theta6_offset`` is wrist2's D-H theta offset [rad] (theta6 = offset + q6).
    """
    ok = np.ones(gantry.shape[1:], dtype=bool)
    if psi.min() < lo[0] or psi.max() > hi[0]:
        ok &= (psi >= lo[0]) & (psi <= hi[0])
    for i in range(3):
        g = gantry[i]
        ok &= g >= lo[1 + i]
        ok &= g <= hi[1 + i]
    w1, w2, w3 = wrist
    # branch b = -1 has wrist1, wrist3 shifted by pi and theta6 negated (q6 -> -q6 - 2 offset):
    # compare wrist2 against the mirrored limits instead of negating the plane
    limits2 = ((lo[5], hi[5]), (-hi[5] - 2.0 * theta6_offset, -lo[5] - 2.0 * theta6_offset))
    for bi, (a1, a3) in enumerate(((w1, w3), (_flip(w1), _flip(w3)))):
        ok_b = ok & (a1 >= lo[4])
        ok_b &= a1 <= hi[4]
        ok_b &= w2 >= limits2[bi][0]
        ok_b &= w2 <= limits2[bi][1]
        for ki, k in enumerate(WRAPS):
            dst = out[bi * len(WRAPS) + ki]
            lo7, hi7 = lo[6] - TWO_PI * k, hi[6] - TWO_PI * k
            if lo7 <= -math.pi and hi7 >= math.pi:
                dst[...] = ok_b
                continue
            np.greater_equal(a3, lo7, out=dst)
            dst &= a3 <= hi7
            dst &= ok_b


@dataclass(frozen=True)
class IKSolutions:
    """All closed-form solutions over a grid of N poses x M mandrel angles.

    Stored joint-major, ``(joint, N, M)``, so that every joint is one
    contiguous plane; branch b = -1 and the wrist3 wraps are derived from b = +1.

    Attributes:
        psi: Mandrel angles [rad], ``(M,)`` shared by all poses or ``(N, M)``.
        gantry: Joints x, y, z [m], ``(3, N, M)``.
        wrist: Joints wrist1, wrist2, wrist3 of branch b = +1 [rad], ``(3, N, M)``,
            each in [-pi, pi].
        sin_theta6: |sin(theta6)|, the distance to the wrist singularity, ``(N, M)``.
        lower, upper: Joint limits ``(7,)`` [rad or m].
        theta6_offset: Wrist2's D-H theta offset [rad]: theta6 = offset + q6, so
            the other branch's wrist2 is -q6 - 2 offset.
    """

    psi: FloatArray
    gantry: FloatArray
    wrist: FloatArray
    sin_theta6: FloatArray
    lower: FloatArray
    upper: FloatArray
    theta6_offset: float = 0.0

    def take(self, idx: ArrayLike | slice) -> IKSolutions:
        """The solutions of a subset (or slice) of the poses."""
        if isinstance(idx, slice):
            psi = self.psi if np.ndim(self.psi) == 1 else self.psi[idx]
            return replace(
                self, psi=psi, gantry=self.gantry[:, idx], wrist=self.wrist[:, idx], sin_theta6=self.sin_theta6[idx]
            )
        i = np.asarray(idx)
        psi = self.psi if np.ndim(self.psi) == 1 else self.psi[i]
        return replace(self, psi=psi, gantry=self.gantry[:, i], wrist=self.wrist[:, i], sin_theta6=self.sin_theta6[i])

    @property
    def psi_grid(self) -> FloatArray:
        """Mandrel angle of every grid point, ``(N, M)`` [rad]."""
        return np.broadcast_to(self.psi, self.sin_theta6.shape)

    def branch_wrist(self) -> FloatArray:
        """Wrist joints of both branches, ``(2, 3, N, M)``, each in [-pi, pi]."""
        w = np.empty((2,) + self.wrist.shape)
        w[0] = self.wrist
        w[1, 0] = _flip(self.wrist[0])
        w[1, 1] = wrap_angle(-self.wrist[1] - 2.0 * self.theta6_offset) if self.theta6_offset else -self.wrist[1]
        w[1, 2] = _flip(self.wrist[2])
        return w

    def slot_q(self) -> FloatArray:
        """Joint vectors of every slot, ``(N, M, N_SLOTS, 7)`` (memory heavy: for small grids)."""
        w = np.moveaxis(self.branch_wrist(), (0, 1), (2, 3))  # (N, M, 2, 3)
        N, M = self.sin_theta6.shape
        q = np.empty((N, M, N_SLOTS, 7))
        q[..., 0] = self.psi_grid[..., None]
        q[..., 1:4] = np.moveaxis(self.gantry, 0, -1)[:, :, None, :]
        for bi in range(2):
            for ki, k in enumerate(WRAPS):
                s = bi * len(WRAPS) + ki
                q[:, :, s, 4:7] = w[:, :, bi]
                q[:, :, s, 6] += TWO_PI * k
        return q

    def feasible(self) -> BoolArray:
        """Joint-limit feasibility of every slot, ``(N_SLOTS, N, M)``."""
        out = np.empty((N_SLOTS,) + self.sin_theta6.shape, dtype=bool)
        _feasible_into(self.psi, self.gantry, self.wrist, self.lower, self.upper, out, self.theta6_offset)
        return out


def feasible_intervals(psi: FloatArray, mask: BoolArray) -> list[tuple[float, float]]:
    """Contiguous feasible stretches of a sampled periodic grid.

    Args:
        psi: ``(M,)`` increasing grid over one period [rad].
        mask: ``(M,)`` feasibility at each sample.

    Returns:
        ``[(psi_start, psi_end), ...]`` of the runs of True samples; a run
        that wraps round the end of the grid is reported once, its end beyond
        the last sample (``psi_end > psi[-1]``).
    """
    m = np.asarray(mask, dtype=bool)
    if m.all():
        return [(float(psi[0]), float(psi[-1]))]
    if not m.any():
        return []
    shift = int(np.argmin(m))  # start scanning at an infeasible sample
    rolled = np.roll(m, -shift)
    step = float(psi[1] - psi[0]) if len(psi) > 1 else 0.0
    period = step * len(psi)
    idx = (np.arange(len(m)) + shift) % len(m)
    runs = []
    for a, b in true_runs(rolled):
        start, end = float(psi[idx[a]]), float(psi[idx[b]])
        if end < start:
            end += period
        runs.append((start, end))
    return sorted(runs)


class ClosedFormIK:
    """Closed-form IK of Table 1's cell at given mandrel angles.

    Built once from the machine (the same file the FK reads); the constants are
    taken from the FK itself so the two cannot drift apart.

    Raises:
        MachineFileError: if the machine is not Table 1's structure (prismatic
            joints 2-4 followed by a spherical wrist with alphas 0, +90, -90 deg).
    """

    def __init__(self, machine: Machine) -> None:
        j = machine.joints
        spherical = (
            abs(j[4].alpha_prev) < 1e-12
            and abs(j[5].alpha_prev - math.pi / 2) < 1e-12
            and abs(j[6].alpha_prev + math.pi / 2) < 1e-12
            and all(abs(j[i].a_prev) < 1e-12 for i in (4, 5, 6))
            and all(abs(j[i].d) < 1e-12 for i in (5, 6))
            and abs(j[0].alpha_prev) < 1e-12
        )
        if not spherical:
            raise MachineFileError(
                "closed-form IK needs Table 1's structure: alpha0 = 0 and a spherical wrist "
                "(alpha 0, +90, -90 deg, a = 0, d6 = d7 = 0)"
            )
        self.machine = machine
        home = np.zeros(7)
        frames = T_base_frames(machine, home)
        self._R_1_4 = frames[2, :3, :3]
        self._p0_wc = frames[5, :3, 3]
        steps = np.zeros((3, 7))
        steps[np.arange(3), np.arange(1, 4)] = 1.0
        cols = T_base_frames(machine, steps)[:, 5, :3, 3] - self._p0_wc
        if not np.linalg.matrix_rank(cols, tol=1e-9) == 3:
            raise MachineFileError(
                f"machine file {machine.source}: the axes of joints x, y, z are not independent "
                "(alpha_prev_deg / theta_deg of joints 2-4); allowed: three independent linear axes as in Table 1"
            )
        self._A_inv = np.linalg.inv(cols.T)
        self._R_tool_flange = machine.tool.R_flange_tool.T
        self._length = machine.tool.length
        self._a0 = j[0].a_prev
        self._theta_offset = np.array([j[i].theta for i in (4, 5, 6)])
        self.lower = machine.lower
        self.upper = machine.upper

    def coefficients(self, T_mandrel_tcp: ArrayLike) -> FloatArray:
        """Per-pose coefficients of (1, cos psi, sin psi), shape ``(N, 8, 3)``.

        Rows 0-2: the gantry joints x, y, z [m]; rows 3-7: the R_4_7 entries
        -r02, -r12, r22, r20, -r21.
        """
        T = np.asarray(T_mandrel_tcp, dtype=float).reshape(-1, 4, 4)
        R_MT = T[:, :3, :3]
        p_M_wc = T[:, :3, 3] - self._length * R_MT[:, :, 2]
        p_M_wc[:, 2] -= self._a0  # from M's origin to the foot of the rotation axis
        P = _rot_x_basis()
        # wrist centre in frame 1 per basis term (R_MB^T P_k p), then to joint values (matmuls: the same
        # numbers as the 3-operand einsum, 5x faster)
        Pp = np.matmul(p_M_wc[:, None, None, :], np.transpose(P, (0, 2, 1))[None])[:, :, 0, :]  # (N, terms, 3)
        B = Pp @ R_MANDREL_BASE  # (N, 3 terms, 3 coords)
        g = (B @ self._A_inv.T).transpose(0, 2, 1).copy()
        g[:, :, 0] -= self._A_inv @ self._p0_wc
        # R_4_7 = R_4_1 R_MB^T P_k R_MT R_T7 per term
        left = self._R_1_4.T @ R_MANDREL_BASE.T
        right = np.einsum("nij,jk->nik", R_MT, self._R_tool_flange)  # (not @: that rounds differently)
        R_terms = np.matmul(left, np.matmul(P[None], right[:, None]))  # (N, 3 terms, 3, 3)
        r = np.stack([sign * R_terms[:, :, a, b] for a, b, sign in _R_ENTRIES], axis=1)  # (N, 5, 3)
        return np.concatenate([g, r], axis=1)

    def solve(self, T_mandrel_tcp: ArrayLike, psi: ArrayLike) -> IKSolutions:
        """All solutions for N poses at M mandrel angles each.

        Args:
            T_mandrel_tcp: Desired tool poses in M, ``(N, 4, 4)`` [m].
            psi: Mandrel angles [rad], ``(M,)`` shared by all poses or ``(N, M)``.

        Returns:
            :class:`IKSolutions` on the (N, M) grid.
        """
        return self.solve_coefficients(self.coefficients(T_mandrel_tcp), psi)

    def solve_coefficients(self, C: FloatArray, psi: ArrayLike) -> IKSolutions:
        """:meth:`solve` for poses given by their :meth:`coefficients` ``(N, 8, 3)`` (computed once, solved often)."""
        psi = np.asarray(psi, dtype=float)
        shape = (C.shape[0], psi.shape[-1])
        if psi.ndim == 2 and psi.shape[0] != C.shape[0]:
            raise ValueError(f"psi has {psi.shape[0]} rows for {C.shape[0]} poses")
        gantry, wrist, s6 = np.empty((3,) + shape), np.empty((3,) + shape), np.empty(shape)
        self._solve_block(C, psi, gantry, wrist, s6)
        return IKSolutions(psi, gantry, wrist, s6, self.lower, self.upper, float(self._theta_offset[1]))

    def manifold(self, T_mandrel_tcp: ArrayLike, psi: ArrayLike) -> tuple[IKSolutions, BoolArray]:
        """The whole self-motion manifold of a course and its feasibility.

        The same numbers as ``solve`` followed by ``feasible``, computed in
        blocks of poses small enough for every temporary to stay in cache, on
        every core (numpy releases the GIL inside its loops).

        Args:
            T_mandrel_tcp: ``(N, 4, 4)`` poses in M.
            psi: ``(M,)`` mandrel angle grid [rad].

        Returns:
            ``(solutions, feasible)`` with ``feasible`` of shape ``(N_SLOTS, N, M)``.
        """
        C = self.coefficients(T_mandrel_tcp)
        psi = np.asarray(psi, dtype=float)
        if psi.ndim != 1:
            raise ValueError("manifold() takes one psi grid (M,) shared by all poses")
        N, M = C.shape[0], psi.size
        gantry, wrist, s6 = np.empty((3, N, M)), np.empty((3, N, M)), np.empty((N, M))
        feasible = np.empty((N_SLOTS, N, M), dtype=bool)

        def block(a: int, b: int) -> None:
            self._solve_block(C[a:b], psi, gantry[:, a:b], wrist[:, a:b], s6[a:b])
            _feasible_into(
                psi,
                gantry[:, a:b],
                wrist[:, a:b],
                self.lower,
                self.upper,
                feasible[:, a:b],
                float(self._theta_offset[1]),
            )

        over_row_blocks(N, M, block)
        return IKSolutions(psi, gantry, wrist, s6, self.lower, self.upper, float(self._theta_offset[1])), feasible

    def _solve_block(
        self, C: FloatArray, psi: FloatArray, gantry: FloatArray, wrist: FloatArray, s6: FloatArray
    ) -> None:
        """Closed form for n poses into ``gantry``/``wrist`` ``(3, n, M)`` and ``s6`` ``(n, M)``."""
        n = C.shape[0]
        Ct = np.ascontiguousarray(np.moveaxis(C, 1, 0))  # (8, n, 3)
        if psi.ndim == 1:
            basis = np.stack([np.ones_like(psi), np.cos(psi), np.sin(psi)])  # (3, M)
            E = (Ct.reshape(-1, 3) @ basis).reshape(8, n, psi.size)  # one GEMM for the block
        else:
            basis = np.stack([np.ones_like(psi), np.cos(psi), np.sin(psi)], axis=1)  # (n, 3, M)
            E = np.einsum("enk,nkm->enm", Ct, basis)
        gantry[...] = E[:3]
        np.multiply(E[3], E[3], out=s6)
        s6 += E[4] * E[4]
        np.sqrt(s6, out=s6)
        np.arctan2(E[4], E[3], out=wrist[0])
        np.arctan2(s6, E[5], out=wrist[1])
        np.arctan2(E[7], E[6], out=wrist[2])
        for i in range(3):
            if self._theta_offset[i] != 0.0:
                wrist[i] = wrap_angle(wrist[i] - self._theta_offset[i])

    def solve_slot(self, T_mandrel_tcp: ArrayLike, psi: ArrayLike, branch: ArrayLike, q7_near: ArrayLike) -> FloatArray:
        """One solution per pose: given psi, branch index and the wrist3 value to stay near.

        Args:
            T_mandrel_tcp: ``(N, 4, 4)`` poses in M.
            psi: ``(N,)`` mandrel angles [rad] (any real value; the mandrel
                joint takes it as given, so continuous winding is kept).
            branch: ``(N,)`` branch index, 0 for b = +1, 1 for b = -1.
            q7_near: ``(N,)`` wrist3 values [rad]; the returned wrist3 is the
                theta7 + 2 pi k alternative closest to it.

        Returns:
            Joint vectors ``(N, 7)``.
        """
        psi = np.asarray(psi, dtype=float)
        sol = self.solve(T_mandrel_tcp, psi[:, None])
        w = sol.branch_wrist()[..., 0]  # (2, 3, N)
        bi = np.asarray(branch, dtype=int)
        idx = np.arange(len(psi))
        q = np.empty((len(psi), 7))
        q[:, 0] = psi
        q[:, 1:4] = sol.gantry[..., 0].T
        q[:, 4] = w[bi, 0, idx]
        q[:, 5] = w[bi, 1, idx]
        base = w[bi, 2, idx]
        near = np.asarray(q7_near, dtype=float)
        q[:, 6] = base + TWO_PI * np.round((near - base) / TWO_PI)
        return q


_IK: dict[Hashable, tuple[Machine, ClosedFormIK]] = {}
"""The closed forms of the last few machines, by identity (a batch plans many courses on one cell)."""


def closed_form(machine: Machine) -> ClosedFormIK:
    """The :class:`ClosedFormIK` of ``machine``, built once per machine object."""
    return per_machine(_IK, machine, None, lambda: ClosedFormIK(machine))
