"""The field's reachability protocol: calibrated reach models against capability maps.

For the bundled Panda (its real joint limits: joint 7 turns +-166 deg, not a
full turn) and arms from example-robot-data (UR5, 6-DoF; xArm7, 7-DoF), hand
poses uniform in a box around the robot (the bounding box of the FK positions
padded by 5 cm) x uniform SO(3) are labelled by the robot's IK (``Robot.ik``,
4 starts, within the joint limits) at RM4D's tolerance (25 mm / 25 deg) and at
2 mm / 2 deg. Every method is built from the same FK samples (uniform joint
vectors, one seeded stream per robot):

- **ReachModel** (:mod:`qgmm.reach_model`): two QGMMs (IK-labelled reachable and
  unreachable candidates), an FK-pose QGMM, a logistic stack and isotonic
  calibration; one model per tolerance (the calibration is the tolerance's).
  It also uses ``candidates`` IK labels of its own candidate distribution.
- **FK density, isotonic**: the FK-pose QGMM's log-density alone, calibrated
  by the same isotonic step (the density-threshold approach, calibrated).
- **Capability map** (Zacharias et al. 2007) and **RM4D-style 4-D map**
  (Rudorfer et al. 2024), from the FK samples (and from ``map_factor`` times
  as many, a second row each: FK samples are cheap).
- **Nearest FK sample** (distance threshold tuned for accuracy on labelled
  tuning candidates) and **max radius** (within the largest shoulder distance).

Measured on the test poses: accuracy, precision, recall, false-positive rate
(at P > 0.5 or the map's own rule), ROC-AUC of the score, build time (FK + IK
labels + fits), model size in bytes and query time per pose (batched, one
thread). Then the **grasp protocol** on the same robots: bundled objects at
random poses around each robot (half upright, half tilted, some out of
reach), their grasps labelled by IK at 2 mm / 2 deg: fraction MAE of
``reachable_grasps`` (calibrated default call), expected calibration error of
the per-grasp ``P(reachable)``, within-pose and pooled ROC-AUC, and how often
the IK-verified best grasp is found where IK reaches some sampled grasp (the
default call, whose best grasp is a draw of the grasp model, and the call with
the sampled grasps as ``candidates``). Last, the label noise of the ground truth:
the first test poses labelled again by IK with many more starts.
"""

from __future__ import annotations

import time
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path

import numpy as np

from .. import quaternion as quat
from ..space import Space
from .common import Reporter, Result, Table

NAME = "reachability"
SPACE = Space(position=3, orientation="quaternion")
TOLERANCES = ((0.025, 25.0), (0.002, 2.0))
IK_STARTS = 4
#: IK starts of the re-labelling that measures the label noise of the 4-start labels.
RELABEL_STARTS = 32
IK_CHUNK = 4096
#: Robots: name -> (example-robot-data path or None for the bundled Panda, link or None).
ROBOTS = {"panda": (None, None), "ur5": ("ur_description/urdf/ur5_robot.urdf", None),
          "xarm7": ("xarm_description/urdf/xarm7.urdf", None),
          "ur3": ("ur_description/urdf/ur3_robot.urdf", None)}


def _maps():
    from .reach_maps import CapabilityMap, Map4D

    return (
        (lambda X: CapabilityMap(X, 0.05, 100), "capability map (5 cm, 100 dirs)"),
        (lambda X: CapabilityMap(X, 0.10, 50), "capability map (10 cm, 50 dirs)"),
        (lambda X: Map4D(X, 0.05, 36), "RM4D-style 4-D map (5 cm, 5 deg)"),
        (lambda X: Map4D(X, 0.10, 18), "RM4D-style 4-D map (10 cm, 10 deg)"),
    )


def settings(quick: bool) -> dict:
    """The protocol's sizes (``test`` poses per robot: ``--samples``)."""
    if quick:
        return {"robots": ["panda", "ur3"], "fk": 5000, "candidates": 2000, "test": 1000,
                "tune": 500, "components": 8, "fk_components": 6, "map_factor": 4,
                "grasp_poses": 8, "grasps": 30, "mc_samples": 300, "relabel": 100, "seed": 0}
    return {"robots": ["panda", "ur5", "xarm7"], "fk": 50_000, "candidates": 40_000,
            "test": 20_000, "tune": 4000, "components": 32, "fk_components": 16,
            "map_factor": 20, "grasp_poses": 60, "grasps": 100, "mc_samples": 1000,
            "relabel": 1000, "seed": 0}


