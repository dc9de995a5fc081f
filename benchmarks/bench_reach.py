"""Grasps and reach: grasp sampling, reachable_grasps, reach-model queries, base placement.

Sections (``--only`` picks some), each row next to a peer measured in this process on the
same data (ratio = row / peer):

- ``grasps``: ``reachable_grasps`` (a 16-component reach model of the bundled Panda, an
  8-component grasp model of the bundled mug, object poses moving along a path as in a
  drag) against ``score_samples`` of as many poses under the reach model; ``product``
  and ``transform`` of the models; ``antipodal_grasps`` on the bundled meshes; IK of the
  mug's grasps at three object poses against FK of as many configurations.
- ``reach``: a ``ReachModel`` of the bundled Panda (fitted, or read with ``--model``):
  ``probability`` per pose against its FK mixture's ``score_samples``; ``place_base``
  of 800 grasps (three objects on a table) on a 2 m x 2 m region with IK verification
  against ``Robot.ik`` of the 800 grasps from one base; over ``--scenes`` random scenes,
  how often it returns a verified base where a brute-force IK grid finds one.

Model evaluations run once per qgmm backend (a column each); IK is numpy on both.

    python benchmarks/bench_reach.py --out benchmarks/results/reach.md
    python benchmarks/bench_reach.py --only reach --model /tmp/panda.reach.json --scenes 20
"""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path

import numpy as np
from common import (
    base_parser,
    fmt_time,
    load1,
    markdown_table,
    median_time,
    on_backends,
    ratio,
    run_sections,
)

from qgmm import QGMM, Space, place_base, product, reachable_grasps
from qgmm import quaternion as Q
from qgmm.assets import asset_path, default_robot, object_grasps, object_mesh
from qgmm.data import load_poses
from qgmm.grasps import antipodal_grasps
from qgmm.placement import to_base, world_grasps
from qgmm.reach import reach_threshold
from qgmm.reach_model import ReachModel, haar_quaternions
from qgmm.robot import Robot

POSE = Space(position=3, orientation="quaternion")
SECTIONS = ("grasps", "reach")


def _row(rows, names, what, fn, peer_what, peer, reps, run_on=None):
    """One row: ``fn`` on each backend of ``run_on`` (default ``names``) against ``peer``
    (on the first backend), in this process."""
    t = on_backends(run_on or names, lambda: median_time(fn, reps).median)
    p = on_backends(names[:1], lambda: median_time(peer, reps).median)[names[0]]
    rows.append([what, *(fmt_time(t[b]) if b in t else "" for b in names), peer_what,
                 fmt_time(p), *(ratio(t[b], p) if b in t else "" for b in names),
                 f"{load1():.1f}"])
    print(rows[-1], file=sys.stderr, flush=True)


