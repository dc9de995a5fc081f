"""Experiment 1 (docs/model.md#experiment-rotation): learning a rotation from an angle.

Input ``t`` in ``[0, 2π)``, output the rotation ``R(t)`` of a closed path in
SO(3). Training data: ``N`` values of ``t`` drawn uniformly, each rotation
perturbed by a world-frame rotation vector drawn from ``N(0, σ² I₃)``
(``σ = 2°`` per axis), and the quaternion taken from the noisy rotation
*matrix* (so ``w >= 0``, as a sensor reports it). Two paths:

- ``z-turn``: the full turn about z, ``R_z(t)``;
- ``tilted-wobble``: the full turn about the tilted axis ``(1, 1, 1)/√3``
  followed by a wobble of ``0.6 sin(2t)`` rad (34°) about x, so the path leaves
  every coordinate plane; like the z turn it passes through 180° at ``t = π``,
  where the canonical (``w >= 0``) quaternion jumps to its antipode.

Each family (QGMM, raw-quaternion GMM, TRGMM) is fitted on ``[t, orientation]``
with the same EM settings for ``K = 2..10`` and several seeds (the seed draws
the data and initialises EM); the orientation is regressed from ``t`` on a
dense grid and compared with the noise-free ``R(t)`` by the geodesic angle.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import quaternion as quat
from ..space import Space
from .common import COLORS, FAMILIES, FitLog, Reporter, Result, Table, fit_family, geodesic_deg

NAME = "rotation"
PATHS = {
    "z-turn": "full turn about z",
    "tilted-wobble": "full turn about (1,1,1)/√3 with a 34° wobble about x at twice the rate",
}
#: Short plot titles of the paths.
TITLES = {"z-turn": "full turn about z", "tilted-wobble": "turn about (1,1,1)/√3 + 34° wobble"}
SPACE = Space(t=1, orientation="quaternion")
_TILTED_AXIS = np.array([1.0, 1.0, 1.0]) / np.sqrt(3.0)
_WOBBLE = 0.6  # rad


def true_rotation(path: str, t: np.ndarray) -> np.ndarray:
    """Noise-free orientation ``(M, 4)`` (canonical) of ``path`` at angles ``t (M,)`` (rad)."""
    t = np.asarray(t, dtype=float)
    if path == "z-turn":
        return quat.canonical(quat.from_rotvec(t[:, None] * np.array([0.0, 0.0, 1.0])))
    if path == "tilted-wobble":
        turn = quat.from_rotvec(t[:, None] * _TILTED_AXIS)
        wobble = quat.from_rotvec((_WOBBLE * np.sin(2.0 * t))[:, None] * np.array([1.0, 0, 0]))
        return quat.canonical(quat.multiply(turn, wobble))
    raise ValueError(f"unknown rotation path {path!r}; choose from {list(PATHS)}")


def make_data(path: str, n: int, noise_deg: float, rng: np.random.Generator) -> np.ndarray:
    """Training samples ``(n, 5)``: columns ``t, qw, qx, qy, qz`` (see module docs)."""
    t = rng.uniform(0.0, 2.0 * np.pi, n)
    noise = quat.from_rotvec(rng.normal(0.0, np.deg2rad(noise_deg), (n, 3)))
    noisy = quat.multiply(noise, true_rotation(path, t))
    q = quat.from_matrix(quat.to_matrix(noisy))  # w >= 0, as from a sensor's rotation matrix
    return np.column_stack([t, q])


def settings(quick: bool) -> dict:
    """The protocol's sizes; ``quick`` is the reduced run of the tests."""
    if quick:
        return {"n": 1000, "noise_deg": 2.0, "grid": 1000, "components": [2, 4, 6, 8, 10],
                "seeds": [0, 1]}
    return {"n": 1000, "noise_deg": 2.0, "grid": 3600, "components": list(range(2, 11)),
            "seeds": list(range(10))}