def load_robot(name: str):
    """The robot of ``ROBOTS[name]`` (meshes not loaded)."""
    from ..assets import default_robot
    from ..robot import Robot

    rel, _ = ROBOTS[name]
    if rel is None:
        return Robot.from_urdf(default_robot(), load_meshes=False)
    try:
        root = Path(str(distribution("example-robot-data").locate_file(
            "cmeel.prefix/share/example-robot-data/robots")))
    except PackageNotFoundError:
        raise RuntimeError("the reachability experiment needs example-robot-data "
                           "(pip install example-robot-data)") from None
    return Robot.from_urdf(root / rel, load_meshes=False)


def label(robot, X: np.ndarray, tol: tuple[float, float], seed: int, report=None,
          what: str = "") -> np.ndarray:
    """IK labels ``(N,)`` of poses ``X (N, 7)`` within ``tol = (m, deg)``."""
    t0 = time.perf_counter()

    def progress(done: int, total: int) -> None:
        if report is not None and total > IK_CHUNK:
            report(f"  IK {what}: {done}/{total} ({time.perf_counter() - t0:.0f} s)")

    res = robot.ik(X[:, :3], X[:, 3:], n_starts=IK_STARTS, random_state=seed,
                   position_tol=tol[0], angle_tol=tol[1], chunk_size=IK_CHUNK,
                   callback=progress)
    return np.asarray(res.success, dtype=bool)


def _timed_query(fn, X: np.ndarray) -> tuple[np.ndarray, float]:
    fn(X[:64])  # warm caches / compiled paths
    t0 = time.perf_counter()
    s = fn(X)
    return np.asarray(s, dtype=np.float64), 1e6 * (time.perf_counter() - t0) / X.shape[0]


