"""The paper's use case: which grasps of an object can the arm reach?

For each bundled object (``qgmm.assets.list_objects()``: mug, box, bottle) a
grasp model (QGMM, ``GRASP_K`` components) is fitted to its bundled grasp
set (1000 antipodal Panda-hand grasps in the object frame). The object is
placed at random upright poses around the bundled Panda (position uniform in
a cylinder shell about the base: radius 0.25-0.95 m, height -0.1-0.7 m; yaw
uniform). At each pose a random subset of the object's grasps is moved into
the robot's frame and the **ground truth** of each grasp is whether the
Panda's batched IK (``Robot.ik``, ``IK_STARTS`` starts within the joint
limits) puts ``panda_hand_tcp`` on it within 2 mm and 2°.

Reach models: the calibrated :class:`qgmm.reach_model.ReachModel` of the
Panda (fitted against IK labels at the same 2 mm / 2°; the default way), and
the three density families of the reachable experiment (QGMM, raw-quaternion
GMM, TRGMM; shared EM settings, one restart) fitted to the bundled 50 000
reachable TCP poses of the Panda, for each ``K``, whose reachable threshold is
the 1 % quantile of their log-density over their own training poses
(``qgmm.reach.reach_threshold(..., data=...)``). Measured:

1. **Per-grasp ROC-AUC**: the reach model's score at each sampled grasp
   against its IK label, all poses and objects pooled, and **within-pose**
   (the mean over object poses of the AUC among that pose's grasps: ranking the
   grasps of one placed object). **ECE**: the expected calibration error (10
   bins) of the calibrated per-grasp ``P(reachable)``.
2. **Fraction error**: ``|predicted - true|`` fraction of reachable grasps per
   object pose, where *true* is the IK fraction over the sampled grasps and
   *predicted* is ``qgmm.reachable_grasps(reach, grasp_model, pose).fraction``
   (grasp model + reach model, Monte Carlo; for the ReachModel the default
   call, no threshold and no training data). The column "set" is the same
   error for the sampled grasps themselves (thresholded, or the mean
   calibrated probability: the reach model's share of the error).
3. **Best grasp**: ``reachable_grasps(..., robot=panda)`` verifies its
   best-ranked draws by IK in rank order until one is reached (at most 128)
   and reports the first one IK reaches. "best grasp
   reachable": the share of reported best grasps that a second IK (another
   seed) reaches; "best found": the share of poses with an IK-reachable
   sampled grasp where a verified best grasp is reported; "missed poses": the
   poses where it reports none although IK reached some sampled grasp.
4. **Time per object pose** of ``reachable_grasps`` (ms, this machine, one
   BLAS thread) and of the IK ground truth.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .. import quaternion as quat
from ..space import Space
from .common import (
    COLORS,
    FAMILIES,
    FIT_SETTINGS,
    FitLog,
    Reporter,
    Result,
    Table,
    fit_family,
    roc_auc,
)

NAME = "grasping"
CALIBRATED = "ReachModel (calibrated)"
LINK = "panda_hand_tcp"
SPACE = Space(position=3, orientation="quaternion")
GRASP_K = 8
LEVEL = 0.01
POSITION_TOL = 2e-3  # m
ANGLE_TOL = 2.0  # degrees
IK_STARTS = 4
RADIUS = (0.25, 0.95)  # m, object positions: distance from the base's z axis
HEIGHT = (-0.1, 0.7)  # m


def settings(quick: bool) -> dict:
    """The protocol's sizes."""
    fit = dict(FIT_SETTINGS, n_init=1)
    if quick:
        return {"objects": ["box"], "poses": 16, "grasps": 40, "components": [8],
                "reach_samples": 10_000, "mc_samples": 500, "seeds": [0], "fit": fit,
                "calibrated": {"n_samples": 5000, "n_candidates": 2000, "n_components": 8,
                               "fk_components": 6}}
    return {"objects": ["mug", "box", "bottle"], "poses": 200, "grasps": 200,
            "components": [8, 16, 32], "reach_samples": 50_000, "mc_samples": 2000,
            "seeds": [0], "fit": fit,
            "calibrated": {"n_samples": 50_000, "n_candidates": 20_000, "n_components": 32,
                           "fk_components": 16}}


