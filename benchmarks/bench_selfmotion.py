"""The figures of issue 14's items 1-4 (README, "Self-motion: closed form vs numerical"), measured in one run.

    python benchmarks/bench_selfmotion.py [--poses 0 532] [--seeds 16]

1. The numerical self-motion trace against the closed form on the given course
   samples: max deviation per joint, share per slot, time per point of each
   method (side by side, same process), stops by reason.
2. Topology: components per pose along the default course, Table 1's mandrel
   and the continuous one.
3. a0 = 0.1 m: FK/IK round trip on 10 000 random q, MuJoCo agreement on 1000,
   the default course planned.

The machine may be shared: the times are indicative, the ratios less so.
"""

from __future__ import annotations

import argparse
import dataclasses

import mujoco
import numpy as np

from afpsim import kinematics as kin
from afpsim.config import Config
from afpsim.files import jsonable
from afpsim.machine import Machine, machine_for
from afpsim.paths import course_for
from afpsim.planning.manifold import N_SLOTS, ClosedFormIK
from afpsim.planning.numerical_ik import TraceSettings
from afpsim.planning.planner import course_poses, plan_course, pose_manifold, psi_grid
from afpsim.planning.selfmotion import compare_self_motion
from afpsim.planning.topology import component_counts
from afpsim.scene import build_model


def self_motion(cfg: Config, machine: Machine, poses: list[int], seeds: int) -> None:
    course = course_for(cfg)
    T = course_poses(course)
    grid = psi_grid(cfg.plan.psi_samples)
    for k in poses:
        _, feasible = pose_manifold(cfg, machine, T[k : k + 1])
        out = jsonable(
            compare_self_motion(machine, T[k], grid, feasible, TraceSettings(seeds=seeds)).summary(
                k, float(course.arc_length[k])
            )
        )
        dev = ", ".join(f"{n} {v:.1e}" for n, v in out["max_deviation"].items())
        share = ", ".join(
            f"{s['branch']} k={s['wrap']:+d} {s['found_samples']}/{s['feasible_samples']}"
            for s in out["branch_share"]
            if s["feasible_samples"]
        )
        t = out["time_per_point"]
        print(f"pose {k} (s = {course.arc_length[k]:.3f} m): {out['numerical_points']} numerical points")
        print(f"  max deviation: {dev}")
        print(f"  found/feasible per slot: {share}")
        print(
            f"  time per point: closed form {t['closed_form_s'] * 1e6:.3f} us, "
            f"numerical {t['numerical_s'] * 1e3:.3f} ms "
            f"({out['iterations_per_point']:.2f} iterations), cold start {t['numerical_cold_start_s'] * 1e3:.2f} ms, "
            f"ratio {t['ratio_numerical_to_closed_form']:.0f}x"
        )
        print(f"  stops: {', '.join(f'{r} {n}' for r, n in out['stops_by_reason'].items() if n)}")


def topology(cfg: Config, machine: Machine) -> None:
    course = course_for(cfg)
    sol, feasible = pose_manifold(cfg, machine, course_poses(course))
    for periodic in (False, True):
        counts = component_counts(sol, feasible, periodic)
        hist = {int(c): int(n) for c, n in enumerate(np.bincount(counts)) if n}
        name = "continuous mandrel" if periodic else "Table 1 mandrel (+-180 deg)"
        print(f"components per pose, {name}: {counts.min()}..{counts.max()}, poses per count {hist}")


def offset_a0(cfg: Config, machine: Machine, a0: float = 0.1) -> None:
    m = dataclasses.replace(machine, joints=(dataclasses.replace(machine.joints[0], a_prev=a0), *machine.joints[1:]))
    q = np.random.default_rng(21).uniform(m.lower, m.upper, (10_000, 7))
    T = kin.T_mandrel_tcp(m, q)
    slots = ClosedFormIK(m).solve(T, q[:, :1]).slot_q()[:, 0]
    joint = np.abs(slots - q[:, None]).max(axis=-1).min(axis=1).max()
    dp, da = kin.pose_error(kin.T_mandrel_tcp(m, slots.reshape(-1, 7)), np.repeat(T, N_SLOTS, axis=0))
    print(f"a0 = {a0} m: round trip on 10k q: joints {joint:.1e}, pose {dp.max():.1e} m / {da.max():.1e} rad")
    model, _ = build_model(cfg, m)
    data = mujoco.MjData(model)
    site, body = model.site("tcp").id, model.body("mandrel").id
    worst = np.zeros(2)
    for qi in q[:1000]:
        data.qpos[:7] = qi
        mujoco.mj_kinematics(model, data)
        T_wm, T_wt = np.eye(4), np.eye(4)
        T_wm[:3, :3], T_wm[:3, 3] = data.xmat[body].reshape(3, 3), data.xpos[body]
        T_wt[:3, :3], T_wt[:3, 3] = data.site_xmat[site].reshape(3, 3), data.site_xpos[site]
        err = kin.pose_error(kin.invert_transform(T_wm) @ T_wt, kin.T_mandrel_tcp(m, qi))
        worst = np.maximum(worst, np.array(err, dtype=float))
    print(f"  MuJoCo agreement on 1000 q: {worst[0]:.1e} m / {worst[1]:.1e} rad")
    r = plan_course(cfg, m).report
    print(
        f"  default course planned: pose error {r['max_pos_err_mm']:.1e} mm / {r['max_ang_err_deg']:.1e} deg, "
        f"lay-up {r['layup_time_s']:.3f} s, route {r['route_branch']}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, nargs="+", default=[0, 532])
    parser.add_argument("--seeds", type=int, default=TraceSettings().seeds)
    args = parser.parse_args()
    cfg = Config()
    machine = machine_for(cfg)
    self_motion(cfg, machine, args.poses, args.seeds)
    topology(cfg, machine)
    offset_a0(cfg, machine)


if __name__ == "__main__":
    main()
