"""The paper's three evaluations (method.md §5), reproducible from the command line.

    python -m qgmm.experiments rotation  [--quick] [--out DIR] [--seeds 0 1 2]
    python -m qgmm.experiments reachable [--quick] [--out DIR] [--samples 1000000]
    python -m qgmm.experiments motion    [--quick] [--out DIR]

Each compares :class:`qgmm.QGMM` with the Euclidean baselines of
:mod:`qgmm.baselines` under identical EM settings, prints its tables and
writes Markdown, CSV and PNG files into ``--out``. ``run(name, ...)`` does
the same from Python and returns a :class:`~qgmm.experiments.common.Result`.
"""

from __future__ import annotations

import importlib
from pathlib import Path

from .common import Result, write_result

__all__ = ["EXPERIMENTS", "run", "Result"]

#: Experiment name -> module (imported on use).
EXPERIMENTS = {"rotation": "rotation", "reachable": "reachable", "motion": "motion"}


def module(name: str):
    """The module of experiment ``name``."""
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; choose from {sorted(EXPERIMENTS)}")
    return importlib.import_module(f".{EXPERIMENTS[name]}", __name__)


def run(name: str, quick: bool = False, out: str | Path | None = None, command: str = "",
        **kwargs) -> Result:
    """Run one experiment; with ``out``, write ``<name>.md``, CSV tables and PNG figures there."""
    mod = module(name)
    result = mod.run(quick=quick, out=None if out is None else Path(out), **kwargs)
    result.command = command
    if out is not None:
        write_result(result, Path(out), mod.INTRO)
    return result
