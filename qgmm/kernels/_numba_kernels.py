"""Python entry points of the numba backend: qgmm objects in, numpy arrays out.

Every function mirrors one numpy code path (named in its docstring) and
returns the same quantities, so the callers only choose where to get them.
"""

from __future__ import annotations

from contextlib import contextmanager

import numba
import numpy as np

from . import _codegen, call_lock
from . import _em_numba as em

#: Work below which kernels run on the calling thread only: sample-component pairs (EM,
#: scoring), queries (regression), configurations (FK). Thread start-up and barrier waits
#: cost more than they save on small problems, and much more on an oversubscribed machine.
PARALLEL_MIN_PAIRS = 1 << 18
PARALLEL_MIN_QUERIES = 1024
PARALLEL_MIN_CONFIGURATIONS = 16384


@contextmanager
def _threads(parallel: bool):
    """Hold ``call_lock``; run on one thread unless ``parallel``."""
    with call_lock:
        before = numba.get_num_threads()
        if parallel or before == 1:
            yield
            return
        numba.set_num_threads(1)
        try:
            yield
        finally:
            numba.set_num_threads(before)


class _Layout:
    """Integer description of a ``Space`` (or a subset of its variables) for the kernels."""

    def __init__(self, space, names=None) -> None:
        names = space.names if names is None else tuple(names)
        kinds, aoff, toff, dims, ecols, qcols = [], [], [], [], [], []
        variables = []
        a = t = 0
        for v in names:
            d = space.dim(v)
            quat = space.is_quaternion(v)
            variables.append((quat, a, t, d))
            kinds.append(1 if quat else 0)
            aoff.append(a)
            toff.append(t)
            dims.append(d)
            if quat:
                qcols.append(a)
            else:
                ecols.extend(range(a, a + d))
            a += d
            t += 3 if quat else d
        as_int = lambda v: np.asarray(v, dtype=np.int64)  # noqa: E731
        self.kinds, self.aoff, self.toff, self.dims = map(as_int, (kinds, aoff, toff, dims))
        self.ecols, self.qcols = as_int(ecols), as_int(qcols)
        self.tangent_dim = t
        self.ambient_dim = a
        self.variables = tuple(variables)

    def args(self):
        return self.kinds, self.aoff, self.toff, self.dims

    def specialised(self, diag: bool, pairs: int):
        """The generated kernels for this layout, or None for the generic ones.

        Generated kernels compile per layout (seconds), so they are used once
        loaded (``warm_up`` loads the pose space's) or for work of at least
        ``SPECIALISE_MIN_PAIRS`` sample-component pairs; the generic kernels
        (compiled once for all layouts) take small problems and spaces wider
        than ``MAX_UNROLLED_DIM``.
        """
        if self.tangent_dim > _codegen.MAX_UNROLLED_DIM:
            return None
        if pairs < SPECIALISE_MIN_PAIRS and not _codegen.loaded(self.variables, diag):
            return None
        return _codegen.module(self.variables, diag)


_layouts: dict = {}
#: Sample-component pairs from which a layout's specialised kernels are generated and compiled.
SPECIALISE_MIN_PAIRS = 1 << 18


def layout(space, names=None) -> _Layout:
    key = (space, None if names is None else tuple(names))
    found = _layouts.get(key)
    if found is None:
        if len(_layouts) > 64:
            _layouts.clear()
        found = _layouts[key] = _Layout(space, names)
    return found


def _prec3(prec: np.ndarray, covariance_type: str) -> np.ndarray:
    """Precision Cholesky factors as ``(K, D, D)`` (diagonal matrices for ``"diag"``)."""
    if covariance_type == "diag":
        K, D = prec.shape
        full = np.zeros((K, D, D))
        full[:, np.arange(D), np.arange(D)] = prec
        return full
    return prec


def _estep_args(estep):
    """(means, prec (K, D, D), diag, log_det, log_pi) of a ``qgmm.mixture._EStep``."""
    diag = estep.covariance_type == "diag"
    return (_small(estep.charts.means), _small(_prec3(estep.prec, estep.covariance_type)), diag,
            _small(estep.log_det), _small(estep.log_pi))


def _rows(X) -> np.ndarray:
    """C-contiguous writeable float64 (numba compiles read-only arrays as another type)."""
    X = np.ascontiguousarray(X, dtype=np.float64)
    return X if X.flags.writeable else X.copy()


