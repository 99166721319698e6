"""The structure's contract, measured by tools/layers.py: no import circles, no arrow running
back up the layers (the runtime imports neither the link nor the capture; the config nothing
above it)."""

from pathlib import Path

from tools.layers import measure

ROOT = Path(__file__).resolve().parents[1]


def test_no_import_circles_and_no_arrows_up_the_layers():
    m = measure(ROOT)
    assert m["circles"] == [], m["circles"]
    assert m["up_arrows"] == [], m["up_arrows"]


def test_the_runtime_imports_neither_the_link_nor_the_capture():
    import ast

    for path in (ROOT / "raptor" / "runtime").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for name in names:
                assert not name.startswith(("raptor.link", "raptor.capture")), (path, name)
