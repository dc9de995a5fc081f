"""EM on a Dask array: fit a ``QGMM`` to data that does not fit in memory.

``QGMM.fit(X)`` comes here when ``X`` is a ``dask.array.Array`` of shape
``(N, ambient_dim)`` (from :func:`from_zarr`, :func:`from_npz_folder`, or any
dask array). Each EM iteration is the in-memory algorithm of
:mod:`qgmm.mixture` with its chunk loop replaced by tasks over the blocks:

1. pass 1, one task per block: responsibilities at the current parameters
   (:class:`~qgmm.mixture._EStep`), ``N_k``, Euclidean sums and Markley
   scatters (:class:`~qgmm.mixture._MomentStats`), the weighted log-likelihood
   and the block's K worst-explained samples (rows included, for re-seeding);
2. the client sums these (a tree reduction) and takes weights and means;
3. pass 2, one task per block: second moments of the tangent vectors about
   the new means (``QGMM._covariances`` on the block); the client sums them
   into covariances.

The responsibilities of pass 1 are kept (persisted on the workers, or in the
process on the threaded scheduler) for pass 2 when ``K N`` of them fit
:data:`qgmm.mixture.RESPONSIBILITY_BYTES`, the in-memory rule; beyond it pass 2
recomputes them block by block, so memory stays bounded for any N.

Each block is summed by the same code as an in-memory fit: the numba kernels of
:mod:`qgmm.kernels` when the client's backend is numba, else the numpy chunk
loop. Only the sufficient statistics travel: ``K (1 + a + 10 n_q + D²)``
numbers per block and pass (``n_q`` quaternion variables). Dask's default
scheduler runs the tasks: a ``dask.distributed.Client`` when one is active (on
its cluster), otherwise the threaded scheduler. From the same starting point,
the fit equals the in-memory fit of the same samples to rounding (the sums are
only added in another order).

Initialisation needs no pass over the whole data in memory: it runs the
in-memory initialiser on a random subsample of ``INIT_MAX_SAMPLES`` rows
gathered from the blocks (the same rows the in-memory fit draws for the same
seed, so both start alike), or on all rows when there are fewer.
"""

from __future__ import annotations

import ctypes
import operator
import os
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from . import gaussian, kernels
from .mixture import (
    INIT_MAX_SAMPLES,
    MAX_ABS_VALUE,
    QGMM,
    RESPONSIBILITY_BYTES,
    FitProgress,
    _EStep,
    _MomentStats,
    _WorstSamples,
)
from .space import Space
from .tangent import Charts, exp_at

__all__ = ["fit", "from_npz_folder", "from_zarr", "is_dask_array", "EXTRA_HINT"]

Array = NDArray[np.float64]
EXTRA_HINT = "pip install 'qgmm[dask]'"
#: Fan-in of the tree reduction of per-block statistics.
SPLIT_EVERY = 16
#: glibc mmap threshold set on processes started with ``MALLOC_TRIM_THRESHOLD_``
#: (dask's workers): above the kernel's per-chunk temporaries (``K x D x chunk_size``
#: doubles, 1.5 MB for K = 16 poses), below typical blocks, which stay mmapped and so
#: go back to the system when freed. ``None`` leaves malloc alone.
#: See :func:`_relax_worker_malloc`.
WORKER_MMAP_THRESHOLD: int | None = 16 * 2**20


def is_dask_array(X) -> bool:
    """True if ``X`` is a ``dask.array.Array`` (never imports dask itself)."""
    da = sys.modules.get("dask.array")
    return da is not None and isinstance(X, da.Array)


def _import_dask():
    try:
        import dask
        import dask.array as da
    except ImportError as exc:
        raise ImportError(f"fitting Dask arrays needs the optional extra: {EXTRA_HINT} "
                          f"({exc})") from None
    return dask, da