def _small(a) -> np.ndarray:
    """A fresh C-contiguous float64 copy of a (small, often read-only) parameter array."""
    return np.array(a, dtype=np.float64, order="C")


# ------------------------------------------------------------------- EM
def em_first_pass(space, estep, X, weights, stats, store: bool, out=None):
    """Pass 1 of ``QGMM._em_step``: fills ``stats`` (a ``_MomentStats``) as its chunk loop would.

    Returns ``(sum_n w_n log p(x_n), responsibilities (K, N) or None, log p (N,))``; when
    ``store``, the responsibilities are written into ``out`` if given (a C-contiguous
    float64 ``(K, N)`` work array reused across iterations), else into a new array.
    """
    lay = layout(space)
    X = _rows(X)
    means, prec, diag, log_det, log_pi = _estep_args(estep)
    N, K = X.shape[0], means.shape[0]
    if not store:
        resp = np.empty((1, 1))
    elif out is not None and out.shape == (K, N) and out.dtype == np.float64 \
            and out.flags.c_contiguous and out.flags.writeable:
        resp = out
    else:
        resp = np.empty((K, N))
    log_norm = np.empty(N)
    gen = lay.specialised(diag, X.shape[0] * means.shape[0])
    with _threads(X.shape[0] * means.shape[0] >= PARALLEL_MIN_PAIRS):
        if gen is not None:
            ll, moments = gen.first_pass(X, _rows(weights), means, prec, log_det, log_pi, store,
                                         resp, log_norm)
        else:
            ll, moments = em.em_first_pass(X, _rows(weights), means, prec, diag, log_det,
                                           log_pi, *lay.args(), lay.ecols, lay.qcols, store,
                                           resp, log_norm)
    stats.nk += moments[:, 0]
    stats.sums[:, lay.ecols] += moments[:, 1:1 + lay.ecols.size]
    col = 1 + lay.ecols.size
    iu = np.triu_indices(4)
    for name in space.quaternion_names:
        scatter = stats.scatter[name]
        scatter[:, iu[0], iu[1]] += moments[:, col:col + 10]
        scatter[:, iu[1], iu[0]] = scatter[:, iu[0], iu[1]]
        col += 10
    return float(ll), (resp if store else None), log_norm


def em_second_moments(space, X, weights, new_means, covariance_type, stored, estep):
    """Pass 2 of ``QGMM._em_step``: ``Σ r w z zᵀ`` about the new means, ``(K, D, D)`` or
    ``(K, D)``; ``stored`` responsibilities ``(K, N)`` or None (recomputed from ``estep``)."""
    lay = layout(space)
    X = _rows(X)
    means, prec, diag, log_det, log_pi = _estep_args(estep)
    use_stored = stored is not None
    resp = stored if use_stored else np.empty((1, 1))
    gen = lay.specialised(diag, X.shape[0] * means.shape[0])
    with _threads(X.shape[0] * means.shape[0] >= PARALLEL_MIN_PAIRS):
        if gen is not None:
            packed = gen.second_pass(X, _rows(weights), _small(new_means), use_stored, resp,
                                     means, prec, log_det, log_pi)
        else:
            packed = em.em_second_pass(X, _rows(weights), _small(new_means), diag, *lay.args(),
                                       use_stored, resp, means, prec, log_det, log_pi)
    if diag:
        return packed
    K, D = packed.shape[0], lay.tangent_dim
    il = np.tril_indices(D)
    second = np.zeros((K, D, D))
    second[:, il[0], il[1]] = packed
    second[:, il[1], il[0]] = packed
    return second


# -------------------------------------------------------------- scoring
def _score(space, estep, X, mode: int):
    lay = layout(space)
    X = _rows(X)
    means, prec, diag, log_det, log_pi = _estep_args(estep)
    N, K = X.shape[0], means.shape[0]
    out_kn = np.empty((K, N)) if mode != 2 else np.empty((1, 1))
    out_n = np.empty(N) if mode != 0 else np.empty(1)
    gen = lay.specialised(diag, X.shape[0] * means.shape[0])
    with _threads(X.shape[0] * means.shape[0] >= PARALLEL_MIN_PAIRS):
        if gen is not None:
            gen.score(X, means, prec, log_det, log_pi, mode, out_kn, out_n)
        else:
            em.score_pass(X, means, prec, diag, log_det, log_pi, *lay.args(), mode, out_kn,
                          out_n)
    return out_kn, out_n


