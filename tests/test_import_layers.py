"""Imports flow one way: no module imports a package in a higher layer of docs/architecture.md.

The layer table and its allowed exceptions are read from docs/architecture.md, so the document and
this test cannot drift apart. Every ``import``/``from ... import`` of ``rapt`` in every module under
src/rapt is checked, lazy imports inside functions included.
"""

from __future__ import annotations

import ast
import functools
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "rapt"
DOC = ROOT / "docs" / "architecture.md"


def _rows(marker: str) -> list[list[str]]:
    text = DOC.read_text(encoding="utf-8")
    m = re.search(rf"<!-- {marker}:begin -->(.*?)<!-- {marker}:end -->", text, re.S)
    assert m, f"{DOC}: no '<!-- {marker}:begin/end -->' table"
    lines = [ln.strip() for ln in m.group(1).strip().splitlines()]
    rows = [[c.strip() for c in ln.strip("|").split("|")] for ln in lines if ln.startswith("|")]
    return rows[2:]  # header and rule


def _names(cell: str) -> list[str]:
    return re.findall(r"`([^`]+)`", cell)


def layers() -> dict[str, int]:
    """Package (or top-level module) name -> layer, from the document."""
    out: dict[str, int] = {}
    for row in _rows("layers"):
        for name in _names(row[1]):
            assert name not in out, f"{DOC}: {name!r} is in two layers"
            out[name] = int(row[0])
    return out


def exceptions() -> set[tuple[str, str]]:
    return {(_names(r[0])[0], _names(r[1])[0]) for r in _rows("exceptions")}


def _group(module: str) -> str:
    """``rapt.monitor.scorer`` -> ``monitor``; ``rapt.checkpoint`` -> ``checkpoint``; ``rapt`` -> ``rapt``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "rapt"


def _modules() -> dict[str, Path]:
    out = {}
    for path in SRC.rglob("*.py"):
        parts = path.relative_to(SRC.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def imports(module: str, path: Path) -> set[str]:
    """Every rapt module ``module`` imports (absolute or relative, anywhere in the file)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                found.add(".".join(base + ([node.module] if node.module else [])))
            elif node.module:
                found.add(node.module)
    return {m for m in found if m == "rapt" or m.startswith("rapt.")}


@functools.cache
def _edges() -> set[tuple[str, str]]:
    """(importing package, imported package) for every import of the package."""
    return {(_group(m), _group(t)) for m, path in _modules().items() for t in imports(m, path)}


@functools.cache
def back_edges() -> dict[tuple[str, str], str]:
    """(module, imported package) -> what is wrong, for every import that goes up the table."""
    layer, allowed = layers(), exceptions()
    bad = {}
    for module, path in sorted(_modules().items()):
        src = _group(module)
        for target in sorted(imports(module, path)):
            dst = _group(target)
            if dst == src or (src, dst) in allowed:
                continue
            if src not in layer or dst not in layer:
                missing = src if src not in layer else dst
                bad[module, dst] = f"package {missing!r} is not in the layer table of {DOC.name}"
            elif layer[dst] > layer[src] or (layer[dst] == layer[src] and layer[src] != 0):
                bad[module, dst] = (f"{module} (layer {layer[src]}, {src}) imports {target} "
                                    f"(layer {layer[dst]}, {dst})")  # fmt: skip
    return bad


def test_every_package_has_a_layer():
    """Each package and top-level module under src/rapt appears in the document's layer table."""
    layer = layers()
    missing = sorted({_group(m) for m in _modules()} - set(layer))
    assert not missing, f"add {missing} to the layer table in {DOC}"


def test_no_import_goes_up_the_layers():
    """No module imports a package in a higher layer, except the document's exceptions table."""
    bad = back_edges()
    assert not bad, "imports against docs/architecture.md:\n" + "\n".join(sorted(bad.values()))


def test_every_documented_exception_is_still_needed():
    """Each row of the exceptions table names an edge that exists and goes up the layers: a fixed
    exception is deleted from the document, so the table only lists what the code does."""
    layer, edges = layers(), _edges()
    for src, dst in sorted(exceptions()):
        assert layer[dst] > layer[src], f"{DOC.name}: the exception {src} -> {dst} does not go up"
        assert (src, dst) in edges, f"{DOC.name}: {src} no longer imports {dst}; delete the row"


def test_the_checker_sees_lazy_and_relative_imports(tmp_path):
    """Imports inside functions and relative imports are parsed, not only the module header."""
    f = tmp_path / "mod.py"
    f.write_text("def f():\n    from rapt.cli import main\n\nfrom ..sim import render\nimport numpy\n")
    assert imports("rapt.monitor.mod", f) == {"rapt.cli", "rapt.sim"}
