"""Imports go downwards only: records and format → sources and replay → matcher → daemon and CLI.

Every import in the product packages (lazy ones inside functions too) is read from the source
with ``ast`` and checked against the layers below; ``logger`` and ``replay`` sit side by side
and must not import each other. What already breaks the rule is listed in ``KNOWN``, to be
removed as each is fixed: the test fails on any new upward import, and on a listed one that is
gone (so the list only shrinks)."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("vehicle", "logger", "replay", "matcher", "fleet", "trasse")
#: (module prefix, layer); the longest matching prefix wins
LAYERS = {"vehicle": 0, "logger": 1, "replay": 1, "matcher": 2,
          "logger.daemon": 3, "fleet": 3, "trasse": 3}
SIDEWAYS = {frozenset({"logger", "replay"})}

#: upward or sideways imports that exist today (importer -> imported), to be removed
KNOWN: set[tuple[str, str]] = set()


def _layer(module: str) -> tuple[str, int] | None:
    best = None
    for prefix in LAYERS:
        if (module == prefix or module.startswith(prefix + ".")) and (
                best is None or len(prefix) > len(best)):
            best = prefix
    return None if best is None else (best, LAYERS[best])


def _imports(path: Path, module: str):
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                yield ".".join([*base, node.module] if node.module else base)
            elif node.module:
                yield node.module


def upward_imports() -> set[tuple[str, str]]:
    found = set()
    for package in PACKAGES:
        for path in sorted((REPO / package).rglob("*.py")):
            module = ".".join(path.relative_to(REPO).with_suffix("").parts)
            module = module.removesuffix(".__init__")
            mine = _layer(module)
            for target in _imports(path, module):
                theirs = _layer(target)
                if mine is None or theirs is None:
                    continue
                top = frozenset({mine[0].split(".")[0], theirs[0].split(".")[0]})
                if theirs[1] > mine[1] or (theirs[1] == mine[1] and top in SIDEWAYS):
                    found.add((module, target))
    return found


def test_imports_go_downwards_only() -> None:
    found = upward_imports()
    assert sorted(found - KNOWN) == [], "new upward or sideways imports"
    # (an entry whose importer is not in this tree yet, e.g. on a branch still to be merged,
    # is not counted as fixed)
    present = {(a, b) for a, b in KNOWN if _module_path(a) is not None}
    assert sorted(present - found) == [], "fixed: remove these from KNOWN"


def _module_path(module: str) -> Path | None:
    base = REPO.joinpath(*module.split("."))
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None
