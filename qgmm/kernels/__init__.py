"""Compute backends: the pure-numpy code paths (the reference) or compiled numba kernels.

The numba kernels (``pip install 'qgmm[fast]'``) fuse the per-sample work of
EM, scoring, regression and forward kinematics into one compiled pass; the
results equal the numpy path to rounding (the tests check 1e-10).

Choose the backend with :func:`set_backend` (also a context manager) or the
environment variable ``QGMM_BACKEND`` (``auto``, ``numba`` or ``numpy``, read
once at the first use). ``"auto"`` (the default) uses numba when it imports,
except for small jobs while no kernel is loaded in the process: a call whose
work (rows x components) is below ``SMALL_WORK`` takes the numpy path, since
importing numba and loading kernels would cost more than the call saves.
``"numba"`` uses the kernels for every size.

Nothing here imports numba until a kernel is first needed, so ``import qgmm``
stays fast; compiled kernels are cached on disk (``cache=True``) next to the
package, or under ``$XDG_CACHE_HOME/qgmm/numba`` (default ``~/.cache``) when
the package directory is read-only (a wheel in a system prefix). Each variable
layout's kernels compile on first use; :func:`warm_up` compiles (or loads) the
pose space's and single-query regression's, e.g. in a background thread at
application start (:func:`warm_up_in_background`). ``python -m qgmm.kernels show`` prints
the generated kernels of a layout.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path
from types import ModuleType

from ._cache import user_cache_dir

__all__ = ["BACKENDS", "available", "get_backend", "set_backend", "warm_up", "compiled",
           "warm_up_in_background", "status", "warm_up_error"]

BACKENDS = ("auto", "numba", "numpy")
_MISSING = "the numba backend needs the optional extra: pip install 'qgmm[fast]'"

_state: dict = {"backend": None, "numba": None, "error": None, "compiled": None,
                "loaded": False}
_import_lock = threading.Lock()
#: For callers that want to serialise their kernel calls. The kernels do not need it: they
#: are serial numba functions split among plain threads (``_pool``), safe to call from
#: several threads at once and after ``fork``.
call_lock = threading.RLock()

#: Work (rows x components of one call) below which ``"auto"`` takes the numpy path while
#: no kernel is loaded in the process: importing numba and loading a layout's kernels from
#: the disk cache cost more than EM saves on fits this small (a whole process fitting K = 8
#: breaks even between 8 000 and 16 000 rows: ``benchmarks/bench_em.py --only
#: crossover``, docs/kernels.md).
SMALL_WORK = 100_000


def _configure_cache() -> None:
    """Point ``NUMBA_CACHE_DIR`` at a user cache dir when the package dir is not writable."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    here = Path(__file__).resolve().parent
    if os.access(here, os.W_OK):
        return
    target = user_cache_dir()
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError:
        return  # numba then falls back to its own user-wide locator
    os.environ["NUMBA_CACHE_DIR"] = str(target)


def _import_numba():
    """The numba module, or None (the reason is kept for error messages)."""
    with _import_lock:
        if _state["numba"] is None and _state["error"] is None:
            _configure_cache()
            try:
                import numba
            except ImportError as exc:  # also numba's own "numpy version not supported"
                _state["error"] = f"{_MISSING} ({exc})"
            else:
                _state["numba"] = numba
    return _state["numba"]


def available() -> bool:
    """Whether numba imports (so that the ``"numba"`` backend can be used)."""
    return _import_numba() is not None


def _check(name: str) -> str:
    if name not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {name!r}")
    if name == "numba" and not available():
        raise ValueError(_state["error"] or _MISSING)
    return name


def _requested() -> str:
    if _state["backend"] is None:
        name = os.environ.get("QGMM_BACKEND", "auto").strip().lower() or "auto"
        if name not in BACKENDS:
            raise ValueError(f"QGMM_BACKEND must be one of {BACKENDS}, got {name!r}")
        _state["backend"] = name
    return _state["backend"]


def get_backend() -> str:
    """The backend in use: ``"numba"`` or ``"numpy"`` (``"auto"`` resolved)."""
    name = _requested()
    if name == "auto":
        return "numba" if available() else "numpy"
    if name == "numba" and not available():
        raise ValueError(_state["error"] or _MISSING)
    return name