def run(quick: bool = False, out: Path | None = None, samples: int | None = None,
        seeds: list[int] | None = None, callback=None, quiet: bool = False) -> Result:
    """Run the experiment; ``samples`` sets the test poses per robot."""
    from ..reach_model import (
        ReachModel,
        haar_quaternions,
        isotonic_fit,
        quality,
        workspace_box,
    )
    from .reach_maps import MaxRadius, NearestSample, best_threshold

    MAPS = _maps()
    cfg = settings(quick)
    if samples is not None:
        cfg["test"] = int(samples)
    if seeds:
        cfg["seed"] = int(seeds[0])
    seed = cfg["seed"]
    report = Reporter(NAME, callback, quiet)
    rows: list[dict] = []
    grasp_rows: list[dict] = []
    noise_rows: list[dict] = []
    for name in cfg["robots"]:
        robot = load_robot(name)
        robot.sample_reachable(100, rng=0)  # first call: kernel loading, not sampling
        t0 = time.perf_counter()
        FK = robot.sample_reachable(cfg["fk"], rng=np.random.default_rng(seed)).to_array(SPACE)
        fk_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        big = robot.sample_reachable(cfg["fk"] * cfg["map_factor"], rng=seed + 1).to_array(SPACE)
        big_s = time.perf_counter() - t0
        lo, hi = workspace_box(FK)
        rng = np.random.default_rng([seed, 5])
        n = cfg["test"]
        test = np.column_stack([lo + (hi - lo) * rng.random((n, 3)), haar_quaternions(n, rng)])
        from ..reach_model import candidates

        tune = candidates(FK, cfg["tune"], rng)
        report(f"{name}: {robot.n_joints} joints, link {robot.default_link}, box {lo.round(2)} "
               f"- {hi.round(2)}; labelling {n} test poses")
        for tol in TOLERANCES:
            tag = f"{tol[0] * 1000:g} mm / {tol[1]:g} deg"
            t1 = time.perf_counter()
            y = label(robot, test, tol, seed, report, f"{name} test {tag}")
            test_rate = n / (time.perf_counter() - t1)
            y_tune = label(robot, tune, tol, seed + 1)
            m = min(cfg["relabel"], n)
            again = np.asarray(robot.ik(test[:m, :3], test[:m, 3:], n_starts=RELABEL_STARTS,
                                        random_state=seed + 2, position_tol=tol[0],
                                        angle_tol=tol[1]).success, dtype=bool)
            noise_rows.append({"robot": name, "tolerance": tag, "poses": m,
                               "up": int(np.sum(again & ~y[:m])),
                               "down": int(np.sum(y[:m] & ~again)),
                               "positives": float(y[:m].mean())})
            report(f"{name} {tag}: {y.mean():.1%} of the test poses reachable "
                   f"({test_rate:.0f} IK labels/s)")
            t2 = time.perf_counter()
            model = ReachModel.fit(robot, n_samples=cfg["fk"], n_candidates=cfg["candidates"],
                                   n_components=cfg["components"],
                                   fk_components=cfg["fk_components"], tolerance=tol,
                                   random_state=seed)
            model_s = time.perf_counter() - t2
            fk_iso = isotonic_fit(np.maximum(model.fk.score_samples(tune), -40.0), y_tune)

            def fk_prob(X, model=model, knots=fk_iso):
                return np.interp(np.maximum(model.fk.score_samples(X), -40.0), *knots)

            methods: list[tuple] = []
            p, us = _timed_query(model.probability_ambient, test)
            methods.append(("ReachModel (calibrated)", p, p > 0.5, model_s, model.size_bytes(),
                            us, quality(p, y, model.score(test))["auc"]))
            p, us = _timed_query(fk_prob, test)
            methods.append(("FK density, isotonic", p, p > 0.5, fk_s, model.fk.n_parameters()
                            * 8, us, None))
            for label_, data, extra in (("", FK, fk_s),
                                        (f", {cfg['map_factor']}x samples", big, big_s)):
                for build_map, title in MAPS:
                    t3 = time.perf_counter()
                    m = build_map(data)
                    build = extra + time.perf_counter() - t3
                    s, us = _timed_query(m.score, test)
                    methods.append((title + label_, s, m.predict(test), build, m.nbytes, us,
                                    None))
            t3 = time.perf_counter()
            near = NearestSample(FK)
            near.threshold = -best_threshold(near.score(tune), y_tune)
            s, us = _timed_query(near.score, test)
            methods.append(("nearest FK sample (tuned)", s, near.predict(test),
                            fk_s + time.perf_counter() - t3, near.nbytes, us, None))
            rad = MaxRadius(FK, model.shoulder)
            s, us = _timed_query(rad.score, test)
            methods.append(("max radius", s, rad.predict(test), fk_s, rad.nbytes, us, None))
            for title, score, pred, build, nbytes, us, auc in methods:
                q = quality(pred.astype(float), y, score)
                rows.append({"robot": name, "tolerance": tag, "method": title,
                             "accuracy": q["accuracy"], "precision": q["precision"],
                             "recall": q["recall"], "fpr": q["fpr"],
                             "auc": q["auc"] if auc is None else auc, "build_s": build,
                             "bytes": int(nbytes), "us_per_pose": us,
                             "ece": quality(score, y)["ece"] if title.startswith(
                                 ("ReachModel", "FK density")) else float("nan"),
                             "test": n, "positives": float(y.mean())})
                r = rows[-1]
                report(f"  {title}: acc {r['accuracy']:.3f} FPR {r['fpr']:.3f} AUC "
                       f"{r['auc']:.3f} {r['bytes'] / 1000:.0f} kB {us:.2f} us/pose")
            if tol == TOLERANCES[1]:
                grasp_rows.extend(_grasp_protocol(name, robot, model, FK, near, rad, cfg, report))
    return _result(rows, grasp_rows, noise_rows, cfg, report, out)


