"""Kinematics: forward kinematics against yourdfpy, inverse kinematics against scipy.

Sections (``--only`` picks some):

- ``fk``: for the bundled Panda and example-robot-data's Panda, UR5 and TIAGo (when
  installed), the default link's pose: yourdfpy's ``update_cfg(q)`` +
  ``get_transform(link)`` one configuration at a time against ``Robot.fk`` on a batch
  and on one configuration per call, once per qgmm backend; the speed-up is yourdfpy's
  time per configuration over qgmm's batched one; the largest entry-wise difference of
  the 4x4 transforms over 50 of the configurations is shown. Then
  ``Robot.sample_reachable`` (uniform joints + FK, in chunks) of 10^6 samples.
- ``ik``: ``Robot.ik`` (8 starts per target, default tolerances 1e-6 m / 1e-4°, and the
  experiments' 2 mm / 2°) on 1, 8 and 1000 reachable targets, a drag frame (8 targets
  moved a little, ``q0`` = the last solution) and 8 targets out of reach, against
  ``scipy.optimize.least_squares`` (bounded trust region, one start: the nearest
  seed) target by target. The solver is numpy on both backends (one column).

    python benchmarks/bench_kinematics.py --out benchmarks/results/kinematics.md
    python benchmarks/bench_kinematics.py --only fk --backend numba
"""

from __future__ import annotations

import sys
import time
import warnings
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path

import numpy as np
from common import (
    base_parser,
    fmt_n,
    fmt_time,
    load1,
    markdown_table,
    median_time,
    on_backends,
    ratio,
    run_sections,
)

from qgmm import quaternion as Q
from qgmm.assets import default_robot
from qgmm.robot import Robot

SECTIONS = ("fk", "ik")


def robots(quick: bool) -> list[tuple[str, Path]]:
    out = [("bundled Panda", default_robot())]
    try:
        root = Path(str(distribution("example-robot-data").locate_file(
            "cmeel.prefix/share/example-robot-data/robots")))
    except PackageNotFoundError:
        return out
    out += [("Panda + fingers (example-robot-data)", root / "panda_description/urdf/panda.urdf"),
            ("UR5 (example-robot-data)", root / "ur_description/urdf/ur5_robot.urdf"),
            ("TIAGo (example-robot-data)", root / "tiago_description/robots/tiago.urdf")]
    return [(name, path) for name, path in out[:2 if quick else 4] if path.is_file()]


def load_robot(path: Path) -> Robot:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Robot.from_urdf(path, load_meshes=False)


def section_fk(args, names) -> str:
    reps = args.repeats or (2 if args.quick else 5)
    m, n = (20, 2000) if args.quick else (300, 100_000)
    rows = []
    for name, path in robots(args.quick):
        robot = load_robot(path)
        link = robot.default_link
        few, many = robot.random_configurations(m, rng=0), robot.random_configurations(n, rng=1)

        def yourdfpy_loop(robot=robot, few=few, link=link):
            for q in few:
                robot.urdf.update_cfg(q)
                robot.urdf.get_transform(link)

        def ours(robot=robot, few=few, many=many, link=link):
            batched = median_time(lambda: robot.fk(many, link), reps).median / n
            one = median_time(lambda: [robot.fk(q, link) for q in few], reps).median / m
            return batched, one

        t = on_backends(names, ours)
        peer = median_time(yourdfpy_loop, reps).median / m
        T = robot.fk_matrices(few[:50], link)
        worst = 0.0
        for i, q in enumerate(few[:50]):
            robot.urdf.update_cfg(q)
            worst = max(worst, float(np.abs(robot.urdf.get_transform(link) - T[i]).max()))
        rows.append([name, robot.n_joints, link, fmt_time(peer),
                     *(fmt_time(t[b][0]) for b in names), *(fmt_time(t[b][1]) for b in names),
                     *(f"{peer / t[b][0]:,.0f}x" for b in names), f"{worst:.1e}",
                     f"{load1():.1f}"])
        print(rows[-1], file=sys.stderr, flush=True)
    table = markdown_table(
        ["robot", "joints", "link", "yourdfpy / config", *(f"batched {b}" for b in names),
         *(f"one call {b}" for b in names), *(f"speed-up {b} (batched)" for b in names),
         "max abs diff", "load"], rows)
    robot = load_robot(default_robot())
    size = 20_000 if args.quick else 1_000_000

    def sample():
        t0 = time.perf_counter()
        robot.sample_reachable(size, rng=0)
        return time.perf_counter() - t0

    s = on_backends(names, lambda: min(sample() for _ in range(1 if args.quick else 2)))
    return (f"### Forward kinematics per configuration: yourdfpy over {m} one at a time, qgmm "
            f"batched over {fmt_n(n)}, median of {reps}\n\n" + table
            + f"\n`Robot.sample_reachable({fmt_n(size)})` on the bundled Panda: "
            + ", ".join(f"{b} {fmt_time(s[b])}" for b in names) + f" (load {load1():.1f}).\n")


