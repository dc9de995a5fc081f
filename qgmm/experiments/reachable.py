"""Experiment 2 (docs/model.md#experiment-reachable): the reachable space of a 7-DoF arm.

Joint vectors are drawn uniformly within the joint limits of the bundled
7-DoF arm and mapped by forward kinematics to the hand pose (position in
metres + orientation quaternion): ``10^5`` samples by default, any number with
``--samples``. 80 % train each family (QGMM, raw-quaternion GMM, TRGMM, same
EM settings) for several ``K``; the other 20 % are held out. Measured:

1. **Held-out log-likelihood** (mean per sample). Each family's density is in
   its own measure (per m³·rad³ for QGMM, per m³ and unit of R^4 or R^6 for the
   baselines), so compare it *within* a family (across K), not across them.
2. **Reachable vs unreachable (ROC-AUC)** of the full-pose density, held-out
   reachable poses against two sets of made-up poses, each as large as the
   held-out set:

   - *box*: positions uniform in the bounding box of the training positions,
     orientations uniform (Haar) — kept only if no pose of a fresh reference
     sample of the reachable space lies within 5 cm (so they are unreachable
     by position, up to the reference sample's resolution);
   - *orientation*: the positions of held-out reachable poses with uniform
     random orientations, kept only if no reference pose lies within both
     5 cm and 30° (so they are mostly unreachable by orientation alone: the
     test that needs a good orientation model).
3. **Orientation regressed from position** at held-out positions: the
   geodesic angle to the held-out pose's own orientation (one of many that are
   reachable there), to the local mean orientation (Markley mean of the 50
   reference poses nearest in position), and to the nearest reference
   orientation within 5 cm (0 means the predicted pose is itself reachable).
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

NAME = "reachable"
SPACE = Space(position=3, orientation="quaternion")
RADIUS = 0.05  # m: "near" in position for the unreachable filters and reachability
ANGLE_DEG = 30.0  # "near" in orientation for the orientation-unreachable filter
LOCAL_K = 50  # reference poses in the local mean orientation
NEIGHBOURS = 256  # reference poses looked at within RADIUS (nearest first)


def settings(quick: bool, samples: int | None = None) -> dict:
    """The protocol's sizes and shared EM settings (one restart: the data are large)."""
    fit = dict(FIT_SETTINGS, n_init=1)
    cfg: dict[str, Any]
    if quick:
        cfg = {"samples": 12_000, "reference": 200_000, "components": [6], "queries": 1000,
               "seeds": [0], "fit": fit}
    else:
        cfg = {"samples": 100_000, "reference": 1_000_000, "components": [8, 16, 32],
               "queries": 5000, "seeds": [0], "fit": fit}
    if samples is not None:
        cfg["samples"] = int(samples)
        cfg["reference"] = max(cfg["reference"], int(samples))
    return cfg


# ------------------------------------------------------------------ robot
def load_arm():
    """``(sample, description)`` of the bundled arm; ``sample(n, rng) -> (P (n,3), Q (n,4))``."""
    from ..assets import default_robot
    from ..robot import Robot

    path = default_robot()
    robot = Robot.from_urdf(path)

    def sample(n: int, rng: np.random.Generator):
        data = robot.sample_reachable(n, rng=rng)
        P = np.asarray(data.positions, float)
        return P, quat.canonical(np.asarray(data.quaternions, float))

    link = getattr(robot, "default_link", None) or getattr(robot, "end_effector", None)
    return sample, f"`{Path(path).name}` ({len(robot.joint_limits)} joints" + (
        f", link `{link}`)" if link else ")")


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


