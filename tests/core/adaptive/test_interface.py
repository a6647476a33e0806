"""The adaptive package's interface: what the rest of icemap imports is its ``__init__``; its
modules are private to it, and its method name is the registry's entry for it."""

import re
from pathlib import Path

import icemap.core.adaptive as adaptive
from icemap.methods import METHODS

ROOT = Path(__file__).resolve().parents[3]
PACKAGE = ROOT / "src" / "icemap" / "core" / "adaptive"
# an import of one of its private modules; what is imported from the package itself
PRIVATE_MODULE = re.compile(r"^\s*(from|import) icemap\.core\.adaptive\._", re.M)
FROM_PACKAGE = re.compile(r"^\s*from icemap\.core\.adaptive import (\([^)]*\)|[^\n]*)", re.M)


def _imports_private(text: str) -> bool:
    return bool(PRIVATE_MODULE.search(text)) or any(
        re.search(r"\b_\w", names) for names in FROM_PACKAGE.findall(text))


def test_nothing_outside_the_package_imports_its_private_modules():
    outside = [p for folder in ("src", "benchmarks") for p in (ROOT / folder).rglob("*.py")
               if PACKAGE not in p.parents]
    assert outside  # the scan sees the project
    offenders = [str(p.relative_to(ROOT)) for p in outside if _imports_private(p.read_text())]
    assert offenders == []


def test_the_check_sees_private_imports():
    assert _imports_private("from icemap.core.adaptive._model import CellGrid\n")
    assert _imports_private("x = 1\nfrom icemap.core.adaptive import (fit_background,\n  _a)\n")
    assert not _imports_private("from icemap.core.adaptive import fit_background\nx = _f()\n")


def test_public_names_and_the_registry_entry():
    assert all(hasattr(adaptive, name) and not name.startswith("_") for name in adaptive.__all__)
    entry = METHODS[adaptive.METHOD]
    module, function = entry.target.split(":")
    assert module == "icemap.core.adaptive" and getattr(adaptive, function) is \
        adaptive.adaptive_method