def _grasp_protocol(name, robot, model, FK, near, rad, cfg, report) -> list[dict]:
    """Objects at poses around ``robot``: per-grasp P(reachable) and the default call's
    fraction against IK labels, and the IK-verified best grasp."""
    from ..assets import object_grasps
    from ..data import load_poses
    from ..mixture import QGMM
    from ..reach import reachable_grasps
    from ..reach_model import haar_quaternions, quality, roc_auc
    from .grasping import move

    seed = cfg["seed"]
    rng = np.random.default_rng([seed, 17])
    reach_r = model.meta["max_radius"]
    tol = tuple(model.meta["tolerance"])
    out = []
    for obj in ("box", "mug"):
        grasps = load_poses(object_grasps(obj))
        gm = QGMM(SPACE, 8, random_state=seed, n_init=1).fit(grasps.to_array(SPACE))
        n = cfg["grasp_poses"]
        r = np.sqrt(rng.uniform(0.2 ** 2, (1.1 * reach_r) ** 2, n))
        phi = rng.uniform(-np.pi, np.pi, n)
        z = model.shoulder[2] + rng.uniform(-0.6, 0.6, n) * reach_r
        P = np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
        upright = quat.from_rotvec(np.column_stack([np.zeros(n), np.zeros(n),
                                                    rng.uniform(-np.pi, np.pi, n)]))
        Q = np.where((np.arange(n) % 2 == 0)[:, None], upright, haar_quaternions(n, rng))
        assert grasps.positions is not None and grasps.quaternions is not None
        pick = np.stack([rng.choice(len(grasps), cfg["grasps"], replace=False)
                         for _ in range(n)])
        world = np.stack([move(grasps.positions[pick[i]], grasps.quaternions[pick[i]], P[i],
                               Q[i]) for i in range(n)])
        flat = world.reshape(-1, 7)
        y = label(robot, flat, tol, seed).reshape(n, -1)
        scores = {"ReachModel P": model.probability_ambient(flat),
                  "FK density": model.fk.score_samples(flat),
                  "nearest FK sample": near.score(flat), "max radius": rad.score(flat)}
        pred, times = np.empty(n), []
        count = dict.fromkeys(("found", "extra", "found_set", "claimed_set", "tried"), 0)
        for i in range(n):
            t0 = time.perf_counter()
            res = reachable_grasps(model, gm, P[i], Q[i], n_samples=cfg["mc_samples"],
                                   random_state=seed, robot=robot)
            times.append(time.perf_counter() - t0)
            own = reachable_grasps(model, gm, P[i], Q[i], n_samples=cfg["mc_samples"],
                                   random_state=seed, robot=robot,
                                   candidates=np.column_stack([grasps.positions[pick[i]],
                                                               grasps.quaternions[pick[i]]]))
            pred[i] = res.fraction
            some = bool(y[i].any())
            count["found"] += some and res.best_verified
            count["extra"] += (not some) and res.best_verified
            count["found_set"] += some and own.best_verified
            count["claimed_set"] += (not some) and own.best_verified
            count["tried"] += res.n_verified
        any_ok = int(y.any(axis=1).sum())
        found = count["found"]
        true = y.mean(axis=1)
        set_frac = scores["ReachModel P"].reshape(n, -1).mean(axis=1)
        for method, s in scores.items():
            S = s.reshape(n, -1)
            within = [roc_auc(S[i][y[i]], S[i][~y[i]]) for i in range(n)
                      if y[i].any() and (~y[i]).any()]
            calibrated = method == "ReachModel P"
            row = {"robot": name, "object": obj, "method": method,
                   "frac_mae": float(np.mean(np.abs(pred - true))) if calibrated else np.nan,
                   "frac_mae_set": float(np.mean(np.abs(set_frac - true))) if calibrated
                   else np.nan,
                   "ece": quality(s, y.ravel())["ece"] if calibrated else np.nan,
                   "within_auc": float(np.mean(within)) if within else np.nan,
                   "pooled_auc": roc_auc(s[y.ravel()], s[~y.ravel()]),
                   "best_found": found / any_ok if (calibrated and any_ok) else np.nan,
                   "best_extra": count["extra"] if calibrated else np.nan,
                   "best_found_set": count["found_set"] / any_ok if (calibrated and any_ok)
                   else np.nan,
                   "claimed_set": count["claimed_set"] if calibrated else np.nan,
                   "ik_per_pose": count["tried"] / n if calibrated else np.nan,
                   "poses": n, "poses_any": any_ok, "reachable": float(y.mean()),
                   "ms_per_pose": 1000 * float(np.mean(times)) if calibrated else np.nan}
            out.append(row)
        report(f"  grasps of {obj}: {y.mean():.1%} reachable, fraction MAE "
               f"{out[-4]['frac_mae']:.3f}, within-pose AUC {out[-4]['within_auc']:.3f}, "
               f"best grasp found at {found}/{any_ok} poses (of the sampled grasps: "
               f"{count['found_set']}/{any_ok}; claimed at {count['claimed_set']} of "
               f"{n - any_ok} poses without one)")
    return out