# ------------------------------------------------------------------ stores
def from_zarr(path, component: str | None = None):
    """A zarr array ``(N, ambient_dim)`` on disk (or at a URL) as a dask array.

    Its zarr chunks become the blocks; keep each one a few hundred thousand
    rows wide, and one chunk across the columns.
    """
    _, da = _import_dask()
    try:
        import zarr  # noqa: F401  (dask needs it; name the extra if it is missing)
    except ImportError as exc:
        raise ImportError(f"reading zarr stores needs zarr: pip install zarr ({exc})") from None
    if not str(path).startswith(("s3:", "gs:", "http:", "https:")) and not Path(path).exists():
        raise FileNotFoundError(f"no zarr store at {path}")
    X = da.from_zarr(str(path), component=component)
    if X.ndim != 2:
        raise ValueError(f"zarr store {path}: expected a 2-D array (N, columns), "
                         f"got shape {X.shape}")
    return X.rechunk({1: -1})


def from_npz_folder(path, space: Space, key: str | None = None):
    """The ``*.npz`` files of a folder, in name order, as one dask array ``(N, ambient_dim)``.

    Each file holds either one ``(n_i, ambient_dim)`` array (the one named
    ``key``, or the only array in the file) or one array per variable of
    ``space`` (``{name: (n_i, dim)}``, as :meth:`Space.validate` takes them).
    Each file is one block, read only when a task needs it; the shapes are read
    from the files' headers now, and a file with the wrong columns raises a
    ``ValueError`` naming it.
    """
    dask, da = _import_dask()
    folder = Path(path)
    if not folder.is_dir():
        raise FileNotFoundError(f"no folder {folder}")
    files = sorted(folder.glob("*.npz"))
    if not files:
        raise FileNotFoundError(f"{folder} has no .npz files")
    blocks = []
    for file in files:
        rows, dtype, layout = _npz_layout(file, space, key)
        load = dask.delayed(_load_npz_block, pure=True)(str(file), space, layout)
        blocks.append(da.from_delayed(load, shape=(rows, space.ambient_dim), dtype=dtype))
    return da.concatenate(blocks, axis=0)


def _npz_headers(file: Path) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """``{array name: (shape, dtype)}`` of an .npz file, from the headers only."""
    import zipfile

    out = {}
    try:
        with zipfile.ZipFile(file) as archive:
            for member in archive.namelist():
                if not member.endswith(".npy"):
                    continue
                with archive.open(member) as fh:
                    major, _ = np.lib.format.read_magic(fh)
                    read = (np.lib.format.read_array_header_1_0 if major == 1
                            else np.lib.format.read_array_header_2_0)
                    shape, _, dtype = read(fh)
                out[member[:-4]] = (shape, dtype)
    except (zipfile.BadZipFile, ValueError) as exc:
        raise ValueError(f"{file}: not a readable .npz archive ({exc})") from None
    return out


def _npz_layout(file: Path, space: Space, key: str | None):
    """Rows, dtype and layout (one array name, or the variable names) of one file."""
    headers = _npz_headers(file)
    width = space.ambient_dim
    if key is None and set(space.names) <= set(headers) and len(headers) != 1:
        rows = {headers[n][0][0] if headers[n][0] else -1 for n in space.names}
        for n in space.names:
            shape, _ = headers[n]
            if len(shape) not in (1, 2) or (shape[1:] or (1,))[0] != space.dim(n):
                raise ValueError(f"{file}: array {n!r} has shape {shape}, expected "
                                 f"(N, {space.dim(n)})")
        if len(rows) != 1:
            raise ValueError(f"{file}: the variables have different numbers of rows")
        dtype = np.result_type(*(headers[n][1] for n in space.names))
        return rows.pop(), dtype, tuple(space.names)
    if key is None:
        if len(headers) != 1:
            raise ValueError(f"{file}: holds arrays {sorted(headers)}; name one with key=, "
                             f"or store one array per variable {list(space.names)}")
        key = next(iter(headers))
    if key not in headers:
        raise ValueError(f"{file}: no array {key!r} (it has {sorted(headers)})")
    shape, dtype = headers[key]
    if len(shape) != 2 or shape[1] != width:
        cols = " ".join(space.column_names())
        raise ValueError(f"{file}: array {key!r} has shape {shape}, expected (N, {width}) "
                         f"with columns [{cols}]")
    return shape[0], dtype, key


def _load_npz_block(file: str, space: Space, layout) -> NDArray:
    with np.load(file) as data:
        if isinstance(layout, str):
            return data[layout]
        return np.concatenate([np.asarray(data[n]).reshape(-1, space.dim(n)) for n in layout],
                              axis=1)


