"""The conditional's modes: the mixture of the output orientation given one query, reduced to
its significant, distinct modes, and a warning when the single blended answer (GMR's mean)
does not represent it. Plain Python, no viser.

The conditional mixture is ``QGMM.condition(inputs, output)``: weights are the components'
responsibilities for the inputs, with per-component conditional means and covariances.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from qgmm import QGMM
from qgmm import quaternion as quat

if TYPE_CHECKING:
    from .query import QueryResult

Array = NDArray[np.float64]

#: Conditional components lighter than this are not drawn or listed as modes.
MODE_MIN_WEIGHT = 0.05
#: Components whose conditional mean orientations are closer than this (degrees) are one mode.
MODE_MERGE_DEG = 20.0
#: The blended answer is "not representative" above this 1-sigma (degrees) ...
WARN_SIGMA_DEG = 45.0
#: ... or when a second mode weighs more than this.
WARN_SECOND_MODE = 0.20


@dataclass(frozen=True)
class Modes:
    """Significant modes, heaviest first: ``weights (M,)`` (summing to at most 1),
    ``wxyz (M, 4)`` mean orientations, ``sigma_deg (M,)`` widest 1σ angle of each,
    ``positions (M, 3)`` m or None (when the position is an output too)."""

    weights: Array
    wxyz: Array
    sigma_deg: Array
    positions: Array | None = None

    def to_dict(self) -> dict:
        return {"weights": self.weights.tolist(), "orientations_wxyz": self.wxyz.tolist(),
                "sigma_deg": self.sigma_deg.tolist(),
                "positions": None if self.positions is None else self.positions.tolist()}


def conditional_mixture(model: QGMM, inputs: dict, outputs: tuple[str, ...]
                        ) -> tuple[Array, Array, Array, object]:
    """``(weights (K,), means (K, a_out), full covariances (K, t_out, t_out), out_space)`` of
    the outputs given one query ``inputs`` (``QGMM.condition``)."""
    cond = model.condition(inputs, output=list(outputs))
    cov = cond.covariances_
    if cond.covariance_type == "diag":
        cov = np.stack([np.diag(c) for c in cov])
    return cond.weights_, cond.means_, cov, cond.space


def conditional_modes(model: QGMM, inputs: dict, outputs: tuple[str, ...]) -> Modes | None:
    """The significant, distinct orientation modes of the conditional (None without an
    orientation output)."""
    if "orientation" not in outputs:
        return None
    w, means, covs, space = conditional_mixture(model, inputs, outputs)
    q = quat.canonical(means[:, space.columns("orientation")])
    t = space.tangent_columns("orientation")
    sig = np.degrees(np.sqrt(np.maximum(np.linalg.eigvalsh(covs[:, t, t])[:, -1], 0.0)))
    pos = means[:, space.columns("position")] if "position" in space.names else None
    order = np.argsort(w)[::-1]
    kept: list[list[int]] = []
    for k in order:
        if w[k] < MODE_MIN_WEIGHT:
            break
        for group in kept:
            if np.degrees(quat.angle(q[group[0]], q[k])) < MODE_MERGE_DEG:
                group.append(k)
                break
        else:
            kept.append([k])
    if not kept:
        kept = [[int(order[0])]]
    weights = np.array([w[g].sum() for g in kept])
    return Modes(weights, q[[g[0] for g in kept]], sig[[g[0] for g in kept]],
                 None if pos is None else pos[[g[0] for g in kept]])


def mode_warning(result: QueryResult) -> str | None:
    """Why the single blended answer does not represent the conditional, or None."""
    from .drawing import sigma_angle_deg

    parts = []
    if result.cov_rotation is not None:
        s = sigma_angle_deg(result.cov_rotation)
        if s > WARN_SIGMA_DEG:
            parts.append(f"1σ is {s:.0f}° (above {WARN_SIGMA_DEG:.0f}°)")
    m = result.modes
    if m is not None and len(m.weights) > 1 and m.weights[1] > WARN_SECOND_MODE:
        parts.append(f"a second mode holds {100 * m.weights[1]:.0f}% of the weight")
    if not parts:
        return None
    return ("The blended answer is not representative: " + "; ".join(parts)
            + ". See the modes below.")