class _Restore:
    """Returned by :func:`set_backend`; restores the previous choice when used as a context."""

    def __init__(self, previous: str) -> None:
        self.previous = previous

    def __enter__(self) -> _Restore:
        return self

    def __exit__(self, *exc) -> None:
        _state["backend"] = self.previous
        _state["compiled"] = None


def set_backend(name: str) -> _Restore:
    """Select ``"auto"``, ``"numba"`` or ``"numpy"`` for all later computations.

    Takes effect at once; as a context manager (``with qgmm.set_backend("numpy"):``)
    the previous choice comes back on exit. ``"numba"`` raises ValueError when
    numba does not import.
    """
    previous = _requested()
    _state["backend"] = _check(name)
    _state["compiled"] = None
    return _Restore(previous)


def compiled(work: int | None = None) -> ModuleType | None:
    """The numba backend's functions when it is in use for this call, else None (numpy path).

    ``work`` is the size of the call (rows x components; None: unknown, treated as large).
    With ``"auto"``, a call below ``SMALL_WORK`` takes the numpy path until some kernel has
    been loaded in this process (by a larger call or :func:`warm_up`); from then on every
    call uses the kernels. While :func:`warm_up_in_background` is still compiling, this
    returns None: callers take the numpy path instead of waiting on numba's compiler.
    """
    if _warm_thread_alive():
        return None
    if not _state["loaded"] and work is not None and work < SMALL_WORK \
            and _requested() == "auto":
        return None  # numba not even imported
    found = _state["compiled"]  # (backend, module) resolved at the last call
    if found is not None and found[0] == _state["backend"]:
        return found[1]
    module: ModuleType | None = None
    if get_backend() == "numba":
        from . import _numba_kernels as module

        _state["loaded"] = True
    _state["compiled"] = (_state["backend"], module)
    return module


def warm_up() -> float:
    """Compile (or load from the on-disk cache) the kernels an application uses first: EM and
    scoring of the pose space ``Space(position=3, orientation="quaternion")`` with full
    covariances, and regression of a few queries at a time. Returns the seconds taken.
    Other layouts and regression batches compile on first use.

    Safe to call from a background thread; a no-op returning 0.0 when numba is
    not available.
    """
    import time

    if not available():
        return 0.0
    start = time.perf_counter()
    from . import _numba_kernels

    _numba_kernels.warm_up()
    _state["loaded"] = True
    return time.perf_counter() - start


_background: dict = {"thread": None, "seconds": None, "error": None}


def _warm_thread_alive() -> bool:
    thread = _background["thread"]
    return thread is not None and thread.is_alive()


def warm_up_in_background(on_done=None) -> threading.Thread | None:
    """Run :func:`warm_up` in a daemon thread; returns it (None when numba
    is not the backend, or a warm-up already ran or runs).

    Until it finishes, :func:`compiled` returns None, so every computation takes the numpy
    path and nothing waits on the compiler. ``on_done(seconds)`` is called from the thread
    when it ends (``seconds`` is None if compiling failed; the reason is then in
    ``status()``'s companion :func:`warm_up_error`).
    """
    if get_backend() != "numba" or _background["thread"] is not None:
        return None

    def run() -> None:
        seconds = None
        try:
            seconds = warm_up()
        except Exception as exc:  # a broken numba install must not take the app down
            _background["error"] = f"{type(exc).__name__}: {exc}"
        _background["seconds"] = seconds
        if on_done is not None:
            on_done(seconds)

    thread = threading.Thread(target=run, name="qgmm-kernel-warm-up", daemon=True)
    _background["thread"] = thread
    thread.start()
    return thread


def status() -> str:
    """``"numpy"`` (numba not in use), ``"compiling"`` (a background warm-up is running;
    computations take the numpy path meanwhile), ``"failed"`` (the background warm-up
    raised) or ``"ready"`` (compiled kernels in use, loaded on first need if no warm-up
    ran)."""
    if get_backend() != "numba":
        return "numpy"
    if _warm_thread_alive():
        return "compiling"
    return "failed" if _background["error"] else "ready"


def warm_up_error() -> str | None:
    """Why the background warm-up failed, or None."""
    return _background["error"]