# ------------------------------------------------------- block validation
def _check_block(space: Space, block, index: int, start: int) -> Array:
    """Validated float64 samples of one block; errors name the block and global rows."""
    block = np.asarray(block)
    stop = start + block.shape[0]
    where = f"X block {index} (rows {start}..{stop - 1})"
    if block.ndim != 2 or block.shape[1] != space.ambient_dim:
        raise ValueError(f"{where}: expected shape (n, {space.ambient_dim}), got {block.shape}")
    if not np.issubdtype(block.dtype, np.number) or np.iscomplexobj(block):
        raise ValueError(f"{where}: expected real numbers, got dtype {block.dtype}")
    bad = ~np.isfinite(block)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        name, sub = space._locate(space.names, int(col))
        raise ValueError(f"X: non-finite value {block[row, col]} in {name!r} (column {sub}) "
                         f"at row {start + row}, in {where}")
    for name in space.euclidean_names:  # as the in-memory fit: squares must not overflow
        big = np.flatnonzero(np.max(np.abs(block[:, space.columns(name)]), axis=1)
                             > MAX_ABS_VALUE)
        if big.size:
            raise ValueError(f"X: variable {name!r} has a value of "
                             f"{np.abs(block[big[0], space.columns(name)]).max():.3g} at row "
                             f"{start + big[0]}, in {where}; values beyond ±{MAX_ABS_VALUE:g} "
                             "overflow the covariances (rescale the data, e.g. to other units)")
    try:
        return space.validate(block, what=where)
    except ValueError as exc:  # e.g. a zero quaternion; its row counts within the block
        raise ValueError(f"{exc} (row numbers count from row {start} of X)") from None


def _check_weights(w, index: int, start: int, n: int) -> Array:
    if w is None:
        return np.ones(n)
    w = np.asarray(w, dtype=np.float64)
    if w.shape != (n,):
        raise ValueError(f"sample_weight block {index}: expected shape ({n},), got {w.shape}")
    bad = np.flatnonzero(~np.isfinite(w) | (w < 0))
    if bad.size:
        raise ValueError(f"sample_weight must be finite and non-negative; row {start + bad[0]} "
                         f"is {w[bad[0]]} (block {index})")
    return w


def _chunks(n: int, step: int):
    for start in range(0, n, step):
        yield slice(start, min(start + step, n))


def _relax_worker_malloc(threshold: int | None) -> None:
    """Give the numpy chunk kernel back glibc's usual heap reuse on dask workers.

    Dask starts its worker processes with ``MALLOC_TRIM_THRESHOLD_=65536``.
    Setting any malloc threshold freezes glibc's adaptive mmap threshold at
    128 KiB, so every per-chunk temporary of the kernel (``K x chunk_size``
    doubles and more) becomes a fresh ``mmap`` with page faults on each use:
    one EM iteration took 4.6x as long in a measurement. Raising the mmap
    threshold (once per process; trimming stays as dask set it) brings it back
    to within about 20%. ``threshold`` is :data:`WORKER_MMAP_THRESHOLD` as the
    client had it when the fit started (``None``: leave malloc alone).
    """
    global _MALLOC_DONE
    if _MALLOC_DONE or threshold is None:
        return
    _MALLOC_DONE = True
    if not sys.platform.startswith("linux") or "MALLOC_TRIM_THRESHOLD_" not in os.environ:
        return
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(ctypes.c_int(-3), ctypes.c_int(int(threshold)))  # M_MMAP_THRESHOLD
    except (OSError, AttributeError):  # not glibc: nothing to tune
        pass


_MALLOC_DONE = False


# ------------------------------------------------------- per-block passes
def _fused(task: dict):
    """The numba kernel module when the client fits with the numba backend, else None."""
    if task["backend"] != "numba":
        return None
    try:
        from .kernels import _numba_kernels
    except ImportError as exc:
        raise ImportError(
            "the client fits with qgmm's numba backend but this worker cannot import numba: "
            "install 'qgmm[fast]' on the workers too, or call qgmm.kernels.set_backend('numpy') "
            f"before fitting ({exc})") from None
    return _numba_kernels