def log_joint(space, estep, X) -> np.ndarray:
    """``(K, N)`` log pi_k + log N_k, as ``_EStep.log_joint`` over all chunks."""
    return _score(space, estep, X, 0)[0]


def responsibilities(space, estep, X) -> tuple[np.ndarray, np.ndarray]:
    """``(r (K, N), log p (N,))``, as ``_EStep.__call__`` over all chunks."""
    return _score(space, estep, X, 1)


def log_likelihood(space, estep, X) -> np.ndarray:
    """``(N,)`` log p(x_n), without forming the ``(K, N)`` array."""
    return _score(space, estep, X, 2)[1]


# -------------------------------------------------------------- warm-up
def warm_up() -> None:
    """Compile (or load from cache) the generic kernels and the specialised ones of the pose
    space ``Space(position=3, orientation="quaternion")``, full and diag, on tiny inputs."""
    from types import SimpleNamespace

    from ..mixture import _MomentStats  # noqa: F401  (import cost paid here, not at first fit)
    from ..space import Space

    rng = np.random.default_rng(0)
    space = Space(position=3, orientation="quaternion")
    n, K, D = 40, 2, 6
    X = np.column_stack([rng.normal(size=(n, 3)), rng.normal(size=(n, 4))])
    X[:, 3:] /= np.linalg.norm(X[:, 3:], axis=1, keepdims=True)
    w, zeros, means = np.ones(n), np.zeros(K), X[:K].copy()
    lay = layout(space)
    for cov in ("full", "diag"):
        _codegen.module(lay.variables, cov == "diag")  # used from now on, whatever the size
        prec = np.ones((K, D)) if cov == "diag" else np.broadcast_to(np.eye(D), (K, D, D)).copy()
        estep = SimpleNamespace(charts=SimpleNamespace(means=means), prec=prec, log_det=zeros,
                                log_pi=zeros, covariance_type=cov)
        stats = SimpleNamespace(nk=np.zeros(K), sums=np.zeros((K, 7)),
                                scatter={"orientation": np.zeros((K, 4, 4))})
        _, stored, _ = em_first_pass(space, estep, X, w, stats, True)
        em_second_moments(space, X, w, means, cov, stored, estep)
        em_second_moments(space, X, w, means, cov, None, estep)
        log_joint(space, estep, X)
    _warm_regression(space, X)
    prec3 = np.broadcast_to(np.eye(D), (K, D, D)).copy()
    with call_lock:  # the generic kernels (spaces wider than MAX_UNROLLED_DIM)
        em.em_first_pass(X, w, means, prec3, False, zeros, zeros, *lay.args(), lay.ecols,
                         lay.qcols, True, np.empty((K, n)), np.empty(n))
        em.em_second_pass(X, w, means, False, *lay.args(), False, np.empty((1, 1)), means,
                          prec3, zeros, zeros)
        em.score_pass(X, means, prec3, False, zeros, zeros, *lay.args(), 1, np.empty((K, n)),
                      np.empty(n))


# ----------------------------------------------------------- regression
_packed_conditioners: dict = {}
#: Queries below which the serial kernel runs (no thread start-up).
FEW_QUERIES = 8


def _pack_conditioner(c):
    """Kernel arguments of a ``qgmm.regression._Conditioner`` (cached per conditioner)."""
    found = _packed_conditioners.get(id(c))
    if found is not None and found[0] is c:
        return found[1]
    as_int = lambda v: np.asarray(v, dtype=np.int64)  # noqa: E731
    f64 = _small
    ins = [(q, a, t, 4 if q else d) for q, a, t, d, _ in c.charts_in.blocks]
    outs = [(b.is_quat, b.a, b.t, b.d) for b in c.blocks]
    means_out = np.concatenate([b.base[:, :, 0] for b in c.blocks], axis=1)  # W(mu) e_0 = mu
    packed = (*(as_int(col) for col in zip(*ins, strict=True)), f64(c.charts_in.means),
              f64(c.prec_in), f64(c.log_det_in), f64(c.log_pi), f64(c.gain),
              *(as_int(col) for col in zip(*outs, strict=True)), f64(means_out), f64(c.cond_cov))
    if len(_packed_conditioners) > 32:
        _packed_conditioners.clear()
    _packed_conditioners[id(c)] = (c, packed)
    return packed


