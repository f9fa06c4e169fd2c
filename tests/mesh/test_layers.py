"""The mesh layer imports no stage: every service builds on it, so it must not build on any of them.

Walks the syntax tree of every module under ``services/mesh/``: ``import`` and ``from ... import``
(relative ones resolved), and the module names in its strings (``importlib.import_module("...")``,
a child's ``python -m ...``), docstrings left out (a cross-reference is no dependency). Every
package or module of ``rfcompass`` except the mesh itself and the exceptions below counts as a
stage, so a stage added later is covered without touching this test.
"""

from __future__ import annotations

import ast
import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[2]
MESH = ROOT / "services" / "mesh"

# What the mesh may use, and why.
ALLOWED = {
    "core": "the exception tree and the 2-D frames every layer shares; it imports nothing of ours above it",
    "secure": "transport security, a layer beside the mesh and no stage: the certificates a session opens with "
              "(settings.py) and the access control generated from the key table (monitor.py subscribes only to "
              "what an identity may read)",
    "cli": "procs.py starts each service as a child process, `python -m rfcompass.cli run NAME`: a command line "
           "resolved in the child, not an import (the name -> module table is rfcompass.run, above the stages)",
}
# Not allowed, on purpose: `catalog`. It is a stage like the others (a service with its own keys);
# the services that need the catalog import its client themselves, the mesh needs none of it.

MODULE_IN_TEXT = re.compile(r"\brfcompass\.([A-Za-z_]\w*)")


def stages() -> set[str]:
    """Every top-level package and module of ``rfcompass`` but the mesh and the allowed ones."""
    src = ROOT / "services"
    names = {p.parent.name for p in src.glob("*/__init__.py")} | {p.stem for p in src.glob("*.py")}
    return names - {"__init__", "mesh", *ALLOWED}


def _docstrings(tree: ast.Module) -> set[int]:
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                ids.add(id(first.value))
    return ids


def imported(source: str, package: str = "rfcompass.mesh") -> list[tuple[int, str]]:
    """(line, dotted module name) of every module ``source`` imports or names in a string.

    ``package`` is the package the source lives in, against which relative imports resolve.
    """
    tree = ast.parse(source)
    skip = _docstrings(tree)
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join([*base, *([node.module] if node.module else [])])
            else:
                module = node.module or ""
            out.append((node.lineno, module))
            # `from .. import world` imports the sub-module `world`
            out += [(node.lineno, f"{module}.{a.name}") for a in node.names if a.name != "*"]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in skip:
            out += [(node.lineno, f"rfcompass.{m}") for m in MODULE_IN_TEXT.findall(node.value)]
    return out


def stage_imports(source: str, package: str = "rfcompass.mesh") -> list[tuple[int, str]]:
    forbidden = stages()
    return [(line, name) for line, name in imported(source, package)
            if name.split(".")[0] == "rfcompass" and len(name.split(".")) > 1 and name.split(".")[1] in forbidden]


def test_the_mesh_imports_no_stage():
    files = sorted(MESH.rglob("*.py"))
    assert len(files) > 10, f"no mesh modules found under {MESH}"
    seen = 0
    bad = []
    for path in files:
        source = path.read_text(encoding="utf-8")
        seen += len(imported(source))
        bad += [f"{path.relative_to(ROOT)}:{line}: {name}" for line, name in stage_imports(source)]
    assert seen > 50, "the walker found almost no imports: it is not reading the modules"
    assert not bad, "the mesh layer depends on a stage (move the code next to the stage, or invert the call):\n" + \
        "\n".join(bad)


def test_the_walker_sees_every_way_of_naming_a_stage():
    """The check above can fail: each form of dependency is caught, the allowed ones and docstrings are not."""
    source = '''"""Docstrings may mention rfcompass.world.clock.SimClock."""
import importlib
import rfcompass.planner.service
from ..tag_sensing.sweep import Sweep
from .. import localization
from ..core.errors import InputError
from ..secure.acl import readable_for
from . import codec


def f():
    """Nor rfcompass.grasp here."""
    from ..view.scene import McapScene
    return importlib.import_module("rfcompass.proximity.service"), ["python", "-m", "rfcompass.cli"]
'''
    found = {name for _, name in stage_imports(source)}
    assert found == {"rfcompass.planner.service", "rfcompass.tag_sensing.sweep", "rfcompass.tag_sensing.sweep.Sweep",
                     "rfcompass.localization", "rfcompass.view.scene", "rfcompass.view.scene.McapScene",
                     "rfcompass.proximity"}, found
    assert {"catalog", "world", "tag_sensing", "view", "demo", "run"} <= stages()
