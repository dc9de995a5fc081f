"""Model files: one JSON document per fitted ``QGMM``.

Format ``qgmm-model``, version 1::

    {"format": "qgmm-model", "version": 1,
     "conventions": {...},                       # fixed strings, checked on load
     "space": [["position", 3], ["orientation", "quaternion"]],
     "n_components": K, "covariance_type": "full",
     "hyperparameters": {"reg_covar": ..., ...},
     "weights": [...], "means": [[...]], "covariances": [[[...]]],
     "fit": {"converged": true, "n_iter": 12, "lower_bound": ..., "history": [...]}}

Floats are written with Python's shortest round-trip ``repr``, so a save/load
round trip is bit-identical. Anything else (another format or version, missing
keys, wrong shapes, non-finite numbers, a quaternion mean that is not unit)
raises ``ValueError`` naming the file and the problem.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import IO, Any

import numpy as np

from .mixture import QGMM
from .space import Space

FORMAT = "qgmm-model"
VERSION = 1
CONVENTIONS = {
    "quaternion": "scalar first [w, x, y, z], Hamilton product, unit norm",
    "tangent": "world-frame rotation vector log_map(mu, q) = 2 log(q * conj(mu)), radians",
    "density": "Gaussian in tangent coordinates, not renormalised on SO(3)",
}
_HYPER = ("reg_covar", "tol", "max_iter", "n_init", "init_params", "chunk_size", "karcher_steps")

PathLike = str | os.PathLike


def model_to_dict(model: QGMM) -> dict[str, Any]:
    """The JSON-ready document of a fitted model."""
    model._check_fitted()
    return {
        "format": FORMAT,
        "version": VERSION,
        "conventions": dict(CONVENTIONS),
        "space": [[n, s] for n, s in model.space.to_dict().items()],
        "n_components": int(model.n_components),
        "covariance_type": model.covariance_type,
        "hyperparameters": {h: _plain(getattr(model, h)) for h in _HYPER},
        "random_state": model.random_state if isinstance(model.random_state, int) else None,
        "weights": model.weights_.tolist(),
        "means": model.means_.tolist(),
        "covariances": model.covariances_.tolist(),
        "fit": {
            "converged": bool(getattr(model, "converged_", False)),
            "n_iter": int(getattr(model, "n_iter_", 0)),
            "lower_bound": float(getattr(model, "lower_bound_", float("nan"))),
            "history": [float(v) for v in getattr(model, "history_", [])],
        },
    }


def _plain(value):
    return value.item() if isinstance(value, np.generic) else value


def save_model(model: QGMM, path_or_file: PathLike | IO[str]) -> None:
    """Write ``model`` as JSON to a path or an open text file."""
    text = json.dumps(model_to_dict(model), allow_nan=True, indent=1)
    if hasattr(path_or_file, "write"):
        path_or_file.write(text)
    else:
        Path(path_or_file).write_text(text, encoding="utf-8")


def load(path_or_file: PathLike | IO[str] | bytes) -> QGMM:
    """Read a model file written by :meth:`QGMM.save` (a path, open file or bytes)."""
    if isinstance(path_or_file, bytes):
        source, text = "<bytes>", path_or_file.decode("utf-8", errors="replace")
    elif hasattr(path_or_file, "read"):
        source, text = getattr(path_or_file, "name", "<file>"), path_or_file.read()
    else:
        source = str(path_or_file)
        try:
            text = Path(path_or_file).read_text(encoding="utf-8")
        except OSError as exc:
            raise ValueError(f"{source}: cannot read model file ({exc.strerror})") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{source}: not a qgmm model file (invalid JSON at line {exc.lineno}, "
                         f"column {exc.colno}: {exc.msg})") from None
    return model_from_dict(doc, source)


def model_from_dict(doc: Any, source: str = "<model>") -> QGMM:
    """Build a fitted ``QGMM`` from a model document, checking everything."""
    def fail(msg: str) -> ValueError:
        return ValueError(f"{source}: {msg}")

    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise fail(f"not a qgmm model file (expected \"format\": \"{FORMAT}\")")
    if doc.get("version") != VERSION:
        raise fail(f"model file version {doc.get('version')!r} is not supported "
                   f"(this qgmm reads version {VERSION})")
    missing = [k for k in ("space", "n_components", "covariance_type", "weights", "means",
                           "covariances") if k not in doc]
    if missing:
        raise fail(f"damaged model file: missing {missing}")
    if doc.get("conventions", CONVENTIONS) != CONVENTIONS:
        raise fail("model file uses other conventions than this qgmm: "
                   f"{doc.get('conventions')!r}")
    try:
        space = Space(**{str(n): s for n, s in doc["space"]})
    except (TypeError, ValueError) as exc:
        raise fail(f"damaged model file: bad space {doc['space']!r} ({exc})") from None
    K, ctype = doc["n_components"], doc["covariance_type"]
    hyper = doc.get("hyperparameters", {})
    kwargs = {"random_state": doc.get("random_state"),
              **{h: hyper[h] for h in _HYPER if h in hyper}}
    try:
        QGMM(space, K, covariance_type=ctype, **kwargs)  # checks K and the hyperparameters first
    except (TypeError, ValueError) as exc:
        raise fail(f"damaged model file: {exc}") from None
    D = space.tangent_dim
    cov_shape = (K, D) if ctype == "diag" else (K, D, D)
    weights = _array(doc["weights"], (K,), "weights", fail)
    means = _array(doc["means"], (K, space.ambient_dim), "means", fail)
    covs = _array(doc["covariances"], cov_shape, "covariances", fail)
    if np.any(weights < 0) or abs(weights.sum() - 1.0) > 1e-9:
        raise fail("damaged model file: weights must be non-negative and sum to 1")
    for name in space.quaternion_names:
        norms = np.linalg.norm(means[:, space.columns(name)], axis=1)
        if np.any(np.abs(norms - 1.0) > 1e-9):
            raise fail(f"damaged model file: mean of {name!r} is not a unit quaternion")
    try:
        model = QGMM.from_parameters(space, weights, means, covs, ctype, **kwargs)
    except (TypeError, ValueError) as exc:
        raise fail(f"damaged model file: {exc}") from None
    fit = doc.get("fit", {})
    model.converged_ = bool(fit.get("converged", False))
    model.n_iter_ = int(fit.get("n_iter", 0))
    model.lower_bound_ = float(fit.get("lower_bound", float("nan")))
    model.history_ = [float(v) for v in fit.get("history", [])]
    return model


def _array(value, shape, what, fail) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise fail(f"damaged model file: {what} is not a numeric array") from None
    if arr.shape != shape:
        raise fail(f"damaged model file: {what} has shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(arr)):
        raise fail(f"damaged model file: {what} has non-finite values")
    return arr
