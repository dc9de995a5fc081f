"""The Model tab's uPlot charts: log-likelihood per iteration and BIC against K.

Every series holds finite values only: uPlot's auto scale breaks on NaN (the BIC plot stayed
empty when the best-K marker was a NaN-padded series)."""

from __future__ import annotations

from typing import Any

import numpy as np
import viser.uplot as uplot

BIC_RGB = "#d62728"
BEST_RGB = "#2ca02c"


def _scales() -> dict:
    return {"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(auto=True)}


def _axes() -> tuple[uplot.Axis, ...]:
    # a wide y axis: log-likelihood and BIC ticks have many digits (uPlot clips them)
    return (uplot.Axis(), uplot.Axis(size=80))


def add_ll_plot(gui: Any) -> Any:
    return gui.add_uplot((np.array([0.0, 1.0]), np.array([0.0, 0.0])),
                         (uplot.Series(label="iteration"),
                          uplot.Series(label="log-likelihood", stroke="#1f77b4", width=2)),
                         title="log-likelihood per iteration", aspect=2.0, scales=_scales(),
                         axes=_axes())


def add_bic_plot(gui: Any) -> Any:
    return gui.add_uplot(
        (np.array([0.0, 1.0]), np.array([0.0, 0.0]), np.array([0.0, 0.0])),
        (uplot.Series(label="K"),
         uplot.Series(label="BIC", stroke=BIC_RGB, width=2,
                      points=uplot.Series_Points(show=True, size=5, fill=BIC_RGB)),
         uplot.Series(label="lowest BIC", stroke=BEST_RGB, width=1, dash=(6.0, 4.0))),
        title="BIC against K (lower is better)", aspect=2.0, scales=_scales(), axes=_axes())


def set_ll_plot(handle: Any, history: list[float] | tuple[float, ...]) -> None:
    """Log-likelihood per iteration (uPlot needs two points at least)."""
    y = np.asarray(history, dtype=float)
    y = y[np.isfinite(y)]
    if y.size == 0:
        return
    if y.size == 1:
        y = np.repeat(y, 2)
    handle.data = (np.arange(1, y.size + 1, dtype=float), y)


def bic_series(scores: list[tuple[int, float]]) -> tuple[np.ndarray, ...]:
    """``(K, BIC, lowest BIC)``: the curve and a dashed line at its minimum, all finite."""
    k = np.array([s[0] for s in scores], dtype=float)
    b = np.array([s[1] for s in scores], dtype=float)
    keep = np.isfinite(b)
    k, b = k[keep], b[keep]
    if k.size == 1:
        k, b = np.array([k[0] - 0.5, k[0] + 0.5]), np.repeat(b, 2)
    return k, b, np.full_like(b, b.min())


def set_bic_plot(handle: Any, scores: list[tuple[int, float]]) -> None:
    if scores and np.isfinite([s[1] for s in scores]).any():
        handle.data = bic_series(scores)
