"""BLAS threads: EM here works on many tiny matrices (D <= 7), where OpenBLAS's thread pool
only costs time; on a busy 2-core machine a 4000-sample fit took 2.2 s with it and 0.16 s
with one thread."""

from __future__ import annotations


def limit_blas_threads() -> bool:
    """Limit BLAS to one thread in this process (via threadpoolctl, when installed)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return False
    threadpool_limits(1, user_api="blas")
    return True
