"""Experiment 2 (docs/model.md#experiment-reachable): the reachable space of a 7-DoF arm.

Joint vectors are drawn uniformly within the joint limits of the bundled
7-DoF arm and mapped by forward kinematics to the hand pose (position in
metres + orientation quaternion): ``10^5`` samples by default, any number with
``--samples``. 80 % train each family (QGMM, raw-quaternion GMM, TRGMM, same
EM settings) for several ``K``; the other 20 % are held out. "Reachable" is
decided by the arm's batched inverse kinematics (``Robot.ik``: ``IK_STARTS``
= 8 starts within the joint limits, seeded from the nearest stored reachable
samples' joint vectors; success within 2 mm and 2°, the tolerances of the
grasping experiment). IK misses a reachable pose now and then (a local
minimum in every start): the run measures that rate on held-out reachable
poses (about 0.01 % with 8 starts, 0.1 % with 4). Measured:

1. **Held-out log-likelihood** (mean per sample). Each family's density is in
   its own measure (per m³·rad³ for QGMM, per m³ and unit of R^4 or R^6 for the
   baselines), so compare it *within* a family (across K), not across them.
2. **Reachable vs unreachable (ROC-AUC)** of the full-pose density, held-out
   reachable poses against two sets of made-up candidate poses that IK
   cannot reach (``negatives`` of each, at most as many as held-out poses):

   - *box*: positions uniform in the bounding box of the training positions,
     orientations uniform (Haar);
   - *orientation*: the positions of held-out reachable poses with uniform
     random orientations (unreachable by orientation alone: the test that
     needs a good orientation model).

   The earlier protocol labelled the same candidates with distance filters
   on a fresh reference sample of the reachable space instead (box: no
   reference pose within 5 cm; orientation: none within both 5 cm and 30°).
   The run reports how often those filters disagree with IK, and the AUCs
   against the filter-labelled sets for comparison.
3. **Orientation regressed from position** at held-out positions: the
   fraction of predicted poses (held-out position + regressed orientation)
   that IK reaches; the geodesic angle to the held-out pose's own orientation
   (one of many that are reachable there) and to the local mean orientation
   (Markley mean of the 50 reference poses nearest in position); and, from
   the earlier protocol, the angle to the nearest reference orientation within
   5 cm (0 within 10°).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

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
    geodesic_deg,
    roc_auc,
)
from .grasping import ANGLE_TOL, POSITION_TOL

NAME = "reachable"
SPACE = Space(position=3, orientation="quaternion")
RADIUS = 0.05  # m: "near" in position (earlier protocol's filters, nearest reference angle)
ANGLE_DEG = 30.0  # "near" in orientation for the earlier orientation filter
LOCAL_K = 50  # reference poses in the local mean orientation
NEIGHBOURS = 256  # reference poses looked at within RADIUS (nearest first)
#: Candidates labelled by IK per negative wanted, at most (then a RuntimeError).
MAX_CANDIDATES_PER_NEGATIVE = 20
#: IK starts per pose: twice the grasping experiment's 4. On 10^4 FK poses of the Panda, IK
#: missed 14 (4 starts), 1 (8) and 0 (16) within 2 mm / 2°; unreachable poses cost ~2x more.
IK_STARTS = 8
#: Targets per chunk of ``Robot.ik`` (a progress line and a chance to cancel after each).
IK_CHUNK = 4096
KINDS = ("box", "orientation")


def settings(quick: bool, samples: int | None = None) -> dict:
    """The protocol's sizes and shared EM settings (one restart: the data are large).

    ``negatives``: IK-unreachable poses per kind (at most the held-out count).
    """
    fit = dict(FIT_SETTINGS, n_init=1)
    cfg: dict[str, Any]
    if quick:
        cfg = {"samples": 12_000, "reference": 200_000, "components": [6], "queries": 1000,
               "negatives": 1200, "seeds": [0], "fit": fit}
    else:
        cfg = {"samples": 100_000, "reference": 1_000_000, "components": [8, 16, 32],
               "queries": 5000, "negatives": 20_000, "seeds": [0], "fit": fit}
    if samples is not None:
        cfg["samples"] = int(samples)
        cfg["reference"] = max(cfg["reference"], int(samples))
    return cfg


# ------------------------------------------------------------------ robot
def load_arm():
    """``(robot, sample, description)`` of the bundled arm.

    ``sample(n, rng) -> (P (n, 3), Q (n, 4))`` draws poses of the default link.
    """
    from ..assets import default_robot
    from ..robot import Robot

    path = default_robot()
    robot = Robot.from_urdf(path, load_meshes=False)

    def sample(n: int, rng: np.random.Generator):
        data = robot.sample_reachable(n, rng=rng)
        P = np.asarray(data.positions, float)
        return P, quat.canonical(np.asarray(data.quaternions, float))

    link = getattr(robot, "default_link", None) or getattr(robot, "end_effector", None)
    return robot, sample, f"`{Path(path).name}` ({len(robot.joint_limits)} joints" + (
        f", link `{link}`)" if link else ")")


def ik_reachable(robot, P: np.ndarray, Q: np.ndarray, rng: np.random.Generator,
                 report: Reporter | None = None, what: str = "poses") -> np.ndarray:
    """IK ground truth: ``(n,)`` True where ``Robot.ik`` reaches pose ``(P, Q)``.

    ``IK_STARTS`` starts, the grasping experiment's tolerances (2 mm, 2°);
    with ``report``, a progress line (and a chance to cancel) after each chunk
    of ``IK_CHUNK`` targets of a longer call.
    """
    def progress(done: int, total: int) -> None:
        if report is not None and done < total:
            report(f"IK of {what}: {done}/{total}")

    res = robot.ik(P, Q, n_starts=IK_STARTS, random_state=rng, position_tol=POSITION_TOL,
                   angle_tol=ANGLE_TOL, callback=progress, chunk_size=IK_CHUNK)
    return np.asarray(res.success, bool)


#: Queries per chunk in the neighbour searches (bounds the (chunk, NEIGHBOURS, 4) temporaries).
QUERY_CHUNK = 20_000


def _near_mask(tree, ref_q: np.ndarray, P: np.ndarray, Q: np.ndarray | None, angle_deg: float
               ) -> np.ndarray:
    """True where some reference pose is within RADIUS of ``P`` (and ``angle_deg`` of ``Q``)."""
    if P.shape[0] > QUERY_CHUNK:
        return np.concatenate([
            _near_mask(tree, ref_q, P[s:s + QUERY_CHUNK],
                       None if Q is None else Q[s:s + QUERY_CHUNK], angle_deg)
            for s in range(0, P.shape[0], QUERY_CHUNK)])
    dist, idx = tree.query(P, k=NEIGHBOURS if Q is not None else 1, distance_upper_bound=RADIUS)
    if Q is None:
        return np.isfinite(dist)
    valid = np.isfinite(dist)
    safe = np.where(valid, idx, 0)
    dots = np.abs(np.einsum("mkd,md->mk", ref_q[safe], Q))
    near = valid & (dots >= np.cos(np.deg2rad(angle_deg) / 2.0))
    return near.any(axis=1)


def candidates(kind: str, m: int, train_p: np.ndarray, held_p: np.ndarray,
               rng: np.random.Generator) -> np.ndarray:
    """``(m, 7)`` candidate unreachable poses of ``kind`` ``"box"`` or ``"orientation"``."""
    if kind == "box":
        lo, hi = train_p.min(axis=0), train_p.max(axis=0)
        P = rng.uniform(lo, hi, (m, 3))
    elif kind == "orientation":
        P = held_p[rng.integers(0, held_p.shape[0], m)]
    else:
        raise ValueError(f"kind must be 'box' or 'orientation', got {kind!r}")
    return np.column_stack([P, quat.random(m, rng)])


def filter_unreachable(kind: str, X: np.ndarray, tree, ref_q: np.ndarray) -> np.ndarray:
    """The earlier protocol's label of poses ``X`` (m, 7): True = unreachable by its filter.

    *box*: no reference pose within RADIUS; *orientation*: none within both
    RADIUS and ANGLE_DEG.
    """
    if kind == "box":
        return ~_near_mask(tree, ref_q, X[:, :3], None, 0.0)
    return ~_near_mask(tree, ref_q, X[:, :3], X[:, 3:], ANGLE_DEG)


def make_negatives(kind: str, count: int, train_p: np.ndarray, held_p: np.ndarray, robot,
                   rng: np.random.Generator, ik_rng: np.random.Generator, tree=None,
                   ref_q: np.ndarray | None = None, report: Reporter | None = None
                   ) -> tuple[np.ndarray, np.ndarray | None, dict]:
    """``count`` IK-unreachable poses of ``kind`` (module docs), and how the filter labels them.

    Candidates (:func:`candidates`) are drawn in batches (the first of
    ``1.1 count + 32``, the next sized from the unreachable share seen so far)
    and labelled by :func:`ik_reachable` until
    ``count`` of them are unreachable (a RuntimeError after
    ``MAX_CANDIDATES_PER_NEGATIVE * count`` candidates).

    Returns
    -------
    negatives : (count, 7) poses IK did not reach.
    filtered : (<= count, 7) the candidates the earlier distance filter calls
        unreachable (None without ``tree`` and ``ref_q``).
    info : counts over all labelled candidates: ``candidates``, ``ik_reachable``,
        ``filter_unreachable``, ``filter_wrong`` (filter: unreachable, IK:
        reachable), ``filter_missed`` (filter: reachable, IK: unreachable);
        ``ik_seconds``.
    """
    keys = ("candidates", "ik_reachable", "filter_unreachable", "filter_wrong", "filter_missed")
    info: dict[str, float] = dict.fromkeys(keys, 0)
    info["ik_seconds"] = 0.0
    negs, filt = [], []
    have, share = 0, 1.0  # the first batch (1.1 count) measures the unreachable share
    while have < count:
        if info["candidates"] >= MAX_CANDIDATES_PER_NEGATIVE * count:
            raise RuntimeError(f"could not make {count} {kind!r} unreachable poses from "
                               f"{info['candidates']} candidates (IK reached "
                               f"{info['ik_reachable']} of them)")
        m = int(np.ceil(1.1 * (count - have) / share)) + 32
        X = candidates(kind, m, train_p, held_p, rng)
        t0 = time.perf_counter()
        ok = ik_reachable(robot, X[:, :3], X[:, 3:], ik_rng, report, f"{m} {kind} candidates")
        info["ik_seconds"] += time.perf_counter() - t0
        negs.append(X[~ok])
        have += int((~ok).sum())
        info["candidates"] += m
        info["ik_reachable"] += int(ok.sum())
        if tree is not None and ref_q is not None:
            far = filter_unreachable(kind, X, tree, ref_q)
            filt.append(X[far])
            info["filter_unreachable"] += int(far.sum())
            info["filter_wrong"] += int((far & ok).sum())
            info["filter_missed"] += int((~far & ~ok).sum())
        share = max((info["candidates"] - info["ik_reachable"]) / info["candidates"],
                    1.0 / MAX_CANDIDATES_PER_NEGATIVE)
    filtered = np.concatenate(filt)[:count] if filt else None
    return np.concatenate(negs)[:count], filtered, info


def run(quick: bool = False, out: Path | None = None, seeds: list[int] | None = None,
        samples: int | None = None, callback=None, quiet: bool = False) -> Result:
    """Run the experiment; write tables and figures into ``out`` when given."""
    from scipy.spatial import cKDTree

    cfg = settings(quick, samples)
    if seeds is not None:
        cfg["seeds"] = list(seeds)
    report = Reporter(NAME, callback, quiet)
    log = FitLog()
    robot, sample, robot_text = load_arm()
    rows, curves, reg_errors = [], {}, {}
    seed_info: dict[int, dict] = {}
    for seed in cfg["seeds"]:
        rng = np.random.default_rng([seed, 2])
        ik_rng = np.random.default_rng([seed, 3])
        t0 = time.perf_counter()
        P, Q = sample(cfg["samples"], rng)
        ref_p, ref_q = sample(cfg["reference"], rng)
        t_fk = time.perf_counter() - t0
        X = np.column_stack([P, Q])
        order = rng.permutation(X.shape[0])
        n_train = int(0.8 * X.shape[0])
        train, held = X[order[:n_train]], X[order[n_train:]]
        tree = cKDTree(ref_p)
        n_neg = min(cfg["negatives"], held.shape[0])
        negatives, filtered, labels = {}, {}, {}
        for kind in KINDS:
            negatives[kind], filtered[kind], labels[kind] = make_negatives(
                kind, n_neg, train[:, :3], held[:, :3], robot, rng, ik_rng, tree, ref_q, report)
            lab = labels[kind]
            report(f"seed {seed} {kind}: IK labelled {lab['candidates']} candidates in "
                   f"{lab['ik_seconds']:.1f} s, reached {lab['ik_reachable']}; the distance "
                   f"filter called {lab['filter_wrong']} of those unreachable")
        queries = held[: cfg["queries"]]
        t1 = time.perf_counter()
        own_ok = ik_reachable(robot, queries[:, :3], queries[:, 3:], ik_rng, report,
                              "held-out poses")
        t_own = time.perf_counter() - t1
        report(f"seed {seed}: {X.shape[0]} + {ref_p.shape[0]} reference samples by FK in "
               f"{t_fk:.1f} s; {held.shape[0]} held-out and {n_neg} x 2 unreachable poses; IK "
               f"reached {own_ok.sum()} of {own_ok.size} held-out poses in {t_own:.1f} s")
        _, local_idx = tree.query(queries[:, :3], k=LOCAL_K)
        local_mean = quat.weighted_mean(ref_q[local_idx])
        spread = geodesic_deg(local_mean[:, None, :], ref_q[local_idx])
        seed_info[seed] = {"fk_seconds": t_fk, "spread": float(np.median(spread)),
                           "local_radius": float(np.median(np.linalg.norm(
                               ref_p[local_idx[:, -1]] - queries[:, :3], axis=1))),
                           "own_missed": int((~own_ok).sum()), "own_n": int(own_ok.size),
                           "labels": labels}
        for K in cfg["components"]:
            for family in FAMILIES:
                t1 = time.perf_counter()
                model = fit_family(family, SPACE, train, K, seed, log, cfg["fit"])
                fit_s = time.perf_counter() - t1
                held_ll = model.score_samples(held)
                aucs = {}
                for kind in KINDS:
                    neg_ll = model.score_samples(negatives[kind])
                    aucs[kind] = roc_auc(held_ll, neg_ll)
                    aucs[kind + "_filter"] = roc_auc(held_ll, model.score_samples(filtered[kind]))
                    curves[seed, K, family, kind] = (held_ll, neg_ll)
                pred = model.regress({"position": queries[:, :3]}, "orientation").mean
                t2 = time.perf_counter()
                pred_ok = ik_reachable(robot, queries[:, :3], pred, ik_rng, report,
                                       "predicted poses")
                ik_s = time.perf_counter() - t2
                err_true = geodesic_deg(pred, queries[:, 3:])
                err_local = geodesic_deg(pred, local_mean)
                near = _nearest_reachable_deg(tree, ref_q, queries[:, :3], pred)
                reg_errors[seed, K, family] = err_local
                rows.append({"seed": seed, "K": K, "family": family, "fit_s": fit_s,
                             "n_iter": model.n_iter_, "held_ll": float(held_ll.mean()),
                             "auc_box": aucs["box"], "auc_orientation": aucs["orientation"],
                             "pred_reachable": float(pred_ok.mean()),
                             "err_true": float(np.median(err_true)),
                             "err_local": float(np.median(err_local)),
                             "err_local_p90": float(np.percentile(err_local, 90)),
                             "auc_box_filter": aucs["box_filter"],
                             "auc_orientation_filter": aucs["orientation_filter"],
                             "near": float(np.median(near)),
                             "near_reachable": float(np.mean(near == 0.0)),
                             "ik_pred_s": ik_s})
                report(f"seed {seed} K={K} {family}: fit {fit_s:.1f} s ({model.n_iter_} it), "
                       f"AUC box {aucs['box']:.3f} orientation {aucs['orientation']:.3f}, "
                       f"predicted pose reachable {pred_ok.mean():.1%} (IK {ik_s:.1f} s), "
                       f"regression vs local mean {np.median(err_local):.1f}°")

    result = Result(NAME)
    table = Table(
        f"Reachable space of the arm: {cfg['samples']} samples (80 % train), "
        f"{len(cfg['seeds'])} seed(s); IK-unreachable negatives; medians over "
        f"{cfg['queries']} held-out query positions",
        ["family", "K", "held-out log-lik (own measure)", "AUC box", "AUC orientation",
         "predicted pose reachable (IK)", "regr. vs own (deg)", "regr. vs local mean (deg)",
         "regr. vs local, p90", "fit (s)"])
    old = Table(
        "Earlier protocol, for comparison: negatives labelled by distance filters on the "
        "reference sample",
        ["family", "K", "AUC box (filter)", "AUC orientation (filter)",
         "to nearest reference orientation (deg)", "within 10° of a reference orientation"])
    for K in cfg["components"]:
        for family in FAMILIES:
            sel = [r for r in rows if r["K"] == K and r["family"] == family]
            avg = {k: float(np.mean([r[k] for r in sel])) for k in sel[0] if k not in ("family",)}
            table.add(family, K, avg["held_ll"], avg["auc_box"], avg["auc_orientation"],
                      avg["pred_reachable"], avg["err_true"], avg["err_local"],
                      avg["err_local_p90"], avg["fit_s"])
            old.add(family, K, avg["auc_box_filter"], avg["auc_orientation_filter"],
                    avg["near"], avg["near_reachable"])
    table.digits = old.digits = 3
    labels_table = Table(
        f"IK labels of the candidate negatives against the distance filters (all seeds; "
        f"{1000 * RADIUS:.0f} mm, orientation {ANGLE_DEG:.0f}°, reference sample of "
        f"{cfg['reference']})",
        ["kind", "candidates", "reached by IK", "filter: unreachable",
         "filter-unreachable that IK reaches", "IK-unreachable the filter calls reachable",
         "IK seconds"])
    for kind in KINDS:
        tot = {k: sum(v["labels"][kind][k] for v in seed_info.values())
               for k in seed_info[cfg["seeds"][0]]["labels"][kind]}
        n_ik_unreach = tot["candidates"] - tot["ik_reachable"]
        labels_table.add(kind, int(tot["candidates"]),
                         _share(tot["ik_reachable"], tot["candidates"]),
                         _share(tot["filter_unreachable"], tot["candidates"]),
                         _share(tot["filter_wrong"], tot["filter_unreachable"]),
                         _share(tot["filter_missed"], n_ik_unreach), float(tot["ik_seconds"]))
    labels_table.digits = 3
    per = Table("Per seed", list(rows[0]), [list(r.values()) for r in rows], digits=4, show=False)
    result.tables = {"summary": table, "labels": labels_table, "filter": old, "per_seed": per}
    own_missed = sum(v["own_missed"] for v in seed_info.values())
    own_n = sum(v["own_n"] for v in seed_info.values())
    result.summary = {"rows": rows, "config": {k: v for k, v in cfg.items()},
                      "labels": {s: v["labels"] for s, v in seed_info.items()},
                      "ik_false_failures": own_missed / own_n}
    fit_text = ", ".join(f"{k}={v}" for k, v in cfg["fit"].items())
    ori = [v["labels"]["orientation"] for v in seed_info.values()]
    chance = sum(o["ik_reachable"] for o in ori) / sum(o["candidates"] for o in ori)
    result.notes = [
        f"- Robot: {robot_text}; joint vectors uniform within the limits; "
        f"reference sample for the local means and the earlier distance filters: "
        f"{cfg['reference']} further poses.",
        f"- Ground truth: `Robot.ik` with {IK_STARTS} starts (seeded from the nearest stored "
        f"reachable samples' joint vectors, then random), success within "
        f"{1000 * POSITION_TOL:.0f} mm and {ANGLE_TOL:.0f}°. It failed on {own_missed} of "
        f"{own_n} held-out reachable poses ({own_missed / own_n:.2%}): IK's false failures "
        "(a local minimum in every start), so a few reachable candidates can end up among "
        f"the negatives. Negatives: {cfg['negatives']} per kind (at most the held-out "
        "count), each a candidate IK did not reach.",
        f"- A uniformly random orientation at a held-out position is reachable by IK "
        f"{chance:.1%} of the time: the chance level of 'predicted pose reachable'.",
        f"- Every family: {fit_text} (one restart for all: the data are large).",
        "- Orientation is not a function of position for this arm: the "
        f"{LOCAL_K} reference poses nearest to a query position (within a median "
        f"{1000 * np.median([v['local_radius'] for v in seed_info.values()]):.0f} mm) lie a "
        f"median {np.median([v['spread'] for v in seed_info.values()]):.0f}° from their own "
        "mean orientation, so every regressed mean is far from a particular held-out "
        "orientation; 'predicted pose reachable' says whether the prediction is itself a "
        "reachable pose.",
        "- AUC 0.5 is chance, 1.0 perfect separation. The held-out log-likelihoods are in "
        "different measures per family and are not comparable across families.",
        *log.lines(),
    ]
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        K = cfg["components"][-1]
        seed = cfg["seeds"][0]
        result.figures = [_plot(curves, reg_errors, seed, K, out)]
    report("done")
    result.seconds = report.elapsed()
    return result


def _share(part: float, whole: float) -> float:
    """``part / whole``, NaN for an empty whole."""
    return float(part) / float(whole) if whole else float("nan")


def _nearest_reachable_deg(tree, ref_q, P, Q) -> np.ndarray:
    """Angle (deg) from ``Q`` to the nearest reference orientation within RADIUS of ``P``."""
    if P.shape[0] > QUERY_CHUNK:
        return np.concatenate([
            _nearest_reachable_deg(tree, ref_q, P[s:s + QUERY_CHUNK], Q[s:s + QUERY_CHUNK])
            for s in range(0, P.shape[0], QUERY_CHUNK)])
    dist, idx = tree.query(P, k=NEIGHBOURS, distance_upper_bound=RADIUS)
    valid = np.isfinite(dist)
    safe = np.where(valid, idx, 0)
    dots = np.where(valid, np.abs(np.einsum("mkd,md->mk", ref_q[safe], Q)), 0.0)
    best = np.clip(dots.max(axis=1), 0.0, 1.0)
    angle = np.rad2deg(2.0 * np.arccos(best))
    # Within the filter's tolerance counts as reachable (reference resolution).
    return np.where(angle <= ANGLE_DEG / 3.0, 0.0, angle)


def _roc(pos: np.ndarray, neg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    thresholds = np.sort(np.concatenate([pos, neg]))[::-1]
    tpr = np.searchsorted(np.sort(-pos), -thresholds, side="right") / pos.size
    fpr = np.searchsorted(np.sort(-neg), -thresholds, side="right") / neg.size
    return np.r_[0.0, fpr], np.r_[0.0, tpr]


def _plot(curves, reg_errors, seed, K, out: Path) -> Path:
    from .common import pyplot, save_figure

    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for ax, kind in zip(axes[:2], ("box", "orientation"), strict=True):
        for family in FAMILIES:
            pos, neg = curves[seed, K, family, kind]
            fpr, tpr = _roc(pos, neg)
            ax.plot(fpr, tpr, color=COLORS[family], label=f"{family} (AUC {roc_auc(pos, neg):.3f})")
        ax.plot([0, 1], [0, 1], "k:", lw=0.8)
        ax.set_xlabel("false positive rate")
        ax.set_ylabel("true positive rate")
        ax.set_title(f"reachable vs '{kind}' IK-unreachable, K={K}", fontsize=9)
        ax.legend(fontsize=8, loc="lower right")
    ax = axes[2]
    bins = np.linspace(0, 180, 61)
    for family in FAMILIES:
        ax.hist(reg_errors[seed, K, family], bins=bins, histtype="step", color=COLORS[family],
                label=family, lw=1.4)
    ax.set_xlabel("regressed orientation vs local mean (deg)")
    ax.set_ylabel("held-out query positions")
    ax.set_title(f"orientation regressed from position, K={K}", fontsize=9)
    ax.legend(fontsize=8)
    return save_figure(fig, out / f"{NAME}.png")


INTRO = __doc__
