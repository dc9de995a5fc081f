"""The wheel's package list (pyproject.toml) names every package of qgmm/ and app/, the app as
``qgmm_app``, and ``qgmm-app`` runs ``qgmm_app.__main__:main``."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _pyproject() -> dict:
    try:
        import tomllib
    except ImportError:  # Python 3.10
        tomllib = pytest.importorskip("tomli")
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def _packages(folder: str, name: str) -> set[str]:
    base = ROOT / folder
    return {".".join([name, *p.parent.relative_to(base).parts])
            for p in base.rglob("__init__.py") if "__pycache__" not in p.parts}


def test_every_package_is_in_the_wheel():
    setup = _pyproject()["tool"]["setuptools"]
    assert setup["package-dir"] == {"qgmm_app": "app"}
    listed = set(setup["packages"])
    expected = _packages("qgmm", "qgmm") | _packages("app", "qgmm_app")
    assert expected <= listed, f"add to pyproject.toml's packages: {sorted(expected - listed)}"
    assert not any(p == "app" or p.startswith("app.") for p in listed)


def test_the_app_script_points_at_qgmm_app():
    scripts = _pyproject()["project"]["scripts"]
    assert scripts["qgmm-app"] == "qgmm_app.__main__:main"


def test_app_uses_only_relative_imports():
    for path in (ROOT / "app").rglob("*.py"):
        text = path.read_text(encoding="utf-8")
        assert "from app" not in text and "import app" not in text, path