class _Resp:
    """Where a pass gets its responsibilities: an E-step, hard labels or one component."""

    def __init__(self, estep: _EStep | None = None, K: int = 1, labels: bool = False) -> None:
        self.estep, self.K, self.labels = estep, K, labels

    def __call__(self, XT: Array, labels) -> tuple[Array, Array | None]:
        """``(r (K, n), log-likelihood (n,) or None)`` of a transposed chunk."""
        if self.estep is not None:
            return self.estep(XT)
        n = XT.shape[1]
        if not self.labels:
            return np.ones((1, n)), None
        r = np.zeros((self.K, n))
        r[labels, np.arange(n)] = 1.0
        return r, None


class _FirstStats:
    """Pass-1 sums over some blocks (see :func:`_first_block`)."""

    def __init__(self, space: Space, K: int) -> None:
        self.moments = _MomentStats(space, K)
        self.ll = 0.0
        self.weight = 0.0
        self.n = 0
        self.worst_values = np.empty(0)
        self.worst_index = np.empty(0, dtype=np.intp)
        self.worst_rows = np.empty((0, space.ambient_dim))

    def add(self, other: _FirstStats) -> None:
        a, b = self.moments, other.moments
        a.nk += b.nk
        a.sums += b.sums
        for name in a.scatter:
            a.scatter[name] += b.scatter[name]
        self.ll += other.ll
        self.weight += other.weight
        self.n += other.n
        # earlier blocks first, then a stable sort: the in-memory tie order
        values = np.concatenate([self.worst_values, other.worst_values])
        keep = np.argsort(values, kind="stable")[: self.moments.K]
        self.worst_values = values[keep]
        self.worst_index = np.concatenate([self.worst_index, other.worst_index])[keep]
        self.worst_rows = np.concatenate([self.worst_rows, other.worst_rows])[keep]


def _first_block(block, wblock, lblock, task: dict, index: int, start: int):
    """Pass 1 on one block: ``(_FirstStats, kept responsibilities (K, n) or None)``."""
    _relax_worker_malloc(task["mmap_threshold"])
    space, K = task["space"], task["K"]
    X = _check_block(space, block, index, start)
    n = X.shape[0]
    w = _check_weights(wblock, index, start, n)
    labels = None if lblock is None else np.asarray(lblock)
    resp: _Resp = task["resp"]
    out = _FirstStats(space, K)
    worst = _WorstSamples(K)
    fused = _fused(task) if resp.estep is not None else None
    log_norm = None
    if fused is not None:  # the compiled pass 1 of QGMM._em_step, on this block
        out.ll, kept, log_norm = fused.em_first_pass(space, resp.estep, X, w, out.moments,
                                                     task["keep"])
        worst.add(log_norm, 0)
    else:
        kept = np.empty((K, n)) if task["keep"] else None
        for sl in _chunks(n, task["chunk_size"]):
            XT = np.ascontiguousarray(X[sl].T)
            r, log_norm = resp(XT, None if labels is None else labels[sl])
            if kept is not None:
                kept[:, sl] = r
            if log_norm is not None:
                out.ll += float(w[sl] @ log_norm)
                worst.add(log_norm, sl.start)
            out.moments.add_first(XT, r * w[sl])
    out.weight = float(w.sum())
    out.n = n
    if log_norm is not None and n:
        out.worst_values = worst.values
        out.worst_index = worst.indices() + start
        out.worst_rows = X[worst.indices()]
    return out, kept


def _second_block(block, wblock, lblock, first, task: dict, index: int, start: int) -> Array:
    """Pass 2 on one block: unnormalised second moments about ``task["means"]``."""
    _relax_worker_malloc(task["mmap_threshold"])
    X = _check_block(task["space"], block, index, start)
    w = _check_weights(wblock, index, start, X.shape[0])
    kept = None if first is None else first[1]
    source: _Resp = task["resp"]
    fused = _fused(task) if source.estep is not None else None
    if fused is not None:  # the compiled pass 2 of QGMM._em_step, on this block
        return fused.em_second_moments(task["space"], X, w, task["means"],
                                       task["summer"].covariance_type, kept, source.estep)
    if kept is not None:
        def resp(sl):
            return kept[:, sl]
    else:
        labels = None if lblock is None else np.asarray(lblock)

        def resp(sl):
            return source(np.ascontiguousarray(X[sl].T),
                          None if labels is None else labels[sl])[0]
    nk = np.ones(task["means"].shape[0])
    # the in-memory covariance accumulation on the block, with nothing added or divided
    return task["summer"]._covariances(X, w, resp, task["means"], nk)


