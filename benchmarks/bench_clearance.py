"""Machine-part clearance (issue 13): its cost in the planner and its accuracy, measured in one run.

    python benchmarks/bench_clearance.py [--repeat 5] [--verify N] [--suite]

1. Plan time of the default course with the clearance (``plan.clearance =
   lazy``, the default) and without it (``off``), interleaved, best and median
   of ``--repeat`` runs each; target: with <= 1.5 x without.
2. ``--verify N``: the distance function against trimesh's signed distance on
   the default mesh at 10k random points within 0.2 m of the part (target:
   within the mesh chordal error + 0.1 mm), and the planner's body proxies
   against MuJoCo's ``mj_geomDistance`` between each robot geom and the
   mandrel's collision slabs and axle stubs at N random configurations whose
   head is within 0.2 m of the part (boxes: agreement within the slabs'
   tolerance and the sampling error, the slabs' contact margin added back;
   capsule and sphere proxies of cylinders and boxes, and the round-ended
   axles of the planner against MuJoCo's flat-ended ones: never above
   MuJoCo's distance).
3. ``--suite``: every course of the benchmark suite planned (lazy clearance)
   and simulated: the smallest clearance of every body and the unplanned
   contacts MuJoCo saw.

The machine is shared: timings are under whatever load it has; the two
variants run interleaved so they see the same load.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

import mujoco
import numpy as np

from afpsim.clearance import part_distance, points_near_part
from afpsim.config import Config, PlanConfig
from afpsim.contracts import HEAD_BODY_GEOM, HOUSING_GEOMS, MANDREL_BODY, NOSE_GEOM, SLAB_PREFIX
from afpsim.machine import machine_for
from afpsim.mandrel import SDuct
from afpsim.planning.manifold import ClosedFormIK
from afpsim.planning.planner import plan_course
from afpsim.proxies import clearance_model, column_clearance, column_up, tool_clearance, wrist_centres


def timing(repeat: int) -> None:
    cfgs = {mode: Config(plan=PlanConfig(clearance=mode)) for mode in ("off", "lazy")}
    for cfg in cfgs.values():
        plan_course(cfg)
    times: dict[str, list[float]] = {mode: [] for mode in cfgs}
    check: dict[str, float] = {}
    for _ in range(repeat):
        for mode, cfg in cfgs.items():
            t0 = time.perf_counter()
            plan = plan_course(cfg)
            times[mode].append(time.perf_counter() - t0)
            check[mode] = plan.report["timings"].get("clearance_s", 0.0)
    best = {m: min(t) for m, t in times.items()}
    med = {m: statistics.median(t) for m, t in times.items()}
    print("plan time, default course (s):   best    median   clearance share of the last run")
    for mode in cfgs:
        print(f"  clearance {mode:5s}            {best[mode]:.3f}   {med[mode]:.3f}    {check[mode]:.3f}")
    ratio = best["lazy"] / best["off"]
    print(f"  with / without (best): {ratio:.2f} x (target <= 1.5: {'met' if ratio <= 1.5 else 'NOT met'})")


def verify_points(cfg: Config, duct: SDuct, rng: np.random.Generator) -> None:
    import trimesh

    p = points_near_part(duct, 10_000, rng)
    mesh = duct.mesh(cfg.mandrel.chordal_error_m)
    t0 = time.perf_counter()
    d = part_distance(duct, p)
    t_fn = time.perf_counter() - t0
    err = np.abs(d + trimesh.proximity.signed_distance(mesh, p))  # trimesh: positive inside
    bound = (cfg.mandrel.chordal_error_m + 1e-4) * 1e3
    print(
        f"distance function vs trimesh, 10k points within 0.2 m: max {err.max() * 1e3:.3f} mm, "
        f"p99 {np.quantile(err, 0.99) * 1e3:.3f} mm (bound {bound:.3f} mm); {t_fn / p.shape[0] * 1e6:.1f} us/point"
    )


def _random_configuration(machine, ik: ClosedFormIK, duct: SDuct, rng: np.random.Generator):
    """A tool pose 0..0.2 m off the part along its normal, tool axis into it, a random mandrel angle."""
    s, phi = rng.uniform(0.05, duct.length_m - 0.05), rng.uniform(-np.pi, np.pi)
    n = duct.normal(s, phi)
    xs = duct.tangents(s, phi)[0]
    xs /= np.linalg.norm(xs)
    a = rng.uniform(-np.pi, np.pi)
    x = np.cos(a) * xs + np.sin(a) * np.cross(n, xs)
    z = -n
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = duct.point(s, phi) + rng.uniform(0.0, 0.2) * n
    psi = rng.uniform(-np.pi, np.pi)
    q = ik.solve(T[None], np.array([psi])).slot_q()[0, 0, 0]
    return T, q


def verify_mujoco(cfg: Config, n: int, rng: np.random.Generator) -> None:
    from afpsim.scene import build_model

    machine = machine_for(cfg)
    model, assets = build_model(cfg, machine)
    data = mujoco.MjData(model)
    duct = assets.duct
    cm = clearance_model(machine, duct)
    ik = ClosedFormIK(machine)
    mandrel = model.body(MANDREL_BODY).id
    # the slabs and the axle stubs: what turns with the part and collides
    slabs = [g for g in range(model.ngeom) if model.geom_bodyid[g] == mandrel and model.geom_conaffinity[g]]
    names = (NOSE_GEOM, HEAD_BODY_GEOM, "wrist3_housing", "wrist2_housing", HOUSING_GEOMS[0], HOUSING_GEOMS[3])
    geoms = [model.geom(name).id for name in names]
    margin = cfg.sim.contact_margin_m
    diffs: dict[tuple[str, str], list[float]] = {(name, kind): [] for name in names for kind in ("slab", "axle")}
    fromto = np.zeros(6)
    kept = 0
    while kept < n:
        T, q = _random_configuration(machine, ik, duct, rng)
        data.qpos[:7] = q
        data.qpos[7] = 0.0
        mujoco.mj_forward(model, data)
        mine = np.concatenate(
            [
                tool_clearance(cm, T[None], stride=1, exact=True)[:, 0],
                column_clearance(cm, wrist_centres(machine, T[None]), column_up(machine, q[:1]))[:, 0],
            ]
        )
        if mine[:2].min() > 0.2:
            continue
        kept += 1
        for name, g, c in zip(names, geoms, mine, strict=True):
            dists = [mujoco.mj_geomDistance(model, data, g, s, 0.3, fromto) for s in slabs]
            k = int(np.argmin(dists))
            mujoco.mj_geomDistance(model, data, g, slabs[k], 0.3, fromto)
            witness = data.xmat[mandrel].reshape(3, 3).T @ (fromto[3:] - data.xpos[mandrel])
            # the slabs' walls sit the contact margin inside the surface; their end caps and the axles do not
            kind = "slab" if model.geom(slabs[k]).name.startswith(SLAB_PREFIX) else "axle"
            on_wall = kind == "slab" and abs(witness[0]) < 0.5 * duct.length_m - 1e-6
            true = dists[k] - (margin if on_wall else 0.0)
            if dists[k] < 0.3 and c < 0.25:
                diffs[name, kind].append(c - true)
    spacing = {b.name: b.spacing for b in cm.tool_bodies}
    print(
        f"body proxies vs mj_geomDistance (slabs, margin {margin * 1e3:g} mm added back), {n} configurations "
        f"with the head within 0.2 m:"
    )
    for (name, kind), values in diffs.items():
        d = np.array(values) * 1e3
        if d.size == 0:
            continue
        exact = name in names[:2] and kind == "slab"
        note = f"|diff| bound {_bound(assets, spacing[name]):.3f} mm" if exact else "proxy contains the geom: <= 0"
        print(
            f"  {name:15s} nearest {kind}  n={d.size:5d}  planner - MuJoCo: min {d.min():8.3f}  "
            f"max {d.max():8.3f} mm  p99 |diff| {np.quantile(np.abs(d), 0.99):.3f} mm  ({note})"
        )


def _bound(assets, spacing: float) -> float:
    """Agreement expected of a sampled box [mm]: the slabs' tolerance and the sampling error on the smallest radius."""
    r_min = min(assets.duct.throat_radius_m, assets.duct.face_radius_m)
    return (assets.slabs.tolerance_m + spacing**2 / (8.0 * r_min)) * 1e3


