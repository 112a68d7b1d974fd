"""The layers of the package (docs/architecture.md): no module imports one of a higher layer.

The layer table is read from the architecture page (its one owner). Every module of ``src/eskf``
is parsed with ``ast``; imports at module level and inside functions (lazy imports) both count.
An upward import must be listed in ``ALLOWED`` with its reason.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
PAGE = ROOT / "docs" / "architecture.md"

# (importer, imported) -> why this upward import is acceptable. Empty today: keep it short.
ALLOWED: dict[tuple[str, str], str] = {}


def layer_table(text: str) -> dict[str, int]:
    """``{module pattern: layer}`` from the table between the ``layers`` markers of the page.

    A pattern is a module path relative to ``eskf`` (``"cli"``), ``"eskf"`` for the package, or
    ``"io.*"`` for everything below ``io``.
    """
    m = re.search(r"<!-- layers: .*?-->\n(.*?)<!-- /layers -->", text, flags=re.S)
    assert m, "docs/architecture.md lacks the layer table"
    table = {}
    for row in m.group(1).splitlines():
        cells = [c.strip() for c in row.strip().strip("|").split("|")]
        if len(cells) != 3 or not cells[0].isdigit():
            continue
        for name in re.findall(r"`([\w.*]+)`", cells[2]):
            assert name not in table, f"{name} is in two layers"
            table[name] = int(cells[0])
    assert table, "empty layer table"
    return table


def layer_of(module: str, table: dict[str, int]) -> int | None:
    """The layer of ``module`` (``"eskf.io.euroc"``): its own entry, else its package's ``.*``."""
    rel = module[len("eskf."):] if module != "eskf" else "eskf"
    if rel in table:
        return table[rel]
    parts = rel.split(".")
    for k in range(len(parts) - 1, 0, -1):
        if ".".join(parts[:k]) + ".*" in table:
            return table[".".join(parts[:k]) + ".*"]
    return None


def module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports_of(source: str, module: str, is_package: bool) -> list[tuple[str, int]]:
    """``(imported eskf module, line)`` of every import of ``source``, lazy ones included.

    ``from eskf import filter`` counts as importing ``eskf.filter``; ``from eskf import Filter``
    (a name of the package) as importing ``eskf``.
    """
    pkg = module if is_package else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names if a.name.split(".")[0] == "eskf"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "eskf":
                continue
            for a in node.names:  # a submodule imported by name, or a name of the module
                sub = f"{target}.{a.name}"
                is_sub = (SRC / Path(*sub.split("."))).is_dir() or (SRC / Path(*sub.split("."))).with_suffix(".py").is_file()
                found.append((sub if is_sub else target, node.lineno))
    return found


def violations(table: dict[str, int]) -> list[str]:
    out = []
    for path in sorted((SRC / "eskf").rglob("*.py")):
        module = module_name(path)
        own = layer_of(module, table)
        if own is None:
            out.append(f"{module}: not in the layer table of docs/architecture.md")
            continue
        for imported, line in imports_of(path.read_text(encoding="utf-8"), module, path.name == "__init__.py"):
            theirs = layer_of(imported, table)
            if theirs is None:
                continue  # reported as a module of its own
            if theirs > own and (module, imported) not in ALLOWED:
                out.append(f"{path.relative_to(ROOT)}:{line}: {module} (layer {own}) imports {imported} (layer {theirs})")
    return out


def test_no_module_imports_a_higher_layer():
    table = layer_table(PAGE.read_text(encoding="utf-8"))
    assert violations(table) == []


def test_allowed_exceptions_have_reasons():
    assert all(reason.strip() for reason in ALLOWED.values())


def test_the_check_catches_upward_and_lazy_imports():
    """The checker itself: an upward import is found at module level, inside a function and in
    the relative forms; an import of the same or a lower layer is not."""
    table = {"quaternion": 1, "propagator": 2, "io.*": 3, "cli": 4, "eskf": 4}
    assert layer_of("eskf.io.euroc", table) == 3 and layer_of("eskf", table) == 4
    src = "from . import quaternion\n" "def f():\n    from .io import euroc\n    import eskf.cli\n"
    found = imports_of(src, "eskf.propagator", False)
    assert ("eskf.quaternion", 1) in found and ("eskf.io.euroc", 3) in found and ("eskf.cli", 4) in found
    up = [m for m, _ in found if layer_of(m, table) > table["propagator"]]
    assert up == ["eskf.io.euroc", "eskf.cli"]
    # "from eskf import Filter" inside the math would import the facade (layer 4)
    assert imports_of("from eskf import Filter\n", "eskf.state", False) == [("eskf", 1)]


@pytest.mark.parametrize("name", ["eskf", "cli", "io.*", "quaternion", "filter"])
def test_table_names_existing_modules(name):
    table = layer_table(PAGE.read_text(encoding="utf-8"))
    assert name in table
    for pattern in table:
        rel = pattern.removesuffix(".*")
        path = SRC / "eskf" / Path(*rel.split(".")) if rel != "eskf" else SRC / "eskf"
        assert path.is_dir() or path.with_suffix(".py").is_file(), f"{pattern}: no such module"