def regress_chunk(c, X, want_cov: bool):
    """``regression._regress_chunk``: ``(mean, covariance or None, resp (M, K), log p (M,),
    number of rows with a non-finite mean, covariance or log density)``."""
    from . import _regress_numba as rg

    packed = _pack_conditioner(c)
    X = _rows(X)
    M, K = X.shape[0], c.log_pi.shape[0]
    mean = np.empty((M, c.a_out))
    cov = np.empty((M, c.t_out, c.t_out)) if want_cov else np.empty((1, 1, 1))
    resp, log_density = np.empty((M, K)), np.empty(M)
    if M <= FEW_QUERIES:
        bad = rg.regress_few(X, *packed, want_cov, mean, cov, resp, log_density)
    elif M < PARALLEL_MIN_QUERIES or numba.get_num_threads() == 1:
        bad = rg.regress_serial(X, *packed, want_cov, mean, cov, resp, log_density)
    else:
        with call_lock:
            bad = rg.regress_batch(X, *packed, want_cov, mean, cov, resp, log_density)
    return mean, (cov if want_cov else None), resp, log_density, bad


def _warm_regression(space, X) -> None:
    from ..mixture import QGMM
    from ..regression import _conditioner

    model = QGMM.from_parameters(space, [0.5, 0.5], X[:2], np.broadcast_to(np.eye(6), (2, 6, 6)))
    cond = _conditioner(model, ("position",), ("orientation",))
    for rows in (X[:1], X[:FEW_QUERIES + 1]):
        for want_cov in (True, False):
            regress_chunk(cond, rows[:, :3], want_cov)
    from . import _regress_numba as rg

    rows = _rows(X[:FEW_QUERIES + 1, :3])
    mean, cov, resp, logd, _ = regress_chunk(cond, rows, True)
    with call_lock:  # the parallel kernel (batches of at least PARALLEL_MIN_QUERIES)
        rg.regress_batch(rows, *_pack_conditioner(cond), True, mean, cov, resp, logd)


# ------------------------------------------------------------------- FK
_packed_chains: dict = {}
#: Configurations below which the serial FK kernel runs.
FEW_CONFIGURATIONS = 64


def _pack_chain(chain):
    """Kernel arguments ``(ints (S, 3), floats)`` of a ``qgmm.robot._Chain`` (cached)."""
    found = _packed_chains.get(id(chain))
    if found is not None and found[0] is chain:
        return found[1]
    eye = np.eye(3)
    ints = np.zeros((len(chain.steps), 3), dtype=np.int64)
    floats = [np.ravel(chain.first_R), np.ravel(chain.first_t)]
    for i, s in enumerate(chain.steps):
        flags = (1 if np.any(s.after_t != 0.0) else 0) | \
            (0 if np.array_equal(s.after_R, eye) else 2)
        ints[i] = (0 if s.kind == "revolute" else 1, s.index, flags)
        floats += [[s.multiplier, s.offset], np.ravel(s.axis), np.ravel(s.after_R),
                   np.ravel(s.after_t)]
    packed = (ints, np.ascontiguousarray(np.concatenate(floats), dtype=np.float64))
    if len(_packed_chains) > 64:
        _packed_chains.clear()
    _packed_chains[id(chain)] = (chain, packed)
    return packed


def fk(chain, q, pos=None, rot=None):
    """``(positions (N, 3), canonical quaternions (N, 4), all finite?)`` of a chain at
    ``q (N, n)``, as ``robot._evaluate`` + ``robot._soa_to_quaternions``; writes into
    ``pos``/``rot`` if given."""
    from . import _fk_numba as fkn

    ints, floats = _pack_chain(chain)
    q = _rows(q)
    N = q.shape[0]
    pos = np.empty((N, 3)) if pos is None else pos
    rot = np.empty((N, 4)) if rot is None else rot
    if N <= FEW_CONFIGURATIONS:
        finite = fkn.fk_few(q, ints, floats, pos, rot)
    else:
        with _threads(N >= PARALLEL_MIN_CONFIGURATIONS):
            finite = fkn.fk_batch(q, ints, floats, pos, rot)
    return pos, rot, bool(finite)