def _karcher_block(block, wblock, first, task: dict, index: int, start: int):
    """Tangent first moments about ``task["means"]`` (one Gauss-Newton step of the mean)."""
    _relax_worker_malloc(task["mmap_threshold"])
    X = _check_block(task["space"], block, index, start)
    w = _check_weights(wblock, index, start, X.shape[0])
    K = task["means"].shape[0]
    charts = Charts(task["space"], task["means"])
    first_moment = np.zeros((K, task["space"].tangent_dim))
    nk = np.zeros(K)
    for sl in _chunks(X.shape[0], task["chunk_size"]):
        XT = np.ascontiguousarray(X[sl].T)
        r = first[1][:, sl] if first is not None and first[1] is not None \
            else task["resp"](XT, None)[0]
        rw = r * w[sl]
        first_moment += np.einsum("kn,kdn->kd", rw, charts.tangent(XT))
        nk += rw.sum(axis=1)
    return first_moment, nk


def _score_block(block, wblock, task: dict, index: int, start: int) -> float:
    """Weighted sum of the log-likelihoods of one block's samples."""
    _relax_worker_malloc(task["mmap_threshold"])
    X = _check_block(task["space"], block, index, start)
    w = _check_weights(wblock, index, start, X.shape[0])
    fused = _fused(task)
    if fused is not None:
        return float(w @ fused.log_likelihood(task["space"], task["estep"], X))
    total = 0.0
    for sl in _chunks(X.shape[0], task["chunk_size"]):
        total += float(w[sl] @ task["estep"](np.ascontiguousarray(X[sl].T))[1])
    return total


def _take_rows(block, wblock, local: NDArray[np.intp], space: Space, index: int, start: int):
    """Validated rows ``local`` of one block and their weights (initialisation sample)."""
    X = _check_block(space, block, index, start)
    w = _check_weights(wblock, index, start, X.shape[0])
    return X[local], w[local]


def _weight_sum_max(w, index: int, start: int, n: int) -> Array:
    w = _check_weights(w, index, start, n)
    with np.errstate(over="ignore"):
        return np.array([w.sum(), w.max(initial=0.0)])


def _sum_max(*parts: Array) -> Array:
    with np.errstate(over="ignore"):
        return np.array([sum(p[0] for p in parts), max(p[1] for p in parts)])


def _sum_first(*parts: _FirstStats) -> _FirstStats:
    total = _FirstStats(parts[0].moments.space, parts[0].moments.K)  # inputs stay as they are
    for part in parts:
        total.add(part)
    return total


def _sum(*parts):
    total = parts[0]
    for part in parts[1:]:
        total = total + part
    return total


def _sum_pairs(*parts):
    return tuple(_sum(*column) for column in zip(*parts, strict=True))


