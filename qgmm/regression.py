"""Gaussian mixture regression (GMR) on Euclidean and quaternion variables.

For a query ``x_I`` (method.md §3):

1. responsibilities ``h_k ∝ pi_k N(z_k^I; 0, Σ_k^II)``, with ``z_k^I`` the
   input part of the tangent vector at component ``k``;
2. per component, in its own chart: ``u_k = Σ_k^OI (Σ_k^II)⁻¹ z_k^I`` and
   ``S_k = Σ_k^OO - Σ_k^OI (Σ_k^II)⁻¹ Σ_k^IO``; predicted point
   ``y_k = exp(mean_k^O, u_k)``;
3. blend the *points*: Euclidean outputs ``Σ h_k y_k``, quaternion outputs by
   the weighted Markley average of the ``y_k`` (blending points, not tangent
   vectors, never crosses the cut locus);
4. covariance at the blend: ``Σ h_k (A_k S_k A_kᵀ + d_k d_kᵀ)``, ``d_k`` the
   tangent vector from the blend to ``y_k`` and ``A_k`` the parallel transport
   from ``y_k`` to the blend (identity on Euclidean blocks).

The per-(inputs, outputs) matrices are computed once per fitted model and
cached, so a single query costs a few dozen small numpy operations.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import gaussian
from . import quaternion as quat
from .space import Space
from .tangent import exp_at, log_at_means, log_from

Array = NDArray[np.float64]

#: Queries per batch inside ``regress``: bounds the (K, M, d, d) temporaries.
QUERY_CHUNK = 8192


@dataclass(frozen=True)
class Regression:
    """Result of :meth:`QGMM.regress`.

    Attributes
    ----------
    mean : (M, a_out) predicted outputs (canonical quaternions, scalar first),
        or (a_out,) for a single unbatched query.
    covariance : (M, t_out, t_out) covariance in the tangent space at ``mean``
        (world-frame rotation vectors, rad², for quaternion outputs).
    responsibilities : (M, K) weight of each component for each query.
    log_density : (M,) log density of the inputs under the model's marginal
        over the input variables (low values: the query is far from the data).
    output_space : the ``Space`` of the outputs (column layout of ``mean``).
    """

    mean: Array
    covariance: Array
    responsibilities: Array
    log_density: Array
    output_space: Space

    def __getitem__(self, name: str) -> Array:
        """Mean of one output variable, e.g. ``pred["orientation"]``."""
        return self.mean[..., self.output_space.columns(name)]


@dataclass(frozen=True)
class _Conditioner:
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    log_pi: Array  # (K,)
    means_in: Array  # (K, a_in)
    means_out: Array  # (K, a_out)
    prec_in: Array  # (K, t_in, t_in) precision Cholesky of Σ_II
    log_det_in: Array  # (K,)
    gain_t: Array  # (K, t_in, t_out): (Σ_OI Σ_II⁻¹)ᵀ
    cond_cov: Array  # (K, t_out, t_out)


def _conditioner(model, inputs: tuple[str, ...], outputs: tuple[str, ...]) -> _Conditioner:
    key = (inputs, outputs, id(model.means_), id(model.covariances_), id(model.weights_))
    cache = model.__dict__.setdefault("_conditioners", {})
    if key in cache:
        return cache[key]
    space: Space = model.space
    ti, to = space.tangent_index(inputs), space.tangent_index(outputs)
    cov = gaussian.as_full(model.covariances_, model.covariance_type)
    s_ii = cov[:, ti][:, :, ti]
    s_io = cov[:, ti][:, :, to]
    s_oo = cov[:, to][:, :, to]
    gain_t = np.linalg.solve(s_ii, s_io)  # (K, t_in, t_out) = Σ_II⁻¹ Σ_IO
    cond = s_oo - np.swapaxes(s_io, 1, 2) @ gain_t
    cond = 0.5 * (cond + np.swapaxes(cond, 1, 2))
    prec = gaussian.precision_cholesky(s_ii, "full")
    with np.errstate(divide="ignore"):
        log_pi = np.log(model.weights_)
    result = _Conditioner(
        inputs, outputs, log_pi,
        model.means_[:, space.ambient_index(inputs)],
        model.means_[:, space.ambient_index(outputs)],
        prec, gaussian.log_det_precision(prec, "full"), gain_t, cond,
    )
    if len(cache) > 32:
        cache.clear()
    cache[key] = result
    return result


def regress(model, inputs: Mapping[str, ArrayLike], output: str | Sequence[str]) -> Regression:
    """Condition a fitted ``QGMM`` on ``inputs`` and predict ``output`` (see module docs)."""
    space: Space = model.space
    if not isinstance(inputs, Mapping) or not inputs:
        raise ValueError("inputs must be a non-empty dict {variable name: values}")
    in_names = tuple(inputs)
    out_names = (output,) if isinstance(output, str) else tuple(output)
    if not out_names:
        raise ValueError("output must name at least one variable")
    for n in in_names + out_names:
        space.dim(n)  # raises a clear error for unknown names
    overlap = set(in_names) & set(out_names)
    if overlap:
        raise ValueError(f"variables {sorted(overlap)} are both inputs and outputs")
    single = all(np.ndim(inputs[n]) <= (0 if space.dim(n) == 1 else 1) for n in in_names)
    X = space.validate({n: np.atleast_1d(inputs[n]) if single else inputs[n] for n in in_names},
                       names=in_names, what="inputs")
    cond = _conditioner(model, in_names, out_names)
    out_space = space.subspace(out_names)
    parts = [_regress_chunk(space, cond, X[s:s + QUERY_CHUNK])
             for s in range(0, X.shape[0], QUERY_CHUNK)]
    mean, cov, resp, logd = (np.concatenate(p) for p in zip(*parts, strict=True))
    if single:
        mean, cov, resp, logd = mean[0], cov[0], resp[0], logd[0]
    return Regression(mean, cov, resp, logd, out_space)


def _regress_chunk(space: Space, c: _Conditioner, X: Array):
    Z = log_at_means(space, c.means_in, X, c.inputs)  # (K, M, t_in)
    log_joint = gaussian.log_density(Z, c.prec_in, "full", c.log_det_in) + c.log_pi[:, None]
    top = np.max(log_joint, axis=0)
    h = np.exp(log_joint - top)
    total = h.sum(axis=0)
    h /= total
    log_density = top + np.log(total)
    U = np.matmul(Z, c.gain_t)  # (K, M, t_out)
    Y = exp_at(space, c.means_out[:, None, :], U, c.outputs)  # (K, M, a_out)
    blend = _blend(space, c.outputs, Y, h)  # (M, a_out)
    D = log_from(space, blend[None], Y, c.outputs)  # (K, M, t_out)
    A = _transports(space, c.outputs, D)  # (K, M, t_out, t_out) or None
    if A is None:
        within = np.einsum("km,kij->mij", h, c.cond_cov)
    else:
        within = np.einsum("km,kmia,kab,kmjb->mij", h, A, c.cond_cov, A, optimize=True)
    spread = np.einsum("km,kmi,kmj->mij", h, D, D)
    return blend, within + spread, h.T, log_density


def _blend(space: Space, names: tuple[str, ...], Y: Array, h: Array) -> Array:
    """Weighted blend over components of predicted points ``Y (K, M, a)``, weights ``h (K, M)``."""
    out = np.empty(Y.shape[1:])
    a = 0
    for n in names:
        d = space.dim(n)
        block = Y[:, :, a:a + d]
        if space.is_quaternion(n):
            out[:, a:a + d] = blend_quaternions(block, h)
        else:
            out[:, a:a + d] = np.einsum("km,kmd->md", h, block)
        a += d
    return out


def blend_quaternions(q: Array, h: Array, max_power_steps: int = 30) -> Array:
    """Markley average over axis 0: ``q (K, M, 4)``, weights ``h (K, M)`` -> ``(M, 4)`` canonical.

    The top eigenvector of ``Σ_k h_k q_k q_kᵀ`` by power iteration from the
    sign-aligned weighted sum (a close start, so a few steps reach machine
    precision); queries that have not converged after ``max_power_steps`` (two
    nearly equal top eigenvalues) fall back to ``eigh``.
    """
    scatter = np.einsum("km,kmi,kmj->mij", h, q, q)  # (M, 4, 4)
    ref = q[np.argmax(h, axis=0), np.arange(q.shape[1])]  # (M, 4) highest-weight point
    signs = np.where(np.einsum("kmi,mi->km", q, ref) < 0.0, -1.0, 1.0)
    v = np.einsum("km,kmi->mi", h * signs, q)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    todo = np.arange(v.shape[0])
    for _ in range(max_power_steps):
        w = np.einsum("mij,mj->mi", scatter[todo], v[todo])
        w /= np.linalg.norm(w, axis=1, keepdims=True)
        moved = np.abs(w - v[todo] * np.sign(np.sum(w * v[todo], axis=1))[:, None]).max(axis=1)
        v[todo] = w
        todo = todo[moved > 1e-14]
        if todo.size == 0:
            break
    if todo.size:
        v[todo] = quat.markley_from_scatter(scatter[todo])
    return quat.canonical(v)


def _transports(space: Space, names: tuple[str, ...], D: Array) -> Array | None:
    """Block-diagonal transports from each ``y_k`` to the blend, ``(K, M, t, t)``.

    In the world chart, transport along the geodesic from ``g`` to ``h`` is the
    rotation by half the relative rotation: ``R(exp(log_map(g, h) / 2))``
    (equal to method.md's S³ formula, see ``quaternion.transport``). Here
    ``g = y_k`` and ``log_map(y_k, blend) = -d_k``.
    """
    if not space.subspace(names).quaternion_names:
        return None
    t = D.shape[-1]
    A = np.zeros((*D.shape[:-1], t, t))
    off = 0
    for n in names:
        if space.is_quaternion(n):
            half_back = quat.from_rotvec(-0.5 * D[..., off:off + 3])
            A[..., off:off + 3, off:off + 3] = quat.to_matrix(half_back)
            off += 3
        else:
            d = space.dim(n)
            idx = np.arange(off, off + d)
            A[..., idx, idx] = 1.0
            off += d
    return A
