"""Every third-party module the package imports is declared in pyproject.toml.

A package installed by hand on a developer's machine (or on CI's) hides a missing declaration until a
user on a fresh machine meets the ImportError. This walks every import statement of ``motionbridge/``
(module level and inside functions, through ``ast``) and of ``tests/``, and names each top-level module
that is neither in the standard library (``sys.stdlib_module_names``) nor provided by a distribution
declared for it (``importlib.metadata.packages_distributions()``): the package's imports against
``[project] dependencies``, the tests' against those plus the ``test`` extra.
"""

from __future__ import annotations

import ast
import re
import sys
import tomllib
from importlib.metadata import packages_distributions
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def _canonical(name: str) -> str:
    """A distribution name in PEP 503's normal form (``Python_Can`` -> ``python-can``)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def _requirement_name(req: str) -> str:
    """The distribution name of a PEP 508 requirement string (``"numpy>=1.26,<3"`` -> ``numpy``)."""
    m = re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)", req)
    if m is None:
        raise ValueError(f"pyproject.toml: cannot read the requirement {req!r}")
    return _canonical(m.group(1))


RUNTIME = frozenset(_requirement_name(r) for r in PYPROJECT["project"]["dependencies"])
TEST = RUNTIME | frozenset(_requirement_name(r) for r in PYPROJECT["project"]["optional-dependencies"]["test"])


def imported_top_level(folder: Path) -> dict[str, list[str]]:
    """Top-level module name -> the places (``file:line``) that import it, for every absolute import in
    the ``.py`` files under ``folder`` (relative imports are the package's own)."""
    found: dict[str, list[str]] = {}
    for path in sorted(folder.rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                found.setdefault(name.split(".")[0], []).append(f"{path.relative_to(ROOT)}:{node.lineno}")
    return found


def undeclared(imports: dict[str, list[str]], declared: frozenset[str]) -> list[str]:
    """One line per imported module that no declared distribution provides (the standard library and
    the package itself excepted)."""
    providers = packages_distributions()
    lines = []
    for module, where in sorted(imports.items()):
        if module in sys.stdlib_module_names or module == "motionbridge" or module == "__future__":
            continue
        dists = {_canonical(d) for d in providers.get(module, ())}
        if not dists & declared:
            why = (f"provided by {', '.join(sorted(dists))}, not declared" if dists
                   else "provided by no installed distribution")
            lines.append(f"{module} ({why}): imported at {', '.join(where[:3])}")
    return lines


def test_every_import_of_the_package_is_a_declared_runtime_dependency():
    bad = undeclared(imported_top_level(ROOT / "motionbridge"), RUNTIME)
    assert not bad, "undeclared in [project] dependencies:\n" + "\n".join(bad)


def test_every_import_of_the_tests_is_declared_for_them():
    bad = undeclared(imported_top_level(ROOT / "tests"), TEST)
    assert not bad, "undeclared in [project] dependencies or the test extra:\n" + "\n".join(bad)


@pytest.mark.parametrize("dist, module", [("pyarrow", "pyarrow"), ("python-can", "can"), ("numba", "numba")])
def test_the_check_names_a_module_whose_declaration_is_removed(dist, module):
    """The check itself can fail: with one declaration taken away, the module it provides is named."""
    assert dist in RUNTIME
    bad = undeclared(imported_top_level(ROOT / "motionbridge"), RUNTIME - {dist})
    assert any(line.startswith(f"{module} (") and dist in line for line in bad), bad


def test_imports_inside_functions_are_seen():
    """recording.py imports pyarrow inside its functions only: the walk must find it there."""
    where = imported_top_level(ROOT / "motionbridge")["pyarrow"]
    assert any(w.startswith("motionbridge/io/recording.py:") for w in where)