# ---------------------------------------------------------------- the data
class _Blocks:
    """The row blocks of X, of the weights and of initial labels, as delayed objects."""

    def __init__(self, space: Space, X, sample_weight, init_labels, K: int) -> None:
        dask, da = _import_dask()
        self.dask = dask
        if X.ndim != 2 or X.shape[1] != space.ambient_dim:
            cols = " ".join(space.column_names())
            raise ValueError(f"X: expected a dask array of shape (N, {space.ambient_dim}) with "
                             f"columns [{cols}], got shape {X.shape}")
        if any(np.isnan(c) for c in X.chunks[0]):
            raise ValueError("X has unknown block sizes; call X.compute_chunk_sizes() first")
        if len(X.chunks[1]) > 1:
            X = X.rechunk({1: -1})
        self.N = int(X.shape[0])
        if self.N < K:
            raise ValueError(f"X has {self.N} samples, fewer than n_components={K}")
        sizes = np.asarray(X.chunks[0], dtype=np.intp)
        self.starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int).tolist()
        self.sizes = sizes.tolist()
        self.X = list(X.to_delayed().ravel())
        self.weights = self._rows_like(da, sample_weight, "sample_weight", X.chunks[0])
        self.labels = None
        if init_labels is not None:
            self.labels = self._rows_like(da, init_labels, "init_labels", X.chunks[0])
            self._check_labels(da, init_labels, K)

    def _rows_like(self, da, values, what: str, chunks):
        if values is None:
            return [None] * len(self.X)
        if not is_dask_array(values):
            values = np.asarray(values)
        if values.shape != (self.N,):
            raise ValueError(f"{what} must have shape ({self.N},), got {values.shape}")
        arr = da.from_array(values, chunks=(chunks,)) if isinstance(values, np.ndarray) \
            else values.rechunk((chunks,))
        return list(arr.to_delayed().ravel())

    def _check_labels(self, da, labels, K: int) -> None:
        if not np.issubdtype(labels.dtype, np.integer):
            raise ValueError(f"init_labels must be {self.N} integers in 0..{K - 1}, "
                             f"got dtype {labels.dtype}")
        lo, hi = (self.dask.compute(labels.min(), labels.max()) if is_dask_array(labels)
                  else (labels.min(), labels.max()))
        if lo < 0 or hi >= K:
            raise ValueError(f"init_labels must be {self.N} integers in 0..{K - 1}, "
                             f"got values from {lo} to {hi}")

    def __iter__(self):
        return iter(zip(self.X, self.weights, self.labels or [None] * len(self.X),
                        range(len(self.X)), self.starts, strict=True))

    def reduce(self, parts: list, merge: Callable):
        """Tree-reduce delayed ``parts`` with ``merge(*some)``; returns the root (delayed)."""
        delayed = self.dask.delayed
        while len(parts) > 1:
            parts = [delayed(merge, pure=True)(*parts[i:i + SPLIT_EVERY])
                     for i in range(0, len(parts), SPLIT_EVERY)]
        return parts[0]

    def total_weight(self) -> float:
        """Sum of the weights (validating them) without touching X; like the in-memory
        fit, weights whose sum would overflow or underflow are divided by their maximum."""
        if self.weights[0] is None:
            return float(self.N)
        delayed = self.dask.delayed
        parts = [delayed(_weight_sum_max)(w, i, s, n)
                 for w, i, s, n in zip(self.weights, range(len(self.X)), self.starts,
                                       self.sizes, strict=True)]
        total, top = self.dask.compute(self.reduce(parts, _sum_max))[0]
        if top <= 0:
            raise ValueError("sample_weight sums to zero")
        if not np.isfinite(total) or total < 1e-250:  # rescale: only ratios matter
            self.weights = [delayed(operator.truediv)(w, top) for w in self.weights]
            return self.total_weight()
        return float(total)

    def gather(self, rows: NDArray[np.intp], space: Space) -> tuple[Array, Array]:
        """The validated samples and weights at global ``rows`` (any order), in that order."""
        delayed = self.dask.delayed
        order = np.argsort(rows, kind="stable")
        sorted_rows = rows[order]
        edges = np.asarray(self.starts + [self.N])
        parts = []
        for x, w, _, index, start in self:
            lo, hi = np.searchsorted(sorted_rows, [edges[index], edges[index + 1]])
            if hi > lo:
                parts.append(delayed(_take_rows)(x, w, sorted_rows[lo:hi] - start, space,
                                                 index, start))
        taken = self.dask.compute(*parts)
        Xs = np.concatenate([t[0] for t in taken])
        ws = np.concatenate([t[1] for t in taken])
        inverse = np.empty_like(order)
        inverse[order] = np.arange(order.size)
        return Xs[inverse], ws[inverse]


# -------------------------------------------------------------------- fit
def fit(model: QGMM, X, sample_weight=None, callback: Callable[[FitProgress], bool | None]
        | None = None, init_labels=None) -> QGMM:
    """``model.fit`` for a dask array ``X (N, ambient_dim)``; see :meth:`QGMM.fit`.

    ``sample_weight`` and ``init_labels`` may be numpy or dask arrays ``(N,)``.
    Block problems (non-finite values, zero quaternions, wrong width, negative
    weights) raise ``ValueError`` naming the block and the row of X.
    """
    model._check_params()
    if callback is not None and not callable(callback):
        raise ValueError(f"callback must be a function of one FitProgress, got {callback!r}")
    K = model.n_components
    blocks = _Blocks(model.space, X, sample_weight, init_labels, K)
    total = blocks.total_weight()
    rng = np.random.default_rng(model.random_state)
    warm = model.warm_start and hasattr(model, "means_") and model._check_warm_start()
    n_init = 1 if warm else model.n_init
    runner = _Runner(model, blocks, total)

    best = None
    model._stopped = False
    for init in range(n_init):
        if warm:
            params = (model.weights_.copy(), model.means_.copy(), model.covariances_.copy())
        else:
            params = runner.initialize(rng, init_labels is not None)
        result = runner.em(params, callback, init)
        if best is None or result["lower_bound"] > best["lower_bound"]:
            best = result
        if model._stopped:
            break

    assert best is not None  # n_init >= 1 (checked)
    return model._adopt(best, stacklevel=4)