def make_negatives(kind: str, count: int, train_p: np.ndarray, held_p: np.ndarray, tree,
                   ref_q: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``(count, 7)`` unreachable poses of ``kind`` ``"box"`` or ``"orientation"`` (module docs)."""
    lo, hi = train_p.min(axis=0), train_p.max(axis=0)
    chunks, have = [], 0
    for _ in range(200):
        m = 4 * count
        if kind == "box":
            P = rng.uniform(lo, hi, (m, 3))
            Q = quat.random(m, rng)
            keep = ~_near_mask(tree, ref_q, P, None, 0.0)
        else:
            P = held_p[rng.integers(0, held_p.shape[0], m)]
            Q = quat.random(m, rng)
            keep = ~_near_mask(tree, ref_q, P, Q, ANGLE_DEG)
        chunks.append(np.column_stack([P[keep], Q[keep]]))
        have += int(keep.sum())
        if have >= count:
            break
    out = np.concatenate(chunks)
    if out.shape[0] < count:
        raise RuntimeError(f"could not make {count} {kind!r} unreachable poses "
                           f"(got {out.shape[0]})")
    return out[:count]


def run(quick: bool = False, out: Path | None = None, seeds: list[int] | None = None,
        samples: int | None = None, callback=None, quiet: bool = False) -> Result:
    """Run the experiment; write tables and figures into ``out`` when given."""
    from scipy.spatial import cKDTree

    cfg = settings(quick, samples)
    if seeds is not None:
        cfg["seeds"] = list(seeds)
    report = Reporter(NAME, callback, quiet)
    log = FitLog()
    sample, robot_text = load_arm()
    rows, curves, reg_errors = [], {}, {}
    neg_info = {}
    for seed in cfg["seeds"]:
        rng = np.random.default_rng([seed, 2])
        t0 = time.perf_counter()
        P, Q = sample(cfg["samples"], rng)
        ref_p, ref_q = sample(cfg["reference"], rng)
        t_fk = time.perf_counter() - t0
        X = np.column_stack([P, Q])
        order = rng.permutation(X.shape[0])
        n_train = int(0.8 * X.shape[0])
        train, held = X[order[:n_train]], X[order[n_train:]]
        tree = cKDTree(ref_p)
        n_neg = held.shape[0]
        negatives = {kind: make_negatives(kind, n_neg, train[:, :3], held[:, :3], tree, ref_q, rng)
                     for kind in ("box", "orientation")}
        report(f"seed {seed}: {X.shape[0]} + {ref_p.shape[0]} reference samples by FK in "
               f"{t_fk:.1f} s; {n_neg} held-out and {n_neg} x 2 unreachable poses")
        queries = held[: cfg["queries"]]
        _, local_idx = tree.query(queries[:, :3], k=LOCAL_K)
        local_mean = quat.weighted_mean(ref_q[local_idx])
        spread = geodesic_deg(local_mean[:, None, :], ref_q[local_idx])
        neg_info[seed] = {"fk_seconds": t_fk, "spread": float(np.median(spread)),
                          "local_radius": float(np.median(np.linalg.norm(
                              ref_p[local_idx[:, -1]] - queries[:, :3], axis=1)))}
        for K in cfg["components"]:
            for family in FAMILIES:
                t1 = time.perf_counter()
                model = fit_family(family, SPACE, train, K, seed, log, cfg["fit"])
                fit_s = time.perf_counter() - t1
                held_ll = model.score_samples(held)
                aucs = {}
                for kind, neg in negatives.items():
                    neg_ll = model.score_samples(neg)
                    aucs[kind] = roc_auc(held_ll, neg_ll)
                    curves[seed, K, family, kind] = (held_ll, neg_ll)
                pred = model.regress({"position": queries[:, :3]}, "orientation").mean
                err_true = geodesic_deg(pred, queries[:, 3:])
                err_local = geodesic_deg(pred, local_mean)
                near = _nearest_reachable_deg(tree, ref_q, queries[:, :3], pred)
                reg_errors[seed, K, family] = err_local
                rows.append({"seed": seed, "K": K, "family": family, "fit_s": fit_s,
                             "n_iter": model.n_iter_, "held_ll": float(held_ll.mean()),
                             "auc_box": aucs["box"], "auc_orientation": aucs["orientation"],
                             "err_true": float(np.median(err_true)),
                             "err_local": float(np.median(err_local)),
                             "err_local_p90": float(np.percentile(err_local, 90)),
                             "near": float(np.median(near)),
                             "near_reachable": float(np.mean(near == 0.0))})
                report(f"seed {seed} K={K} {family}: fit {fit_s:.1f} s ({model.n_iter_} it), "
                       f"AUC box {aucs['box']:.3f} orientation {aucs['orientation']:.3f}, "
                       f"regression vs local mean {np.median(err_local):.1f}°")

    result = Result(NAME)
    table = Table(
        f"Reachable space of the arm: {cfg['samples']} samples (80 % train), "
        f"{len(cfg['seeds'])} seed(s); medians over {cfg['queries']} held-out query positions",
        ["family", "K", "held-out log-lik (own measure)", "AUC box", "AUC orientation",
         "regr. vs own (deg)", "regr. vs local mean (deg)", "regr. vs local, p90",
         "to nearest reachable (deg)", "fit (s)"])
    for K in cfg["components"]:
        for family in FAMILIES:
            sel = [r for r in rows if r["K"] == K and r["family"] == family]
            avg = {k: float(np.mean([r[k] for r in sel])) for k in sel[0] if k not in ("family",)}
            table.add(family, K, avg["held_ll"], avg["auc_box"], avg["auc_orientation"],
                      avg["err_true"], avg["err_local"], avg["err_local_p90"], avg["near"],
                      avg["fit_s"])
    table.digits = 3
    per = Table("Per seed", list(rows[0]), [list(r.values()) for r in rows], digits=4, show=False)
    result.tables = {"summary": table, "per_seed": per}
    result.summary = {"rows": rows, "config": {k: v for k, v in cfg.items()}}
    fit_text = ", ".join(f"{k}={v}" for k, v in cfg["fit"].items())
    result.notes = [
        f"- Robot: {robot_text}; joint vectors uniform within the limits; "
        f"reference sample for the unreachable filters and local means: {cfg['reference']} "
        "further poses.",
        f"- Every family: {fit_text} (one restart for all: the data are large).",
        "- Orientation is not a function of position for this arm: the "
        f"{LOCAL_K} reference poses nearest to a query position (within a median "
        f"{1000 * np.median([v['local_radius'] for v in neg_info.values()]):.0f} mm) lie a "
        f"median {np.median([v['spread'] for v in neg_info.values()]):.0f}° from their own "
        "mean orientation, so every regressed mean is far from a particular held-out "
        "orientation; 'to nearest reachable' (0 when within 10° of a reference orientation "
        "within 5 cm) says whether the prediction is itself a reachable pose.",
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
        ax.set_title(f"reachable vs '{kind}' unreachable, K={K}", fontsize=9)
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
