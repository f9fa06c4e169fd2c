"""What `rfcompass run NAME` needs from an installed package: every sub-package listed for
setuptools, the schemas and the default catalog shipped as package data, every service module
importable with a Settings class and a main."""

from __future__ import annotations

import importlib
import pathlib
import tomllib

from rfcompass.mesh import registry
from rfcompass.run import SERVICES

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_every_subpackage_is_listed_in_pyproject():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {"rfcompass" + "".join("." + p for p in init.parent.relative_to(ROOT / "services").parts)
             for init in (ROOT / "services").rglob("__init__.py")}
    assert found - listed == set(), "sub-packages a clean 'pip install .' would leave out"


def test_package_data_covers_schemas_and_catalog():
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    assert "*.json" in data["rfcompass.schemas"]
    assert any(p.endswith("*.json") for p in data["rfcompass"])
    assert len(registry.names()) >= 20


def test_every_service_module_has_settings_and_main():
    for name, module in SERVICES.items():
        m = importlib.import_module(module)
        assert callable(m.main), name
        assert m.Settings.__dataclass_fields__["prefix"].default == "rfc", name


def test_every_compiled_kernel_is_built_by_pyproject():
    modules = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["ext-modules"]
    listed = {source for m in modules for source in m["sources"]}
    found = {str(p.relative_to(ROOT)) for p in (ROOT / "services").rglob("*.pyx")}
    assert found == listed, "Cython sources a clean 'pip install .' would not compile (or that are gone)"
    for m in modules:
        importlib.import_module(m["name"])


def test_ci_runs_the_readme_test_command():
    """.ci/run is the README's "install and run the tests" line (lint included), pip kept quiet."""
    lines = (ROOT / "README.md").read_text().splitlines()
    i = next(n for n, line in enumerate(lines) if line.startswith("# 2. install and run the tests"))
    readme = lines[i + 1].strip()
    assert "ruff check ." in readme and readme.endswith("pytest -q"), readme
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()
          if line.strip() and not line.lstrip().startswith("#")]
    assert ci[-1].replace("pip install -q ", "pip install ") == readme
    assert "sllurp" in " ".join(tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
                                ["optional-dependencies"]["test"])
