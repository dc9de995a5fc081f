"""Shared pieces of the experiments: model families, fitting, metrics, tables and figures.

Every experiment fits the three families with the *same* settings
(:data:`FIT_SETTINGS`, plus the experiment's ``K``), so that no family is tuned
for or against. Tables are written as Markdown and CSV; figures as PNG with
matplotlib (imported only when a figure is drawn, with the Agg backend).
"""

from __future__ import annotations

import csv
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .. import quaternion as quat
from ..baselines import TRGMM, RawQuaternionGMM
from ..mixture import QGMM, ConvergenceWarning, DegenerateComponentWarning
from ..space import Space

Array = NDArray[np.float64]

#: The model families compared, in table order.
FAMILIES: dict[str, type] = {"QGMM": QGMM, "raw-quaternion GMM": RawQuaternionGMM, "TRGMM": TRGMM}

#: EM settings shared by every family in every experiment (only K varies).
FIT_SETTINGS = {"covariance_type": "full", "reg_covar": 1e-6, "tol": 1e-4, "max_iter": 200,
                "n_init": 3, "init_params": "kmeans++"}

#: Plot colour of each family.
COLORS = {"QGMM": "tab:blue", "raw-quaternion GMM": "tab:red", "TRGMM": "tab:green"}


class Cancelled(Exception):
    """The progress callback asked to stop."""


@dataclass
class FitLog:
    """Counts of EM warnings per family (reported, never hidden)."""

    not_converged: dict[str, int] = field(default_factory=dict)
    reseeded: dict[str, int] = field(default_factory=dict)
    fits: dict[str, int] = field(default_factory=dict)

    def note(self, family: str, caught: Sequence[warnings.WarningMessage]) -> None:
        self.fits[family] = self.fits.get(family, 0) + 1
        if any(issubclass(w.category, ConvergenceWarning) for w in caught):
            self.not_converged[family] = self.not_converged.get(family, 0) + 1
        if any(issubclass(w.category, DegenerateComponentWarning) for w in caught):
            self.reseeded[family] = self.reseeded.get(family, 0) + 1

    def lines(self) -> list[str]:
        out = []
        for fam, n in self.fits.items():
            out.append(f"- {fam}: {n} fits, {self.not_converged.get(fam, 0)} stopped at "
                       f"max_iter before reaching tol, {self.reseeded.get(fam, 0)} re-seeded a "
                       "dead component")
        return out


def fit_family(family: str, space: Space, X: Array, K: int, seed: int, log: FitLog,
               settings: dict | None = None):
    """Fit one family with the shared settings; EM warnings are counted in ``log``."""
    params = dict(FIT_SETTINGS if settings is None else settings)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = FAMILIES[family](space, K, random_state=seed, **params).fit(X)
    log.note(family, caught)
    return model


def geodesic_deg(p: Array, q: Array) -> Array:
    """Geodesic angle between rotations ``p`` and ``q`` (..., 4), in degrees."""
    return np.rad2deg(quat.angle(p, q))


def roc_auc(positive: Array, negative: Array) -> float:
    """Area under the ROC curve of a score that should be higher for ``positive``.

    The Mann-Whitney U statistic over all pairs, ties counted one half (mid-ranks).
    """
    from scipy.stats import rankdata

    positive, negative = np.asarray(positive, float), np.asarray(negative, float)
    if positive.size == 0 or negative.size == 0:
        raise ValueError("roc_auc needs at least one positive and one negative score")
    ranks = rankdata(np.concatenate([positive, negative]))
    n1, n0 = positive.size, negative.size
    return float((ranks[:n1].sum() - n1 * (n1 + 1) / 2.0) / (n1 * n0))


class Reporter:
    """Progress lines with elapsed time; the callback may return True to cancel."""

    def __init__(self, name: str, callback: Callable[[str], bool | None] | None = None,
                 quiet: bool = False) -> None:
        self.name, self.callback, self.quiet = name, callback, quiet
        self.start = time.perf_counter()

    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def __call__(self, message: str) -> None:
        line = f"[{self.name} {self.elapsed():7.1f}s] {message}"
        if not self.quiet:
            print(line, flush=True)
        if self.callback is not None and self.callback(line) is True:
            raise Cancelled(f"{self.name} cancelled: {message}")


# ------------------------------------------------------------------ tables
@dataclass
class Table:
    """A results table: column names and rows of values (str, int or float)."""

    title: str
    columns: list[str]
    rows: list[list] = field(default_factory=list)
    digits: int = 2
    #: False: written to CSV only (e.g. per-seed rows), not into the Markdown report.
    show: bool = True

    def add(self, *values) -> None:
        if len(values) != len(self.columns):
            raise ValueError(f"row {values} does not match columns {self.columns}")
        self.rows.append(list(values))

    def _fmt(self, v) -> str:
        if isinstance(v, (float, np.floating)):
            if not np.isfinite(v):
                return "n/a" if np.isnan(v) else str(v)
            return f"{v:.{self.digits}f}"
        return str(v)

    def markdown(self) -> str:
        head = "| " + " | ".join(self.columns) + " |"
        sep = "|" + "|".join("---" if i == 0 else "---:" for i in range(len(self.columns))) + "|"
        body = ["| " + " | ".join(self._fmt(v) for v in row) + " |" for row in self.rows]
        return "\n".join([head, sep, *body])

    def text(self) -> str:
        cells = [self.columns] + [[self._fmt(v) for v in row] for row in self.rows]
        widths = [max(len(r[i]) for r in cells) for i in range(len(self.columns))]
        lines = ["  ".join(c.ljust(w) if i == 0 else c.rjust(w)
                           for i, (c, w) in enumerate(zip(r, widths, strict=True))) for r in cells]
        lines.insert(1, "  ".join("-" * w for w in widths))
        return f"{self.title}\n" + "\n".join(lines)

    def write_csv(self, path: Path) -> None:
        with open(path, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(self.columns)
            for row in self.rows:
                writer.writerow([repr(float(v)) if isinstance(v, (float, np.floating)) else v
                                 for v in row])


@dataclass
class Result:
    """What an experiment produced: tables, figures, notes and its run time."""

    name: str
    tables: dict[str, Table] = field(default_factory=dict)
    figures: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    seconds: float = 0.0
    command: str = ""


def write_result(result: Result, out: Path, intro: str) -> Path:
    """Write ``<name>.md`` (all tables, notes, figures) and one CSV per table into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    parts = [f"# Experiment: {result.name}", "", intro.strip(), ""]
    if result.command:
        parts += [f"Command: `{result.command}` ({result.seconds:.0f} s on this run).", ""]
    for key, table in result.tables.items():
        csv_name = f"{result.name}_{key}.csv"
        table.write_csv(out / csv_name)
        if table.show:
            parts += [f"## {table.title}", "", table.markdown(), ""]
        parts += [f"CSV ({table.title}): [{csv_name}]({csv_name})", ""]
    if result.notes:
        parts += ["## Notes", "", *result.notes, ""]
    for fig in result.figures:
        parts += [f"![{fig.stem}]({fig.name})", ""]
    path = out / f"{result.name}.md"
    path.write_text("\n".join(parts))
    return path


def pyplot():
    """matplotlib's pyplot with the non-interactive Agg backend (imported on first use)."""
    try:
        import matplotlib
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError("figures need matplotlib: pip install 'qgmm[experiments]'") from exc
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: Path) -> Path:
    """Lay out, write as PNG (110 dpi) and close a matplotlib figure; returns ``path``."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