def run(quick: bool = False, out: Path | None = None, seeds: list[int] | None = None,
        callback=None, quiet: bool = False) -> Result:
    """Run the experiment; write tables and figures into ``out`` when given."""
    cfg = settings(quick)
    if seeds is not None:
        cfg["seeds"] = list(seeds)
    report = Reporter(NAME, callback, quiet)
    log = FitLog()
    grid = np.linspace(0.0, 2.0 * np.pi, cfg["grid"], endpoint=False)
    errors: dict[tuple[str, str, int, int], np.ndarray] = {}
    for p_index, path in enumerate(PATHS):
        truth = true_rotation(path, grid)
        for seed in cfg["seeds"]:
            X = make_data(path, cfg["n"], cfg["noise_deg"], np.random.default_rng([seed, p_index]))
            for K in cfg["components"]:
                for family in FAMILIES:
                    model = fit_family(family, SPACE, X, K, seed, log)
                    pred = model.regress({"t": grid[:, None]}, "orientation")
                    errors[path, family, K, seed] = geodesic_deg(pred.mean, truth)
            report(f"{path} seed {seed}: K={cfg['components']} fitted for all families")

    result = Result(NAME, seconds=report.elapsed())
    per_seed = Table("Per seed: geodesic error of the regressed orientation (deg)",
                     ["path", "family", "K", "seed", "mean", "worst"], show=False, digits=3)
    for (path, family, K, seed), err in errors.items():
        per_seed.add(path, family, K, seed, float(err.mean()), float(err.max()))

    fams = list(FAMILIES)
    short = {"QGMM": "QGMM", "raw-quaternion GMM": "raw", "TRGMM": "TRGMM"}
    cols = ["path", "K"]
    for f in fams:
        cols += [f"{short[f]} mean", f"{short[f]} worst"]
    summary_table = Table(
        f"Geodesic error (deg) on a grid of {cfg['grid']} angles: mean over the grid averaged "
        f"over {len(cfg['seeds'])} seeds / worst over the grid, median over seeds",
        cols)
    worst_table = Table("Worst-case error (deg): max over the grid, then max over seeds",
                        ["path", "K"] + [short[f] for f in fams])
    stats: dict = {}
    for path in PATHS:
        for K in cfg["components"]:
            row: list = [path, K]
            wrow: list = [path, K]
            for f in fams:
                means = np.array([errors[path, f, K, s].mean() for s in cfg["seeds"]])
                worsts = np.array([errors[path, f, K, s].max() for s in cfg["seeds"]])
                stats[path, f, K] = {"mean": float(means.mean()),
                                     "worst_median": float(np.median(worsts)),
                                     "worst_max": float(worsts.max()),
                                     "worst_min": float(worsts.min())}
                row += [float(means.mean()), float(np.median(worsts))]
                wrow.append(float(worsts.max()))
            summary_table.add(*row)
            worst_table.add(*wrow)

    thresholds = [("worst < 5°", "worst_median", 5.0), ("worst < 2°", "worst_median", 2.0),
                  ("mean < 0.5°", "mean", 0.5)]
    comp_table = Table("Fewest components reaching an accuracy (median over seeds; "
                       "'>' means not reached in the K range)",
                       ["path", "family"] + [t[0] for t in thresholds])
    for path in PATHS:
        for f in fams:
            row = [path, f]
            for _, key, limit in thresholds:
                ok = [K for K in cfg["components"] if stats[path, f, K][key] < limit]
                row.append(str(min(ok)) if ok else f">{max(cfg['components'])}")
            comp_table.add(*row)

    result.tables = {"summary": summary_table, "worst": worst_table,
                     "components": comp_table, "per_seed": per_seed}
    result.summary = {"stats": stats, "config": cfg}
    result.notes = [
        f"- Data: N={cfg['n']} samples per path and seed, t uniform in [0, 2π), "
        f"{cfg['noise_deg']}° (per axis) rotation-vector noise, quaternions from the noisy "
        "rotation matrices (w >= 0). Error against the noise-free rotation.",
        "- Paths: " + "; ".join(f"`{k}`: {v}" for k, v in PATHS.items()) + ".",
        "- Every family: " + _settings_text() + "; the seed draws the data and initialises EM.",
        *log.lines(),
    ]
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        result.figures = [_plot_vs_k(stats, cfg, out), _plot_along(errors, grid, cfg, out)]
    report("done")
    result.seconds = report.elapsed()
    return result


def _settings_text() -> str:
    from .common import FIT_SETTINGS

    return ", ".join(f"{k}={v}" for k, v in FIT_SETTINGS.items())


def _plot_vs_k(stats: dict, cfg: dict, out: Path) -> Path:
    from .common import pyplot, save_figure

    plt = pyplot()
    fig, axes = plt.subplots(2, len(PATHS), figsize=(5.5 * len(PATHS), 7), sharex=True)
    Ks = cfg["components"]
    for j, path in enumerate(PATHS):
        for i, (key, label) in enumerate([("mean", "mean error (deg)"),
                                          ("worst_median", "worst error (deg)")]):
            ax = axes[i, j]
            for f in FAMILIES:
                y = [stats[path, f, K][key] for K in Ks]
                ax.plot(Ks, y, "o-", color=COLORS[f], label=f)
                if key == "worst_median":
                    lo = [stats[path, f, K]["worst_min"] for K in Ks]
                    hi = [stats[path, f, K]["worst_max"] for K in Ks]
                    ax.fill_between(Ks, lo, hi, color=COLORS[f], alpha=0.15)
            ax.set_yscale("log")
            ax.set_ylabel(label)
            ax.grid(True, which="both", alpha=0.3)
            if i == 0:
                ax.set_title(f"{path}: {TITLES[path]}", fontsize=9)
            else:
                ax.set_xlabel("components K")
    axes[0, 0].legend()
    fig.suptitle(f"Learning a rotation: regression error vs K (median over {len(cfg['seeds'])} "
                 "seeds; band: min-max over seeds)", fontsize=10)
    return save_figure(fig, out / f"{NAME}_error_vs_K.png")


def _plot_along(errors: dict, grid: np.ndarray, cfg: dict, out: Path) -> Path:
    from .common import pyplot, save_figure

    plt = pyplot()
    K = 4 if 4 in cfg["components"] else cfg["components"][0]
    seed = cfg["seeds"][0]
    fig, axes = plt.subplots(1, len(PATHS), figsize=(5.5 * len(PATHS), 3.6))
    for ax, path in zip(np.atleast_1d(axes), PATHS, strict=True):
        for f in FAMILIES:
            ax.plot(np.rad2deg(grid), np.maximum(errors[path, f, K, seed], 1e-3), color=COLORS[f],
                    label=f, lw=1)
        ax.set_yscale("log")
        ax.set_xlabel("input angle t (deg)")
        ax.set_ylabel("error (deg)")
        ax.set_title(f"{path}, K={K}, seed {seed}", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    np.atleast_1d(axes)[0].legend(fontsize=8)
    return save_figure(fig, out / f"{NAME}_error_along_path.png")


INTRO = __doc__