def object_poses(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` upright object poses around the base: positions (n, 3), quaternions (n, 4)."""
    r = np.sqrt(rng.uniform(RADIUS[0] ** 2, RADIUS[1] ** 2, n))   # uniform in the shell's area
    phi = rng.uniform(-np.pi, np.pi, n)
    z = rng.uniform(*HEIGHT, n)
    yaw = rng.uniform(-np.pi, np.pi, n)
    P = np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
    Q = quat.from_rotvec(np.column_stack([np.zeros(n), np.zeros(n), yaw]))
    return P, Q


def move(P: np.ndarray, Q: np.ndarray, t: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Grasp poses (n, 3), (n, 4) in the object frame -> (n, 7) in the robot frame."""
    return np.column_stack([P @ quat.to_matrix(r).T + t, quat.canonical(quat.multiply(r, Q))])


def run(quick: bool = False, out: Path | None = None, seeds: list[int] | None = None,
        callback=None, quiet: bool = False) -> Result:
    """Run the experiment; write tables and figures into ``out`` when given."""
    from ..assets import asset_path, default_robot, object_grasps
    from ..data import load_poses
    from ..mixture import QGMM
    from ..reach import reach_threshold
    from ..reach_model import ReachModel
    from ..robot import Robot

    cfg = settings(quick)
    if seeds is not None:
        cfg["seeds"] = list(seeds)
    seed = cfg["seeds"][0]
    report = Reporter(NAME, callback, quiet)
    log = FitLog()
    robot = Robot.from_urdf(default_robot(), load_meshes=False)
    reach_data = load_poses(asset_path("datasets/panda_reachable.npz"))
    train = reach_data.to_array(SPACE)[: cfg["reach_samples"]]
    rng = np.random.default_rng([seed, 11])

    # Ground truth per object: poses, sampled grasps, IK labels.
    truth = {}
    for name in cfg["objects"]:
        grasps = load_poses(object_grasps(name))
        grasp_model = QGMM(SPACE, GRASP_K, random_state=seed, **cfg["fit"]).fit(
            grasps.to_array(SPACE))
        P, Q = object_poses(cfg["poses"], rng)
        assert grasps.positions is not None and grasps.quaternions is not None
        pick = np.stack([rng.choice(len(grasps), cfg["grasps"], replace=False)
                         for _ in range(cfg["poses"])])
        world = np.stack([move(grasps.positions[pick[i]], grasps.quaternions[pick[i]], P[i], Q[i])
                          for i in range(cfg["poses"])])                 # (poses, grasps, 7)
        flat = world.reshape(-1, 7)
        t0 = time.perf_counter()
        ik = robot.ik(flat[:, :3], flat[:, 3:], n_starts=IK_STARTS, random_state=seed,
                      position_tol=POSITION_TOL, angle_tol=ANGLE_TOL)
        ik_s = time.perf_counter() - t0
        labels = np.asarray(ik.success).reshape(cfg["poses"], cfg["grasps"])
        truth[name] = {"model": grasp_model, "P": P, "Q": Q, "world": world, "labels": labels,
                       "ik_ms": 1000.0 * ik_s / cfg["poses"]}
        report(f"{name}: {cfg['poses']} poses x {cfg['grasps']} grasps, IK in {ik_s:.1f} s; "
               f"{labels.mean():.1%} of grasps reachable, "
               f"{np.mean(labels.any(axis=1)):.1%} of poses with a reachable grasp")

    rows: list[dict] = []
    fractions: dict = {}
    models = [(K, family) for K in cfg["components"] for family in FAMILIES]
    models.append((cfg["calibrated"]["n_components"], CALIBRATED))
    for K, family in models:
        t1 = time.perf_counter()
        if family == CALIBRATED:
            reach = ReachModel.fit(robot, tolerance=(POSITION_TOL, ANGLE_TOL), random_state=seed,
                                   **cfg["calibrated"])
            tau = float("nan")
        else:
            reach = fit_family(family, SPACE, train, K, seed, log, cfg["fit"])
            tau = reach_threshold(reach, LEVEL, data=train)
        fit_s = time.perf_counter() - t1
        row = _evaluate(reach, tau, truth, robot, cfg, seed, fractions, K, family)
        row.update({"K": K, "family": family, "fit_s": fit_s})
        rows.append(row)
        report(f"K={K} {family}: fit {fit_s:.1f} s, AUC {row['auc']:.3f} (within-pose "
               f"{row['within_auc']:.3f}), fraction MAE {row['frac_mae']:.3f} (set "
               f"{row['frac_mae_set']:.3f}), best grasp reachable {row['best_reachable']:.3f} "
               f"of {row['best_n']}, found at {row['found']:.3f} of the poses with one, "
               f"{row['ms_per_pose']:.1f} ms/pose")

    result = Result(NAME)
    n_poses = cfg["poses"] * len(cfg["objects"])
    table = Table(
        f"Grasps of {', '.join(cfg['objects'])} at {cfg['poses']} poses each "
        f"({n_poses} in all), {cfg['grasps']} sampled grasps per pose, IK ground truth "
        f"({POSITION_TOL * 1000:.0f} mm, {ANGLE_TOL:.0f}°, {IK_STARTS} starts)",
        ["family", "K", "per-grasp AUC", "within-pose AUC", "ECE", "fraction MAE",
         "fraction error p90", "fraction MAE (set)", "best grasp reachable", "best grasps",
         "best found", "missed poses", "ms per pose", "fit (s)"])
    for r in rows:
        table.add(r["family"], r["K"], r["auc"], r["within_auc"], r["ece"], r["frac_mae"],
                  r["frac_p90"], r["frac_mae_set"], r["best_reachable"], r["best_n"],
                  r["found"], r["missed"], r["ms_per_pose"], r["fit_s"])
    table.digits = 3
    gt = Table("Ground truth per object", ["object", "poses", "grasps per pose",
                                           "reachable grasps", "poses with a reachable grasp",
                                           "IK ms per pose"])
    for name, tr in truth.items():
        gt.add(name, tr["P"].shape[0], tr["labels"].shape[1], float(tr["labels"].mean()),
               float(tr["labels"].any(axis=1).mean()), tr["ik_ms"])
    gt.digits = 3
    result.tables = {"summary": table, "truth": gt}
    result.summary = {"rows": rows, "config": cfg,
                      "truth": {n: {"reachable": float(t["labels"].mean())}
                                for n, t in truth.items()}}
    fit_text = ", ".join(f"{k}={v}" for k, v in cfg["fit"].items())
    result.notes = [
        f"- Robot: bundled Panda, link `panda_hand_tcp`; reach models fitted to the first "
        f"{train.shape[0]} poses of `assets/datasets/panda_reachable.npz`; {fit_text}.",
        f"- Grasp models: QGMM, K = {GRASP_K}, fitted to each object's 1000 bundled grasps; "
        f"`reachable_grasps` with n_samples = {cfg['mc_samples']} (stratified over the grasp "
        f"components); for the density families threshold = {LEVEL:.0%} quantile of the reach "
        "model's log-density over its training poses (the same rule for each of them); every "
        "call verifies the best grasp with the Panda's IK (`robot=`, 16 draws).",
        "- The ground truth is IK success; an IK failure on a reachable pose (a local "
        "minimum in all starts) counts as unreachable, so the truth slightly under-counts.",
        f"- ReachModel: {cfg['calibrated']}, tolerance 2 mm / 2°, its own FK samples and IK "
        "labels (its fit time includes the labelling).",
        "- The best grasp is refined on the product density only for QGMM reach models "
        "(the baselines have no product); 'missed poses': `reachable_grasps` found no "
        "reachable grasp where IK reached some of the sampled grasps.",
        "- Times: one BLAS thread, a machine shared with other jobs (load noted in "
        "benchmarks/results/reach.md for the latency figures).",
        *log.lines(),
    ]
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        result.figures = [_plot(fractions, cfg, out)]
    report("done")
    result.seconds = report.elapsed()
    return result


def _evaluate(reach, tau, truth, robot, cfg, seed, fractions, K, family) -> dict:
    """The measures of one reach model on the IK-labelled grasps of every object pose."""
    from ..reach import reachable_grasps
    from ..reach_model import ReachModel, quality

    calibrated = isinstance(reach, ReachModel)
    scores, labels_all, err, err_set, within, times, best_targets = [], [], [], [], [], [], []
    missed = found = with_any = 0
    probs = []
    for name, tr in truth.items():
        n_poses = tr["P"].shape[0]
        flat = tr["world"].reshape(-1, 7)
        if calibrated:
            ll = reach.score(flat).reshape(n_poses, -1)
            p = reach.probability_ambient(flat).reshape(n_poses, -1)
            probs.append(p.ravel())
            set_frac = p.mean(axis=1)
        else:
            ll = reach.score_samples(flat).reshape(n_poses, -1)
            set_frac = (ll > tau).mean(axis=1)
        scores.append(ll.ravel())
        labels_all.append(tr["labels"].ravel())
        true_frac = tr["labels"].mean(axis=1)
        err_set.append(np.abs(set_frac - true_frac))
        for i in range(n_poses):
            lab = tr["labels"][i]
            if lab.any() and (~lab).any():
                within.append(roc_auc(ll[i][lab], ll[i][~lab]))
        pred = np.empty(n_poses)
        for i in range(n_poses):
            t2 = time.perf_counter()
            res = reachable_grasps(reach, tr["model"], tr["P"][i], tr["Q"][i],
                                   n_samples=cfg["mc_samples"],
                                   threshold=None if calibrated else tau, random_state=seed,
                                   robot=robot, tolerance=(POSITION_TOL, ANGLE_TOL),
                                   link=LINK)
            times.append(time.perf_counter() - t2)
            pred[i] = res.fraction
            with_any += bool(tr["labels"][i].any())
            if res.best_reachable:
                found += bool(tr["labels"][i].any())
                best_targets.append(np.concatenate([res.best_position, res.best_quaternion]))
            elif tr["labels"][i].any():
                missed += 1
        err.append(np.abs(pred - true_frac))
        fractions[K, family, name] = (true_frac, pred)
    best_ok, best_n = 0, 0
    if best_targets:   # an IK of its own (another seed) re-checks every reported best grasp
        B = np.asarray(best_targets)
        best = robot.ik(B[:, :3], B[:, 3:], n_starts=IK_STARTS, random_state=seed + 1,
                        position_tol=POSITION_TOL, angle_tol=ANGLE_TOL)
        best_ok, best_n = int(np.sum(best.success)), B.shape[0]
    s, lab = np.concatenate(scores), np.concatenate(labels_all)
    e, es = np.concatenate(err), np.concatenate(err_set)
    return {"auc": roc_auc(s[lab], s[~lab]) if lab.any() and (~lab).any() else float("nan"),
            "within_auc": float(np.mean(within)) if within else float("nan"),
            "ece": quality(np.concatenate(probs), lab)["ece"] if calibrated else float("nan"),
            "frac_mae": float(e.mean()), "frac_p90": float(np.percentile(e, 90)),
            "frac_mae_set": float(es.mean()),
            "best_reachable": best_ok / best_n if best_n else float("nan"), "best_n": best_n,
            "found": found / with_any if with_any else float("nan"), "missed": missed,
            "ms_per_pose": 1000.0 * float(np.mean(times))}


def _plot(fractions, cfg, out: Path) -> Path:
    from .common import pyplot, save_figure

    plt = pyplot()
    K = cfg["components"][len(cfg["components"]) // 2]
    panels = [(K, f) for f in FAMILIES] + [(cfg["calibrated"]["n_components"], CALIBRATED)]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.2))
    for ax, (k, family) in zip(np.atleast_1d(axes), panels, strict=True):
        for name in cfg["objects"]:
            true, pred = fractions[k, family, name]
            ax.scatter(true, pred, s=8, alpha=0.6, label=name)
        ax.plot([0, 1], [0, 1], "k:", lw=0.8)
        ax.set_xlabel("reachable fraction of the sampled grasps (IK)")
        ax.set_ylabel("predicted fraction (reachable_grasps)")
        ax.set_title(f"{family}, K={k}", fontsize=9, color=COLORS.get(family, "tab:purple"))
        ax.legend(fontsize=8)
    return save_figure(fig, out / f"{NAME}.png")


INTRO = __doc__