def scipy_ik(robot: Robot, p: np.ndarray, q: np.ndarray, pos_tol: float, ang_tol: float
             ) -> float:
    """Solve each target with least_squares from the nearest seed; the success rate."""
    from scipy.optimize import least_squares

    bank = robot._seed_bank(robot.default_link)
    lo, hi = robot.joint_limits.T
    starts = bank.joints[bank.nearest(p, q, 1)[:, 0]]
    ok = 0
    for i in range(len(p)):
        def residual(x, i=i):
            pi, qi = robot.fk(x)
            return np.concatenate([p[i] - pi, bank.length * Q.log_map(qi, q[i])])

        sol = least_squares(residual, np.clip(starts[i], lo, hi), bounds=(lo, hi),
                            xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=400)
        pi, qi = robot.fk(sol.x)
        ok += np.linalg.norm(pi - p[i]) <= pos_tol and np.degrees(Q.angle(qi, q[i])) <= ang_tol
    return ok / len(p)


def ik_rows(name: str, robot: Robot, reps: int, quick: bool) -> list[list[object]]:
    rows = []
    robot.ik(np.zeros(3), [1.0, 0, 0, 0])  # builds the seed bank (cached on the robot)
    loose = {"position_tol": 2e-3, "angle_tol": 2.0}
    for m, tol, kw in ((1, "1e-6 m, 1e-4°", {}), (8, "1e-6 m, 1e-4°", {}),
                       (1000, "1e-6 m, 1e-4°", {}), (1000, "2 mm, 2°", loose)):
        p, q = robot.fk(robot.random_configurations(m, rng=m))
        res = robot.ik(p, q, random_state=0, **kw)
        t = median_time(lambda p=p, q=q, kw=kw: robot.ik(p, q, random_state=0, **kw),
                        reps if m > 8 else 5 * reps)
        k = min(m, 8 if quick else 10)
        tols = (kw.get("position_tol", 1e-6), kw.get("angle_tol", 1e-4))
        t0 = time.perf_counter()
        ok = scipy_ik(robot, p[:k], q[:k], *tols)
        peer = (time.perf_counter() - t0) / k
        rows.append([name, f"{m} reachable", tol, fmt_time(t.median), fmt_time(t.median / m),
                     f"{res.success.mean():.1%}", f"{fmt_time(peer)} ({ok:.0%} of {k})",
                     ratio(t.median / m, peer), f"{t.load:.1f}"])
    last = robot.random_configurations(8, rng=3)
    moved = np.clip(last + np.random.default_rng(4).normal(scale=0.004, size=last.shape),
                    *robot.joint_limits.T)
    p1, r1 = robot.fk(moved)
    res = robot.ik(p1, r1, q0=last, random_state=0)
    t = median_time(lambda: robot.ik(p1, r1, q0=last, random_state=0), 5 * reps)
    rows.append([name, "8, drag frame (q0 = last)", "1e-6 m, 1e-4°", fmt_time(t.median),
                 fmt_time(t.median / 8), f"{res.success.mean():.1%}", "", "", f"{t.load:.1f}"])
    pr, rr = robot.fk(robot.random_configurations(4, rng=9))
    base = robot.fk(np.zeros(robot.n_joints), robot._path(robot.default_link)[0].child)[0]
    reach = np.linalg.norm(robot.sample_reachable(4096, rng=0).positions - base, axis=1).max()
    direction = (pr - base) / np.linalg.norm(pr - base, axis=1, keepdims=True)
    far = np.vstack([base + 5 * reach * direction, base + (reach + 0.1) * direction])
    rot = np.vstack([rr, rr])
    res = robot.ik(far, rot, random_state=0)
    t = median_time(lambda: robot.ik(far, rot, random_state=0), reps)
    rows.append([name, "8 out of reach (4 far, 4 just outside)", "1e-6 m, 1e-4°",
                 fmt_time(t.median), fmt_time(t.median / 8), f"{res.success.mean():.1%}", "",
                 "", f"{t.load:.1f}"])
    return rows


def section_ik(args, names) -> str:
    reps = args.repeats or (2 if args.quick else 5)
    rows = []
    for name, path in robots(args.quick)[:1] + robots(args.quick)[2:3]:  # Panda, UR5
        rows += ik_rows(name, load_robot(path), reps, args.quick)
        print(rows[-1], file=sys.stderr, flush=True)
    return ("### Inverse kinematics, 8 starts per target; peer: scipy least_squares from the "
            "nearest seed, one target at a time\n\n" + markdown_table(
                ["robot", "targets", "tolerance", "per call", "per target", "success",
                 "scipy per target (success)", "qgmm / scipy", "load"], rows))


def main() -> None:
    parser = base_parser(__doc__.splitlines()[0], backends=True, sections=SECTIONS)
    args = parser.parse_args()
    notes = ("\nThe speed-up and the ratios compare runs in this process on the same "
             "configurations or targets; 'load' = 1-minute load average (2 cores).\n")
    run_sections(args, "Kinematics: FK vs yourdfpy, IK vs scipy",
                 {s: globals()[f"section_{s}"] for s in SECTIONS}, notes)


if __name__ == "__main__":
    main()
