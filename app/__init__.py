"""The qgmm browser app (viser): load poses or a robot, fit a QGMM live, inspect it, query it.

Start it with ``qgmm-app`` or ``python -m app`` (see ``docs/app.md``). Layout:
``sources`` (data in), ``state`` (settings, data, model), ``fitting`` (the
background worker), ``drawing`` and ``query`` (what to draw, as arrays) are
plain Python; ``scene`` and ``panels`` talk to viser; ``controller`` wires
them together; ``__main__`` parses arguments and starts the server.
"""

import os

# One BLAS thread (see app/blas.py); takes effect only if numpy is not imported yet, and
# App() also limits it at run time.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from .blas import limit_blas_threads

__all__ = ["create_app", "limit_blas_threads"]


def create_app(host: str = "127.0.0.1", port: int = 0, **settings):
    """Start a viser server and an app on it (for scripts and tests); returns
    ``(server, app)``. Keyword arguments go to :class:`app.state.FitSettings`."""
    import viser

    from .controller import App
    from .state import FitSettings

    server = viser.ViserServer(host=host, port=port, verbose=False)
    return server, App(server, FitSettings(**settings))
