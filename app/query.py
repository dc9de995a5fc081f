"""The query: regress one variable on the others at the gizmo's pose and time. No viser.

Modes (labels are part of the interface):

- ``"Position → orientation"``: the gizmo's position (and the time slider, when time
  is modelled) in, the orientation and its covariance out;
- ``"Orientation → position"``: the gizmo's orientation (and time) in, the position out;
- ``"Time → pose"``: the time slider in, position and/or orientation out;
- ``"Density"``: no output, only the model density at the gizmo's pose (and time).

Every mode reports the log density of its inputs under the model's marginal and
compares it with the same density at the data, so a query outside the data (for a
robot: outside its reachable space) says so.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from qgmm import QGMM

from .drawing import sigma_angle_deg, sigma_length
from .modes import Modes, conditional_modes, mode_warning
from .readouts import orientation_lines, orientation_text, position_text

Array = NDArray[np.float64]

POS_TO_ORI = "Position → orientation"
ORI_TO_POS = "Orientation → position"
TIME_TO_POSE = "Time → pose"
DENSITY = "Density"
#: Modes listed in the readout (all are drawn).
LISTED_MODES = 4
#: Below this percentile of the data's density a query counts as outside the data.
OUTSIDE_PERCENTILE = 1.0


def available_modes(names: tuple[str, ...]) -> list[str]:
    """Query modes that make sense for a model over ``names``."""
    modes = []
    if "position" in names and "orientation" in names:
        modes += [POS_TO_ORI, ORI_TO_POS]
    if "time" in names and len(names) > 1:
        modes.append(TIME_TO_POSE)
    modes.append(DENSITY)
    return modes


def mode_variables(mode: str, names: tuple[str, ...]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``(inputs, outputs)`` of a mode for a model over ``names`` (outputs may be empty)."""
    with_time = ("time",) if "time" in names else ()
    if mode == POS_TO_ORI:
        return with_time + ("position",), ("orientation",)
    if mode == ORI_TO_POS:
        return with_time + ("orientation",), ("position",)
    if mode == TIME_TO_POSE:
        return ("time",), tuple(n for n in names if n != "time")
    if mode == DENSITY:
        return tuple(names), ()
    raise ValueError(f"unknown query mode {mode!r}; choose one of "
                     f"{[POS_TO_ORI, ORI_TO_POS, TIME_TO_POSE, DENSITY]}")


def reference_log_density(model: QGMM, inputs: tuple[str, ...], X_inputs: Array) -> Array:
    """Log density of the data's input columns ``X_inputs (n, d)`` under the marginal of
    ``inputs`` (sorted, for percentiles)."""
    marginal = model if tuple(model.space.names) == tuple(inputs) else model.marginal(list(inputs))
    return np.sort(marginal.score_samples(X_inputs))


@dataclass(frozen=True)
class QueryResult:
    """Outcome of one query (shapes for a single query; covariance over the outputs'
    tangent columns, m² and rad², world-frame rotation vectors)."""

    mode: str
    inputs: dict[str, Array]
    outputs: tuple[str, ...]
    mean: dict[str, Array]
    covariance: Array | None
    responsibilities: Array
    log_density: float
    percentile: float | None
    draw_position: Array  # where to draw the result frame (m)
    draw_wxyz: Array | None  # its orientation, when there is one
    cov_position: Array | None  # (3, 3) m²
    cov_rotation: Array | None  # (3, 3) rad²
    modes: Modes | None = None  # the conditional's significant modes (output orientation)
    time_origin: float | None = None  # absolute seconds of t = 0, for the readout
    origin_is_first: bool = False  # whether t = 0 is the first sample's time

    @property
    def label(self) -> str:
        """Short scene label of the answer."""
        what = {POS_TO_ORI: "regressed orientation", ORI_TO_POS: "regressed position",
                TIME_TO_POSE: "regressed pose"}.get(self.mode, "query")
        if self.outside:
            what += " (outside)"
        elif self.modes is not None and mode_warning(self) is not None:
            what += " (multimodal)"
        return what

    @property
    def outside(self) -> bool:
        return self.percentile is not None and self.percentile < OUTSIDE_PERCENTILE

    def to_dict(self) -> dict:
        """JSON-ready export of the query and its answer."""
        return {
            "format": "qgmm-query", "mode": self.mode,
            "conventions": "quaternions scalar first [w, x, y, z]; covariance over world-frame "
                           "rotation vectors (rad^2) and metres (m^2)",
            "inputs": {k: np.asarray(v).tolist() for k, v in self.inputs.items()},
            "outputs": {k: np.asarray(v).tolist() for k, v in self.mean.items()},
            "covariance": None if self.covariance is None else self.covariance.tolist(),
            "responsibilities": self.responsibilities.tolist(),
            "log_density": self.log_density,
            "density_percentile_of_data": self.percentile,
            "modes": None if self.modes is None else self.modes.to_dict(),
        }

    def to_json(self) -> bytes:
        return json.dumps(self.to_dict(), indent=1).encode("utf-8")