def _result(rows, grasp_rows, noise_rows, cfg, report, out) -> Result:
    result = Result(NAME)
    table = Table(f"Poses uniform in a box around each robot x uniform SO(3), {cfg['test']} per "
                  f"robot, IK labels ({IK_STARTS} starts)",
                  ["robot", "tolerance", "method", "accuracy", "precision", "recall", "FPR",
                   "ROC-AUC", "ECE", "build (s)", "size (bytes)", "query (us/pose)",
                   "reachable share"])
    for r in rows:
        table.add(r["robot"], r["tolerance"], r["method"], r["accuracy"], r["precision"],
                  r["recall"], r["fpr"], r["auc"], r["ece"], r["build_s"], r["bytes"],
                  r["us_per_pose"], r["positives"])
    table.digits = 3
    gt = Table("Grasp protocol (2 mm / 2 deg): objects at random poses (half tilted)",
               ["robot", "object", "score", "fraction MAE (default call)",
                "fraction MAE (sampled grasps)", "ECE", "within-pose AUC", "pooled AUC",
                "best grasp found (draws)", "draw verified, no sampled grasp reachable",
                "best grasp found (sampled grasps)",
                "claimed, no sampled grasp reachable (sampled grasps)", "IK solves per pose",
                "poses", "poses with a reachable grasp", "reachable grasps", "ms per pose"])
    for r in grasp_rows:
        gt.add(r["robot"], r["object"], r["method"], r["frac_mae"], r["frac_mae_set"], r["ece"],
               r["within_auc"], r["pooled_auc"], r["best_found"], r["best_extra"],
               r["best_found_set"], r["claimed_set"], r["ik_per_pose"], r["poses"],
               r["poses_any"], r["reachable"], r["ms_per_pose"])
    gt.digits = 3
    nt = Table(f"Label noise: the first test poses re-labelled by IK with {RELABEL_STARTS} "
               f"starts", ["robot", "tolerance", "poses", "unreachable -> reachable",
                           "reachable -> unreachable", "labels flipped",
                           "accuracy ceiling", "reachable share"])
    for r in noise_rows:
        flipped = (r["up"] + r["down"]) / max(r["poses"], 1)
        nt.add(r["robot"], r["tolerance"], r["poses"], r["up"], r["down"], flipped,
               1.0 - flipped, r["positives"])
    nt.digits = 4
    result.tables = {"summary": table, "grasps": gt, "noise": nt}
    result.summary = {"rows": rows, "grasps": grasp_rows, "noise": noise_rows, "config": cfg}
    result.notes = [
        f"- Sizes: {cfg['fk']} FK samples per robot (the maps' second rows: "
        f"{cfg['map_factor']}x as many), {cfg['candidates']} IK-labelled candidates per "
        f"ReachModel (half box x SO(3), half near-boundary), K = {cfg['components']} "
        f"(reachable, unreachable) and {cfg['fk_components']} (FK); {cfg['tune']} tuning "
        f"candidates for the nearest-sample threshold and the FK-density isotonic row.",
        "- Build time of the maps and the nearest-sample check is the FK sampling (and the "
        "map filling); the ReachModel's includes its IK labelling, which dominates.",
        "- Sizes: ReachModel = its JSON model file; maps = bit-packed cells; nearest sample = "
        "the samples as float32; FK density = its float64 parameters.",
        "- Query times: batched over all test poses, one BLAS thread, this shared machine "
        "(compare within a run).",
        "- The ground truth is IK success (4 starts); an IK miss on a reachable pose counts "
        "as unreachable.",
        "- 'best grasp found (draws)': at poses where IK reaches at least one of the 100 "
        "sampled grasps, the share where the default `reachable_grasps(..., robot=...)` "
        "returns an IK-verified best grasp (a draw of the grasp model; ranked by P(reachable), "
        "then grasp density, verified in rank order until one is reached, at most 128); by "
        "construction it never returns an unverified one. 'draw verified, no sampled grasp "
        "reachable': poses where none of the sampled grasps is reached by the labelling IK, "
        "but a draw of the grasp model (which models all of the object's grasps, not the "
        "100) is. '(sampled grasps)': the same call with `candidates=` the 100 sampled "
        "grasps, so the best grasp is one of them; 'claimed' counts the poses where the "
        "verifying IK reaches one that the labelling IK (another seed) did not.",
        "- 'IK solves per pose': candidates the default call's verification solved, mean.",
        f"- Label noise: the first {cfg['relabel']} test poses of each robot and tolerance "
        f"labelled again by IK with {RELABEL_STARTS} starts (another seed); a flipped label "
        "is an error of the 4-start ground truth (or of the re-labelling), so '1 - labels "
        "flipped' bounds the accuracy any method can show against it.",
    ]
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
    report("done")
    result.seconds = report.elapsed()
    return result


INTRO = __doc__