def suite_check() -> None:
    from afpsim.app.bench import suite
    from afpsim.scene import build_model
    from afpsim.sim.simulate import sim_metrics, simulate

    base = Config()
    print("bench suite, lazy clearance, simulated:")
    for case in suite(base):
        cfg = case.config(base)
        try:
            plan = plan_course(cfg)
        except Exception as exc:  # an infeasible course is a result here
            print(f"  {case.name:30s} not planned: {exc}")
            continue
        machine = machine_for(cfg)
        model, assets = build_model(cfg, machine)
        m = sim_metrics(simulate(model, machine, plan.trajectory, cfg, duct=assets.duct))
        c = plan.report["clearance"]
        print(
            f"  {case.name:30s} min clearance {c['min_clearance_mm']:6.1f} mm ({c['body']}, s = {c['s_m']:.3f} m), "
            f"below minimum {c['below_minimum']}, unplanned contacts {m['unplanned_contacts']['count']}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--verify", type=int, default=0, metavar="N")
    parser.add_argument("--suite", action="store_true")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    if args.repeat:
        timing(args.repeat)
    if args.verify:
        cfg = Config()
        rng = np.random.default_rng(0)
        verify_points(cfg, SDuct.from_config(cfg.mandrel), rng)
        verify_mujoco(cfg, args.verify, rng)
    if args.suite:
        suite_check()


if __name__ == "__main__":
    main()