class _Runner:
    """EM of one model over the blocks: the passes as dask graphs, the M-step here."""

    def __init__(self, model: QGMM, blocks: _Blocks, total: float) -> None:
        self.model, self.blocks, self.total = model, blocks, total
        self.space, self.K = model.space, model.n_components
        self.dask = blocks.dask
        # the in-memory covariance accumulation, summing only (no reg_covar, N_k = 1)
        self.summer = QGMM(model.space, model.n_components,
                           covariance_type=model.covariance_type, reg_covar=0.0,
                           chunk_size=model.chunk_size)
        self.keep_budget = RESPONSIBILITY_BYTES

    # --------------------------------------------------------- passes
    def _task(self, resp: _Resp, keep: bool = False, **extra) -> object:
        task = {"space": self.space, "K": resp.K, "resp": resp, "keep": keep,
                "chunk_size": int(self.model.chunk_size), "summer": self.summer,
                "mmap_threshold": WORKER_MMAP_THRESHOLD, "backend": kernels.get_backend(),
                **extra}
        return self.dask.delayed(task, pure=False, traverse=False)

    def first_pass(self, resp: _Resp, keep: bool):
        """Pass 1 over all blocks: (summed ``_FirstStats``, per-block delayed results)."""
        delayed = self.dask.delayed
        task = self._task(resp, keep)
        labels = resp.labels
        parts = [delayed(_first_block, pure=False)(x, w, lab if labels else None, task, i, s)
                 for x, w, lab, i, s in self.blocks]
        root = self.blocks.reduce([delayed(operator.getitem)(p, 0) for p in parts], _sum_first)
        if keep:  # one graph: the blocks' results stay where they are for pass 2
            root, *parts = self.dask.persist(root, *parts)
        (stats,) = self.dask.compute(root)
        if stats.n != self.blocks.N:
            raise RuntimeError(f"pass 1 saw {stats.n} of {self.blocks.N} rows")
        return stats, (parts if keep else None)

    def second_pass(self, resp: _Resp, means: Array, kept) -> Array:
        delayed = self.dask.delayed
        task = self._task(resp, means=means)
        parts = [delayed(_second_block, pure=False)(x, w, lab if resp.labels else None,
                                                     None if kept is None else kept[i], task,
                                                     i, s)
                 for x, w, lab, i, s in self.blocks]
        (second,) = self.dask.compute(self.blocks.reduce(parts, _sum))
        return second

    def covariances(self, resp: _Resp, means: Array, nk: Array, kept) -> Array:
        """Σ_k about ``means``, as ``QGMM._covariances`` finishes them."""
        second = self.second_pass(resp, means, kept)
        safe_nk = np.maximum(nk, 1e-300)
        if self.model.covariance_type == "diag":
            return second / safe_nk[:, None] + self.model.reg_covar
        D = self.space.tangent_dim
        return second / safe_nk[:, None, None] + self.model.reg_covar * np.eye(D)

    def karcher_step(self, resp: _Resp, means: Array, dead, kept) -> Array:
        delayed = self.dask.delayed
        task = self._task(resp, means=means)
        parts = [delayed(_karcher_block, pure=False)(x, w, None if kept is None else kept[i],
                                                      task, i, s)
                 for x, w, _, i, s in self.blocks]
        first, nk = self.dask.compute(self.blocks.reduce(parts, _sum_pairs))[0]
        step = first / np.maximum(nk, 1e-300)[:, None]
        step[dead] = 0.0
        for name in self.space.euclidean_names:  # Euclidean means are exact already
            step[:, self.space.tangent_columns(name)] = 0.0
        return exp_at(self.space, means, step)

    def mean_log_likelihood(self, params) -> float:
        pi, means, covs = params
        m = self.model
        estep = m._scorer(pi, means, gaussian.precision_cholesky(covs, m.covariance_type))
        delayed = self.dask.delayed
        task = self.dask.delayed({"space": self.space, "estep": estep,
                                  "chunk_size": int(m.chunk_size),
                                  "mmap_threshold": WORKER_MMAP_THRESHOLD,
                                  "backend": kernels.get_backend()}, pure=False,
                                 traverse=False)
        parts = [delayed(_score_block, pure=False)(x, w, task, i, s)
                 for x, w, _, i, s in self.blocks]
        (ll,) = self.dask.compute(self.blocks.reduce(parts, _sum))
        return float(ll) / self.total

    # --------------------------------------------------------- EM
    def em_step(self, params) -> tuple[float, tuple]:
        """One E-step + M-step over the blocks, as ``QGMM._em_step`` in memory."""
        m = self.model
        resp = _Resp(_estep_at(m, params), self.K)
        keep = self.K * self.blocks.N * 8 <= self.keep_budget
        stats, kept = self.first_pass(resp, keep)
        new_pi, new_means, dead = stats.moments.means(self.total)
        for _ in range(m.karcher_steps):
            new_means = self.karcher_step(resp, new_means, dead, kept)
        new_covs = self.covariances(resp, new_means, stats.moments.nk, kept)
        del kept  # release the persisted responsibilities
        if dead.any():
            rows = _WorstRows(stats.worst_rows, self.blocks.N)
            new_pi, new_means, new_covs = m._reseed(rows, dead, rows, new_pi, new_means,
                                                    new_covs)
        return stats.ll / self.total, (new_pi, new_means, new_covs)

    def em(self, params, callback, init: int) -> dict:
        """``QGMM._em`` over the blocks."""
        return self.model._iterate(self.em_step, self.mean_log_likelihood, params, callback,
                                   init)

    # ------------------------------------------------- initialisation
    def initialize(self, rng: np.random.Generator, from_labels: bool):
        """``QGMM._initialize`` without holding X: labels by two passes, else a gathered sample."""
        m, N = self.model, self.blocks.N
        if from_labels:
            resp = _Resp(K=self.K, labels=True)
            stats, _ = self.first_pass(resp, keep=False)
            pi, means, dead = stats.moments.means(self.total)
            covs = self.covariances(resp, means, stats.moments.nk, None)
            if dead.any():  # as QGMM._params_from_resp: the spread of all the data
                spread = self.covariances(_Resp(K=1), means[:1], np.array([self.total]), None)
                covs[dead] = spread[0]
                pi = np.where(dead, 1.0 / N, pi)
                pi /= pi.sum()
            return pi, means, covs
        # the rows QGMM._initialize draws for the same generator state
        rows = rng.choice(N, INIT_MAX_SAMPLES, replace=False) if N > INIT_MAX_SAMPLES \
            else np.arange(N)
        Xs, ws = self.blocks.gather(rows, self.space)
        if ws.sum() <= 0:
            raise ValueError(f"the {rows.size} samples drawn to initialise have zero weight; "
                             "give means_init or init_labels")
        return m._initialize(Xs, ws, rng, None)


def _estep_at(model: QGMM, params) -> _EStep:
    """The E-step of ``QGMM._em_step`` at ``params = (pi, means, covariances)``."""
    pi, means, covs = params
    ctype = model.covariance_type
    prec = gaussian.precision_cholesky(covs, ctype)
    log_det = gaussian.log_det_precision(prec, ctype)
    log_pi = np.log(np.maximum(pi, 1e-300))
    return _EStep(Charts(model.space, means), prec, log_det, log_pi, ctype)


class _WorstRows:
    """The gathered worst-explained rows standing in for X (``N`` rows) and for the
    ``_WorstSamples`` of ``QGMM._reseed``."""

    def __init__(self, rows: Array, N: int) -> None:
        self.rows = rows
        self.shape = (N, rows.shape[1])

    def __getitem__(self, index):
        return self.rows[index]

    def indices(self) -> NDArray[np.intp]:
        return np.arange(self.rows.shape[0])
