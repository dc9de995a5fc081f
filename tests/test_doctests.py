"""The docstring examples of every qgmm module run and give what they show.

Part of the README's test command (``python3 -m pytest -q``), so CI runs them;
``python3 -m pytest --doctest-modules qgmm`` runs the same examples.
"""

import doctest
import importlib
import pkgutil

import pytest

import qgmm

MODULES = sorted(m.name for m in pkgutil.walk_packages(qgmm.__path__, "qgmm.")
                 if not m.name.endswith("__main__"))


def test_modules_with_examples_exist():
    """Guard against the parametrisation silently finding nothing."""
    finder = doctest.DocTestFinder()
    with_examples = [name for name in MODULES
                     if any(t.examples for t in finder.find(importlib.import_module(name)))]
    assert "qgmm.space" in with_examples, with_examples


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE,
                             report=True, verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"
