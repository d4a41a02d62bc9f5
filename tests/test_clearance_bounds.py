"""The head check's and the column's shortcuts: a distance lower bound, and the same minima as measuring everything."""

from __future__ import annotations

import dataclasses

import numpy as np

from afpsim.clearance import part_distance, part_distance_bound, points_near_part
from afpsim.config import Config
from afpsim.machine import Machine
from afpsim.mandrel import SDuct
from afpsim.paths import course_for
from afpsim.planning.planner import course_poses
from afpsim.proxies import (
    ClearanceModel,
    clearance_model,
    column_up,
    solid_distance,
    tool_clearance,
    wrist_centres,
)
from afpsim.proxies import column_clearance as fast_column_clearance


def test_the_compiled_distances_are_the_vectorised_ones(machine: Machine, duct: SDuct) -> None:
    """part_distance / part_distance_bound (compiled) against the vectorised reference, with and without the
    axle stubs: points near the part, beyond both end caps, round the stubs and far off, on the default duct
    and one with a wider face."""
    import distance_reference as ref

    rng = np.random.default_rng(11)
    L = duct.length_m
    axle = clearance_model(machine, duct).axle
    for d in (duct, dataclasses.replace(duct, face_radius_m=1.6 * duct.face_radius_m)):
        p = np.concatenate(
            [
                points_near_part(d, 20_000, rng, reach=0.05),
                points_near_part(d, 5_000, rng, reach=0.4),
                rng.uniform([-0.5 * L - 0.3, -0.6, -0.6], [-0.5 * L, 0.6, 0.6], size=(3_000, 3)),  # beyond x = -L/2
                rng.uniform([0.5 * L, -0.6, -0.6], [0.5 * L + 0.3, 0.6, 0.6], size=(3_000, 3)),  # beyond x = +L/2
                rng.uniform([-1.0, -0.1, -0.1], [1.0, 0.1, 0.1], size=(3_000, 3)),  # round the axle
                rng.uniform(-2.0, 2.0, size=(3_000, 3)),
            ]
        ).reshape(-1, 100, 3)  # (..., 3) in, (...) out
        for fast_f, slow_f in ((part_distance, ref.part_distance), (part_distance_bound, ref.part_distance_bound)):
            for with_axle in (False, True):
                fast = fast_f(d, p, axle) if with_axle else fast_f(d, p)
                slow = slow_f(d, p)
                if with_axle:
                    slow = np.minimum(slow, ref.axle_distance(axle, p))
                assert fast.shape == slow.shape == p.shape[:-1]
                np.testing.assert_allclose(fast, slow, rtol=0.0, atol=1e-15)
                assert (slow < 0.0).any() and (slow > 0.5).any()


def test_distance_bound_is_below_the_distance_and_within_a_millimetre_near_the_part(duct: SDuct) -> None:
    rng = np.random.default_rng(4)
    near = points_near_part(duct, 20_000, rng, reach=0.05)
    box = rng.uniform([-1.2, -1.0, -1.0], [1.2, 1.0, 1.0], size=(20_000, 3))
    for p in (near, points_near_part(duct, 20_000, rng, reach=0.3), box):
        assert np.all(part_distance_bound(duct, p) <= part_distance(duct, p))
    gap = part_distance(duct, near) - part_distance_bound(duct, near)
    assert np.median(gap) < 1e-3
    # also below the distance from the union of the balls round the centreline (what the bound rests on),
    # brute force over stations 0.3 mm apart, capped by the end planes
    s = np.linspace(0.0, duct.length_m, 4001)
    p = box[:2000]
    balls = np.linalg.norm(p[:, None, :] - duct.centreline(s)[None], axis=-1) - duct.radius(s)[None]
    beyond = np.maximum(-(p[:, 0] + 0.5 * duct.length_m), p[:, 0] - 0.5 * duct.length_m)
    assert np.all(part_distance_bound(duct, p) <= np.maximum(balls.min(axis=1), beyond) + 1e-12)


def _column_every_sample(model: ClearanceModel, wc: np.ndarray, up: np.ndarray) -> np.ndarray:
    """The column clearance with every sample inside the cylinder measured (the plain definition)."""
    wc, up = np.broadcast_arrays(wc, up)
    out = []
    for body in model.column_bodies:
        t = body.points[:, 2]
        p = wc[..., None, :] + t[:, None] * up[..., None, :]
        r_yz = np.hypot(p[..., 1], p[..., 2] - model.axis_z)
        d = r_yz - model.r_bound
        near = d < body.soft_clearance + body.radius + body.spacing
        d[near] = solid_distance(model, p[near])
        out.append(d.min(axis=-1) - body.radius)
    return np.stack(out)


def test_column_clearance_equals_measuring_every_sample(cfg: Config, machine: Machine, duct: SDuct) -> None:
    model = clearance_model(machine, duct)
    T = course_poses(course_for(cfg))
    wc = wrist_centres(machine, T[::9])
    up = column_up(machine, np.linspace(-np.pi, np.pi, 120, endpoint=False))
    grid = fast_column_clearance(model, wc[:, None], up[None])
    np.testing.assert_allclose(grid, _column_every_sample(model, wc[:, None], up[None]), rtol=0.0, atol=1e-15)
    assert (grid < 0.0).any() and (grid > 0.2).any()  # the grid has collisions and clear nodes both
    psi = np.random.default_rng(2).uniform(-np.pi, np.pi, T.shape[0])
    path = wrist_centres(machine, T), column_up(machine, psi)
    np.testing.assert_allclose(
        fast_column_clearance(model, *path), _column_every_sample(model, *path), rtol=0.0, atol=1e-15
    )


def test_head_check_minimum_is_the_exact_one_and_exact_below_the_soft_threshold(
    cfg: Config, machine: Machine, duct: SDuct
) -> None:
    """``minimum=True`` against ``exact=True``, with soft thresholds raised so that some poses are below them."""
    model = clearance_model(machine, duct)
    bodies = tuple(
        dataclasses.replace(b, soft_clearance=s)
        for b, s in zip(model.tool_bodies, (0.015, 0.11, 0.3, 0.4), strict=True)
    )
    model = dataclasses.replace(model, tool_bodies=bodies)
    T = course_poses(course_for(cfg))
    fast = tool_clearance(model, T, minimum=True)
    exact = tool_clearance(model, T, exact=True)
    np.testing.assert_allclose(fast.min(axis=1), exact.min(axis=1), rtol=0.0, atol=1e-15)
    assert np.all(fast >= exact - 1e-15)  # an upper bound everywhere
    idx = np.arange(0, T.shape[0], 5)  # the measured poses (between them both interpolate)
    soft = np.array([b.soft_clearance for b in bodies])[:, None]
    below = exact[:, idx] < soft
    assert below.sum(axis=1).min() > 0 and (~below).any()  # every body is below its threshold somewhere
    np.testing.assert_allclose(fast[:, idx][below], exact[:, idx][below], rtol=0.0, atol=1e-15)
