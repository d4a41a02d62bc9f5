"""The head check's patches: the tool-rigid bodies' samples grouped for lower bounds of their distance.

:func:`afpsim.proxies.tool_clearance` measures a patch's centre and bounds
each of its samples from below by that distance less the sample's offset from
the centre (the distance from the part is 1-Lipschitz); only the samples whose
bound is low enough are measured (:func:`place_rows` puts them at their poses).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from afpsim.clearance import ClearanceBody

FloatArray = NDArray[np.float64]

PATCH_CELLS = 2.0
"""Patch size of the head check in sample spacings."""


@dataclass(frozen=True)
class ToolPatches:
    """The tool bodies' samples grouped in patches (the head check's lower bounds), built once per model.

    Attributes:
        owner: Body of every patch, ``(P,)``.
        centres: Patch centres in T [m], ``(P, 3)``.
        radii: Largest distance of a patch's samples from its centre [m], ``(P,)``.
        points: Every patch's samples one after the other (body by body) [m], ``(K, 3)``.
        start: First sample of every patch in ``points``, ``(P,)``.
        size: Samples of every patch, ``(P,)``.
        patch: Patch of every sample, ``(K,)``.
        offset: Distance of every sample from its patch's centre [m], ``(K,)``.
        body_start: First sample of every body in ``points``, ``(B,)``.
    """

    owner: NDArray[np.int64]
    centres: FloatArray
    radii: FloatArray
    points: FloatArray
    start: NDArray[np.int64]
    size: NDArray[np.int64]
    patch: NDArray[np.int64]
    offset: FloatArray
    body_start: NDArray[np.int64]


def tool_patches(bodies: tuple[ClearanceBody, ...]) -> ToolPatches:
    """Patches of :data:`PATCH_CELLS` sample spacings of every body's samples."""
    owner, centres, radii, groups, offsets = [], [], [], [], []
    for b, body in enumerate(bodies):
        cell = np.floor(body.points / (PATCH_CELLS * max(body.spacing, 1e-9))).astype(np.int64)
        _, patch = np.unique(cell, axis=0, return_inverse=True)
        patch = patch.reshape(-1)
        for k in range(int(patch.max()) + 1):
            pts = body.points[patch == k]
            c = pts.mean(axis=0)
            owner.append(b)
            centres.append(c)
            offsets.append(np.linalg.norm(pts - c, axis=1))
            radii.append(float(offsets[-1].max()))
            groups.append(pts)
    size = np.array([g.shape[0] for g in groups], dtype=np.int64)
    start = np.concatenate([[0], np.cumsum(size)[:-1]]).astype(np.int64)
    owners = np.array(owner, dtype=np.int64)
    return ToolPatches(
        owners,
        np.array(centres),
        np.array(radii),
        np.concatenate(groups),
        start,
        size,
        np.repeat(np.arange(size.size), size),
        np.concatenate(offsets),
        start[np.searchsorted(owners, np.arange(len(bodies)))],
    )


def frame_rows(T: FloatArray) -> FloatArray:
    """The top three rows of frames ``(n, 4, 4)`` as ``(3, 4, n)``: every entry's values over the frames."""
    out: FloatArray = np.ascontiguousarray(T[:, :3, :].transpose(1, 2, 0))
    return out


def place_rows(rows: FloatArray, r: NDArray[np.int64], p: FloatArray) -> FloatArray:
    """Points ``p (m, 3)`` of the frames ``r`` of :func:`frame_rows`' ``rows`` written in M: ``R p + t`` [m]."""
    out = np.empty_like(p)
    px, py, pz = p[:, 0], p[:, 1], p[:, 2]
    for i in range(3):
        row = rows[i]
        v = row[0][r] * px
        v += row[1][r] * py
        v += row[2][r] * pz
        v += row[3][r]
        out[:, i] = v
    return out
