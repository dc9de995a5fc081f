"""Run code on the numba backend with a given number of numba threads (tests of thread-count
independence)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import qgmm


@contextmanager
def numba_threads(threads: int) -> Iterator[None]:
    """The numba backend with ``threads`` numba threads inside; the thread count is restored
    on exit. numba is imported here, so that importing this module needs no numba."""
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        with qgmm.set_backend("numba"):
            yield
    finally:
        numba.set_num_threads(before)
