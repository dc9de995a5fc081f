"""One BLAS thread while qgmm works on many small matrices (EM, GMR, products).

EM and regression spend their time in batched products of 3x3 to 10x10 matrices and
in (K, n) x (n, f) products of one chunk, where OpenBLAS's thread pool only adds
synchronisation: on a busy 2-core machine a 4000-sample fit took 2.2 s with two
BLAS threads and 0.16 s with one (measured for the app). scikit-learn limits its
Lloyd loop the same way. The limit is process-wide (BLAS has no per-thread
setting), so it is taken once for all overlapping users and restored when the last
one leaves. Without the optional ``threadpoolctl`` it does nothing.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator

_lock = threading.Lock()
_depth = 0
_limiter = None
_controller = None


def _blas_controller():
    """A cached ``threadpoolctl.ThreadpoolController`` (its library scan costs about
    1 ms; a limit through it about 10 µs), or ``None`` when threadpoolctl is missing."""
    global _controller
    if _controller is None:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:
            _controller = False
        else:
            import scipy.linalg  # noqa: F401  (scipy's own OpenBLAS must be loaded to be seen)

            _controller = ThreadpoolController()
    return _controller or None


@contextlib.contextmanager
def single_blas_thread() -> Iterator[None]:
    """Context manager: BLAS limited to one thread inside (re-entrant, thread-safe)."""
    global _depth, _limiter
    with _lock:
        if _depth == 0:
            controller = _blas_controller()
            _limiter = None if controller is None else controller.limit(limits=1,
                                                                        user_api="blas")
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0 and _limiter is not None:
                _limiter.restore_original_limits()
                _limiter = None