def run_query(model: QGMM, mode: str, position: Array, wxyz: Array, time: float,
              reference: Array | None = None, time_origin: float | None = None,
              origin_is_first: bool = False) -> QueryResult:
    """Answer a query in ``mode`` at the gizmo's ``position`` (m), ``wxyz`` and ``time``.

    ``reference`` is the sorted log density of the data under the same inputs'
    marginal (:func:`reference_log_density`); the result's ``percentile`` is the share
    of data points (in %) whose density is below the query's (ties counted half,
    :func:`density_percentile`). ``time_origin``: absolute
    seconds of t = 0 (``origin_is_first``: t = 0 is the first sample), for the readout.
    """
    names = tuple(model.space.names)
    ins, outs = mode_variables(mode, names)
    given = {"time": np.float64(time), "position": np.asarray(position, float),
             "orientation": np.asarray(wxyz, float)}
    inputs = {n: given[n] for n in ins}
    missing = [n for n in ins if n not in names]
    if missing:
        raise ValueError(f"mode {mode!r} needs {missing}, which the model does not have")
    if outs:
        pred = model.regress(inputs, output=list(outs))
        mean = {n: np.asarray(pred[n]) for n in outs}
        cov = np.asarray(pred.covariance)
        resp = np.asarray(pred.responsibilities)
        logd = float(pred.log_density)
    else:
        X = np.concatenate([np.atleast_1d(inputs[n]) for n in names])[None]
        marginal = model
        resp = marginal.predict_proba(X)[0]
        logd = float(marginal.score_samples(X)[0])
        mean, cov = {}, None
    out_space = model.space.subspace(outs) if outs else None
    cov_p = cov_r = None
    if out_space is not None and "position" in outs:
        t = out_space.tangent_columns("position")
        cov_p = cov[t, t]
    if out_space is not None and "orientation" in outs:
        t = out_space.tangent_columns("orientation")
        cov_r = cov[t, t]
    draw_pos = mean.get("position", inputs.get("position", np.asarray(position, float)))
    draw_wxyz = mean.get("orientation", inputs.get("orientation"))
    pct = None
    if reference is not None and len(reference):
        pct = density_percentile(reference, logd)
    modes = conditional_modes(model, inputs, outs) if "orientation" in outs else None
    return QueryResult(mode, inputs, outs, mean, cov, resp, logd, pct,
                       np.asarray(draw_pos, float), None if draw_wxyz is None
                       else np.asarray(draw_wxyz, float), cov_p, cov_r, modes, time_origin,
                       bool(origin_is_first))


def density_percentile(reference: Array, log_density: float) -> float:
    """Share (%) of the data's points whose log density (``reference``, sorted) is below
    ``log_density``, ties counted half (mid-rank); values equal up to round-off (1e-9
    relative) are ties. Data whose points all have one density (a robot link that does not
    move gives one pose many times) puts a query at that pose at the 50th percentile, not
    below every point."""
    tol = 1e-9 * max(1.0, abs(float(log_density)))
    below = np.searchsorted(reference, log_density - tol, side="left")
    up_to = np.searchsorted(reference, log_density + tol, side="right")
    return float(100.0 * (below + up_to) / (2 * len(reference)))


def readout(result: QueryResult, region: str = "the data", top: int = 3) -> str:
    """Markdown readout: inputs, the regressed value (quaternion, roll/pitch/yaw and
    axis-angle in degrees), its 1-sigma size, the conditional's modes with a warning when the
    blended answer is not representative, the responsibilities and the density."""
    lines = [f"**{result.mode}**", ""]
    ins = []
    for n, v in result.inputs.items():
        v = np.atleast_1d(v)
        if n == "time":
            ins.append(f"t = {v[0]:.3f} s")
        elif n == "position":
            ins.append("position " + position_text(v))
        else:
            ins.append("orientation " + orientation_text(v))
    lines += ["Given " + "; ".join(ins) + ".", ""]
    warning = mode_warning(result)
    if warning is not None:
        lines += [f"⚠ **{warning}**", ""]
    if "orientation" in result.mean:
        q = result.mean["orientation"]
        lines += orientation_lines(q)
        lines.append(f"- 1σ angle: {sigma_angle_deg(result.cov_rotation):.2f}° (widest axis)")
    if "position" in result.mean:
        lines.append("- Position: " + position_text(result.mean["position"]))
        lines.append(f"- 1σ length: {1000 * sigma_length(result.cov_position):.1f} mm "
                     "(widest axis)")
    if "time" in result.mean:
        lines.append(f"- Time: {float(np.atleast_1d(result.mean['time'])[0]):.3f} s")
    if result.modes is not None and len(result.modes.weights) > 1:
        lines.append("- Modes (weight, orientation, 1σ):")
        m = result.modes
        for w, q, s in zip(m.weights[:LISTED_MODES], m.wxyz, m.sigma_deg, strict=False):
            lines.append(f"  - {100 * w:.0f}%: {orientation_text(q).split(' · q ')[0]}, "
                         f"1σ {s:.1f}°")
        if len(m.weights) > LISTED_MODES:
            rest = m.weights[LISTED_MODES:]
            lines.append(f"  - and {len(rest)} more ({100 * rest.sum():.0f}% in all)")
    order = np.argsort(result.responsibilities)[::-1][:top]
    lines.append("- Responsibilities: " + " · ".join(
        f"#{k} {result.responsibilities[k]:.2f}" for k in order))
    lines.append(density_line(result, region))
    if result.time_origin is not None and "time" in result.inputs:
        first = "the first sample, " if result.origin_is_first else ""
        lines.append(f"- t = 0 is {first}absolute {result.time_origin:.3f} s")
    return "\n".join(lines)


def density_line(result: QueryResult, region: str = "the data") -> str:
    """The readout's density line. The comparison is of the model's density of the inputs
    (their marginal) at the query with the same density at the data's points: the query is
    outside ``region`` *as the model sees it* below the 1st percentile."""
    dens = f"- Model density of the inputs: log p = {result.log_density:.2f}"
    if result.percentile is None:
        return dens
    if result.outside:
        share = "all" if result.percentile == 0 else f"{100 - result.percentile:.1f}%"
        return dens + (f", lower than at {share} of the data's points: **outside {region}** "
                       "as modelled")
    return dens + (f", higher than at {result.percentile:.0f}% of the data's points: inside "
                   f"{region} as modelled")