def section_grasps(args, names) -> str:
    quick, reps = args.quick, args.repeats or (3 if args.quick else 10)
    reach_X = load_poses(asset_path("datasets/panda_reachable.npz")).to_array(POSE)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reach = QGMM(POSE, 16, random_state=0, max_iter=10 if quick else 100).fit(
            reach_X[:5000 if quick else 50_000])
        grasp = QGMM(POSE, 8, random_state=0, max_iter=20 if quick else 200).fit(
            load_poses(object_grasps("mug")).to_array(POSE))
    tau = reach_threshold(reach, 0.01)
    s = np.linspace(0.0, 1.0, 64)
    path = np.column_stack([0.3 + 0.4 * s, 0.3 * np.sin(3 * s), 0.2 + 0.0 * s])
    yaw = Q.from_rotvec(np.column_stack([np.zeros(64), np.zeros(64), 2.0 * s]))
    step = {"i": 0}

    def next_pose():
        step["i"] = (step["i"] + 1) % 64
        return path[step["i"]], yaw[step["i"]]

    rows: list[list[object]] = []
    for n in [500] if quick else [500, 2000]:
        _row(rows, names, f"reachable_grasps, n_samples={n}",
             lambda n=n: reachable_grasps(reach, grasp, *next_pose(), n_samples=n,
                                          threshold=tau, random_state=0),
             f"score_samples of {n} poses", lambda n=n: reach.score_samples(reach_X[:n]), reps)
    _row(rows, names, "product(grasp K=8, reach K=16)", lambda: product(grasp, reach),
         "score_samples of 1000 poses", lambda: reach.score_samples(reach_X[:1000]), reps)
    _row(rows, names, "grasp.transform(r, t), K=8",
         lambda: grasp.transform(*next_pose()[::-1]),
         "score_samples of 1000 poses", lambda: reach.score_samples(reach_X[:1000]), reps)
    n = 50 if quick else 200
    for name, gripper in (("box", "panda"), ("mug", "panda"), ("mug", "robotiq-2f-85")):
        t0 = time.perf_counter()
        antipodal_grasps(object_mesh(name), n, random_state=0, gripper=gripper)
        rows.append([f"antipodal_grasps({name}, {n}, gripper={gripper!r})",
                     fmt_time(time.perf_counter() - t0), *[""] * (2 * len(names) + 1),
                     f"{load1():.1f}"])
    robot = Robot.from_urdf(default_robot(), load_meshes=False)
    g = load_poses(object_grasps("mug"))
    P, R = g.positions[:n], g.quaternions[:n]
    robot.ik(P[:5], R[:5])  # builds the seed bank once
    for where, p, q in (("in front", [0.5, 0.0, 0.2], [1.0, 0, 0, 0]),
                        ("to the side, high", [0.2, 0.6, 0.5], Q.from_rotvec([0, 0, 1.0])),
                        ("1.2 m away", [1.2, 0.0, 0.3], [1.0, 0, 0, 0])):
        tp, tq = P @ Q.to_matrix(np.asarray(q)).T + p, Q.multiply(q, R)
        res = robot.ik(tp, tq, n_starts=4, random_state=0, position_tol=2e-3, angle_tol=2.0)
        configs = robot.random_configurations(n, 0)
        _row(rows, names, f"IK of {n} mug grasps, 4 starts, object {where} "
             f"({res.success.mean():.0%} reached)",
             lambda tp=tp, tq=tq: robot.ik(tp, tq, n_starts=4, random_state=0,
                                           position_tol=2e-3, angle_tol=2.0),
             f"FK of {n} configurations", lambda c=configs: robot.fk(c), max(2, reps // 5),
             run_on=names[:1])
    return ("### Grasps: reachable_grasps and its parts, grasp sampling, IK per object pose\n\n"
            + markdown_table(["what", *names, "peer", "peer time",
                              *(f"{b} / peer" for b in names), "load"], rows))


def _scene(rng: np.random.Generator, n_grasps: int) -> np.ndarray:
    """``(n_grasps, 7)`` world grasps of the three bundled objects on a table at 3 poses."""
    parts = []
    per = -(-n_grasps // 3)
    for name in ("box", "mug", "bottle"):
        G = load_poses(object_grasps(name)).to_array(POSE)
        G = G[rng.choice(len(G), per, replace=len(G) < per)]
        yaw = rng.uniform(-np.pi, np.pi)
        pose = [rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4), rng.uniform(0.3, 0.8),
                np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        parts.append(world_grasps(G, pose))
    return np.concatenate(parts)[:n_grasps]


def section_reach(args, names) -> str:
    quick, reps = args.quick, args.repeats or (2 if args.quick else 3)
    robot = Robot.from_urdf(default_robot(), load_meshes=False)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    if args.model and Path(args.model).exists():
        model = ReachModel.load(args.model)
        note = f"read from {args.model}"
    else:
        sizes = dict(n_samples=5000, n_candidates=1500, n_components=8, fk_components=6) \
            if quick else dict(n_samples=20_000, n_candidates=8000, n_components=32)
        model = ReachModel.fit(robot, random_state=0, **sizes)
        note = f"fitted in {time.perf_counter() - t0:.0f} s ({sizes})"
        if args.model:
            model.save(args.model)
    rows: list[list[object]] = []
    n = 20_000 if quick else 200_000
    lo, hi = (np.asarray(b) for b in model.meta["box"])
    X = np.column_stack([lo + (hi - lo) * rng.random((n, 3)), haar_quaternions(n, rng)])
    _row(rows, names, f"ReachModel.probability of {n} poses",
         lambda: model.probability(X[:, :3], X[:, 3:]), "its FK mixture's score_samples",
         lambda: model.fk.score_samples(X), reps)
    W = _scene(rng, 800)
    region = (-1.0, 1.0, -1.0, 1.0)
    res = place_base(model, W, None, region, robot)
    tol = model.meta["tolerance"]
    Wb = to_base(W, res.base if res.base is not None else np.zeros(3), 0.0)
    _row(rows, names, f"place_base, 800 grasps, {res.xs.size}x{res.ys.size}x{res.yaws.size} "
         f"grid ({'verified' if res.verified else 'not verified'}, {res.n_ik} IK targets)",
         lambda: place_base(model, W, None, region, robot), "IK of the 800 grasps, one base",
         lambda: robot.ik(Wb[:, :3], Wb[:, 3:], n_starts=4, random_state=0,
                          position_tol=tol[0], angle_tol=tol[1]), reps)
    works = found = 0
    coarse, n_yaw = (0.5, 6) if quick else (0.4, 8)
    scenes = args.scenes or (1 if quick else 4)
    for s in range(scenes):
        W = _scene(np.random.default_rng([s, 3]), 800)
        sub = W[np.linspace(0, len(W) - 1, 16).round().astype(int)]
        xs = np.arange(region[0], region[1] + 1e-9, coarse)
        bases = [[x, y, k * 2 * np.pi / n_yaw] for y in xs for x in xs for k in range(n_yaw)]
        T = np.concatenate([to_base(sub, b, 0.0) for b in bases])
        ok = robot.ik(T[:, :3], T[:, 3:], n_starts=4, random_state=s, position_tol=tol[0],
                      angle_tol=tol[1]).success
        r = place_base(model, W, None, region, robot, random_state=s)
        works += bool(np.any(ok))
        found += bool(np.any(ok) and r.verified)
    return (f"### Reach model of the Panda (`{model.meta['link']}`, tolerance {tol}, {note}; "
            f"held-out accuracy {model.quality['accuracy']:.3f}, ECE "
            f"{model.quality['ece']:.3f}, {model.size_bytes()} bytes)\n\n"
            + markdown_table(["what", *names, "peer", "peer time",
                              *(f"{b} / peer" for b in names), "load"], rows)
            + f"\nA verified base was found in {found} of the {works} scenes (of {scenes}) "
            f"where a brute-force IK grid ({coarse} m, {n_yaw} headings, 16 grasps) finds "
            "one.\n")


def main() -> None:
    parser = base_parser(__doc__.splitlines()[0], backends=True, sections=SECTIONS)
    parser.add_argument("--model", default=None, help="a Panda reach model file to reuse "
                        "(written there after fitting if it does not exist)")
    parser.add_argument("--scenes", type=int, default=None, help="brute-force scenes")
    args = parser.parse_args()
    notes = ("\nRatios compare a row with its peer in this process on the same data; "
             "'load' = 1-minute load average after the row (2 cores).\n")
    run_sections(args, "Grasps and reach: sampling, reachable_grasps, base placement",
                 {s: globals()[f"section_{s}"] for s in SECTIONS}, notes)


if __name__ == "__main__":
    main()
