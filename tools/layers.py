"""The structure's measures: import circles, arrows back up the layers, sizes, ``Any``/getattr.

``python -m tools.layers`` reads every module of ``raptor/`` and ``drivers/`` (with :mod:`ast`,
importing nothing), builds the module import graph — every ``import``/``from … import`` at any
depth, those under ``if TYPE_CHECKING:`` too (a type is a dependency) — and prints:

* the import circles between modules (strongly connected components of more than one module);
* every arrow from a module to one of a higher layer (:data:`LAYERS`, lowest first);
* the largest class (lines) and the size of each ``raptor/runtime/`` file;
* the counts of ``Any`` (every use of the name, and annotations that are ``Any`` alone) and
  of three-argument ``getattr(x, "y", default)`` calls.

``--json`` prints the same as one JSON document. Exit 0 always: it is a measure, not a gate.
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
from pathlib import Path

ROOTS = ("raptor", "drivers")

#: Layers, lowest first: a module may import its own layer and those below it. The first prefix
#: that matches a module's dotted name (``=name``: that module only) decides its layer.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("drivers",),
    ("=raptor", "raptor.errors", "raptor.clock", "raptor.tomlcheck", "raptor.body",
     "raptor.energy_model", "raptor.interrupt"),
    # the estimator and the blocked-robot detector are algorithm libraries (they import
    # raptor.errors at most); the runtime config reads their settings models, as it reads each
    # room's. The bed format, the plan and the exact body checks are the data both sides share.
    ("raptor.estimation", "=raptor.mission.blocked", "raptor.bed", "raptor.plan",
     "raptor.geofence"),
    ("raptor.config",),
    ("raptor.mission", "raptor.footprint", "raptor.energy", "raptor.energy_meter"),
    ("raptor.runtime",),
    ("raptor.link", "raptor.capture"),
    ("raptor.console", "raptor.sim"),
    # the programs; a module not ranked above ranks here (the top) until it is named
    ("raptor.programs", "raptor.cli", "raptor.__main__", "raptor"),
)


def layer_of(module: str) -> int:
    for rank, prefixes in enumerate(LAYERS):
        for p in prefixes:
            if p.startswith("="):
                if module == p[1:]:
                    return rank
            elif module == p or module.startswith(p + "."):
                return rank
    raise KeyError(module)


def module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports(tree: ast.AST, module: str, is_package: bool, known: set[str]) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = module.split(".") if is_package else module.split(".")[:-1]
                pkg = pkg[: len(pkg) - node.level + 1]
                base = ".".join(pkg + ([base] if base else []))
            subs = [f"{base}.{a.name}" for a in node.names]
            names = [n for n in subs if n in known]
            if len(names) < len(subs):  # names defined in the module itself
                names.append(base)
        for name in names:
            while name and name not in known:
                name = name.rpartition(".")[0]
            if name and name != module:
                out.add(name)
    return out


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components of more than one node."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []
    counter = [0]
    sys.setrecursionlimit(10000)

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _is_any(node: ast.AST) -> bool:
    return ((isinstance(node, ast.Name) and node.id == "Any")
            or (isinstance(node, ast.Attribute) and node.attr == "Any"))


def measure(root: Path) -> dict[str, object]:
    files = {module_name(root, p): p for r in ROOTS for p in sorted((root / r).rglob("*.py"))}
    known = set(files)
    graph: dict[str, set[str]] = {}
    any_count = bare_any = getattr_count = 0
    classes: list[tuple[int, str]] = []
    for mod, path in files.items():
        tree = ast.parse(path.read_text(), str(path))
        graph[mod] = imports(tree, mod, path.name == "__init__.py", known)
        for node in ast.walk(tree):
            if _is_any(node):
                any_count += 1
            elif isinstance(node, ast.arg | ast.AnnAssign | ast.FunctionDef | ast.AsyncFunctionDef):
                ann = node.returns if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) \
                    else node.annotation
                bare_any += ann is not None and _is_any(ann)
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                  and node.func.id == "getattr" and len(node.args) == 3):
                getattr_count += 1
            elif isinstance(node, ast.ClassDef):
                size = (node.end_lineno or node.lineno) - node.lineno + 1
                classes.append((size, f"{mod}.{node.name}"))
    up = sorted(f"{a} -> {b}" for a, targets in graph.items() for b in targets
                if layer_of(b) > layer_of(a))
    runtime_files = {str(p.relative_to(root)): len(p.read_text().splitlines())
                     for m, p in files.items() if m.startswith("raptor.runtime")}
    classes.sort(reverse=True)
    return {"circles": circles(graph), "up_arrows": up,
            "largest_classes": [{"class": n, "lines": s} for s, n in classes[:3]],
            "runtime_files": runtime_files, "any": any_count, "bare_any": bare_any,
            "getattr_default": getattr_count}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.layers", description=__doc__)
    parser.add_argument("--json", action="store_true", help="print one JSON document")
    parser.add_argument("--root", default=str(Path(__file__).resolve().parent.parent))
    args = parser.parse_args(argv)
    m = measure(Path(args.root))
    if args.json:
        print(json.dumps(m, indent=2))
        return 0
    circ = m["circles"]
    print(f"import circles: {len(circ)}")  # type: ignore[arg-type]
    for c in circ:  # type: ignore[attr-defined]
        print("  " + " <-> ".join(c))
    print(f"arrows up the layers: {len(m['up_arrows'])}")  # type: ignore[arg-type]
    for a in m["up_arrows"]:  # type: ignore[attr-defined]
        print("  " + a)
    print("largest classes: " + ", ".join(f"{c['class']} {c['lines']}"
                                          for c in m["largest_classes"]))  # type: ignore
    print("runtime files: " + ", ".join(f"{k} {v}" for k, v in sorted(
        m["runtime_files"].items())))  # type: ignore[attr-defined]
    print(f"Any: {m['any']} (annotations that are just Any: {m['bare_any']})  "
          f"getattr(x, 'y', default): {m['getattr_default']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
