"""The project's import graph and its layer rules, read from the source with :mod:`ast` (nothing is imported).

Layers (:data:`ALLOWED`: what each may import): ``core`` (``quad_attitude_env`` except its ``evaluation``
package) imports only itself; ``controllers`` the core; ``agents`` the core and ``controllers``; ``evaluation``
(``quad_attitude_env.evaluation``) the core only — it reaches the policies of ``controllers`` and ``agents``
through the providers they register by entry point (:mod:`quad_attitude_env.providers`), never by import;
``scripts`` (the ``scripts/`` folder and the commands installed with the package, :data:`COMMANDS`) anything.
Every ``import`` statement counts, also the lazy ones inside functions, and so do literal module names given to
``importlib.import_module``.

The checker reads source and imports nothing of what it polices, so it sits in the core as a leaf; its old path
``quad_attitude_env.evaluation.imports`` is an alias. Run it on any checkout::

    python -m quad_attitude_env.layers [ROOT]          # the graph, its cycles and the violations
"""

from __future__ import annotations

import argparse
import ast
import sys
from dataclasses import dataclass
from pathlib import Path

LAYERS = ("core", "controllers", "agents", "evaluation", "scripts")
"""Layer names."""
ALLOWED = {
    "core": {"core"},
    "controllers": {"core", "controllers"},
    "agents": {"core", "controllers", "agents"},
    "evaluation": {"core", "evaluation"},
    "scripts": set(LAYERS),
}
"""The layers each layer may import (its own included)."""
PACKAGES = ("quad_attitude_env", "controllers", "agents", "scripts")
"""The top-level folders whose ``.py`` files form the graph."""
COMMANDS = "agents.commands"
"""The package of the console commands (the scripts' options and ``main``): the ``scripts`` layer, inside ``agents``
only so that the wheel carries it."""


@dataclass(frozen=True)
class Edge:
    """One import of a project module by a project module."""

    source: str
    target: str
    lazy: bool
    """True if the import sits inside a function (runs when called, not when the module is imported)."""
    line: int


def layer(module: str) -> str:
    """The layer a dotted module name belongs to."""
    top = module.split(".")[0]
    if module == COMMANDS or module.startswith(COMMANDS + "."):
        return "scripts"
    if top == "quad_attitude_env":
        return "evaluation" if module.split(".")[1:2] == ["evaluation"] else "core"
    return top if top in LAYERS else "external"


def module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _resolve(module: str, is_package: bool, node: ast.ImportFrom) -> list[str]:
    if node.level == 0:
        base = node.module or ""
    else:
        parts = module.split(".")
        keep = len(parts) - node.level + (1 if is_package else 0)
        base = ".".join(parts[:keep] + ([node.module] if node.module else []))
    # ``from pkg import sub`` imports the submodule when ``sub`` is one (and then not ``pkg``'s own names);
    # import_graph keeps ``pkg`` only for the names that are not submodules
    return [base, *(f"{base}.{a.name}" for a in node.names)]


def _imports(module: str, is_package: bool, tree: ast.AST) -> list[tuple[list[str], bool, int]]:
    """``(candidates, lazy, line)`` per import: ``[name]`` for ``import name``, ``[base, base.a, ...]`` for
    ``from base import a, ...``."""
    found: list[tuple[list[str], bool, int]] = []

    def visit(node: ast.AST, lazy: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = lazy or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
            if isinstance(child, ast.Import):
                found.extend(([a.name], lazy, child.lineno) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                found.append((_resolve(module, is_package, child), lazy, child.lineno))
            elif (
                isinstance(child, ast.Call)
                and isinstance(child.func, ast.Attribute | ast.Name)
                and getattr(child.func, "attr", getattr(child.func, "id", "")) == "import_module"
                and child.args
                and isinstance(child.args[0], ast.Constant)
                and isinstance(child.args[0].value, str)
            ):
                found.append(([child.args[0].value], lazy, child.lineno))
            visit(child, inner)

    visit(tree, False)
    return found


def import_graph(root: str | Path) -> tuple[list[str], list[Edge]]:
    """``(modules, edges)`` of the project below ``root``: every import between its modules."""
    root = Path(root).resolve()
    files = {
        module_name(root, p): p
        for pkg in PACKAGES
        if (root / pkg).is_dir()
        for p in sorted((root / pkg).rglob("*.py"))
        if "__pycache__" not in p.parts
    }
    edges: dict[tuple[str, str, bool], Edge] = {}
    for mod, path in files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for candidates, lazy, line in _imports(mod, path.name == "__init__.py", tree):
            base, subs = candidates[0], candidates[1:]
            targets = [base] if not subs else [t for t in subs if t in files]
            if subs and len(targets) < len(subs):  # some imported names are the package's own
                targets.append(base)
            for target in targets:
                while target and target not in files:  # ``a.b.c`` not a module: its package ``a.b`` is
                    target = target.rpartition(".")[0]
                if target and target != mod:
                    key = (mod, target, lazy)
                    if key not in edges and (mod, target, False) not in edges:
                        edges[key] = Edge(mod, target, lazy, line)
    # an eager edge makes a lazy one to the same target redundant
    eager = {(e.source, e.target) for e in edges.values() if not e.lazy}
    out = [e for e in edges.values() if not (e.lazy and (e.source, e.target) in eager)]
    return sorted(files), sorted(out, key=lambda e: (e.source, e.target))


def violations(edges: list[Edge]) -> list[str]:
    """The imports that break the layer rules (module docstring), one sentence each."""
    bad = []
    for e in edges:
        src, dst = layer(e.source), layer(e.target)
        if dst == "external" or src == "external" or dst in ALLOWED[src]:
            continue
        where = f"{e.source}:{e.line} imports {e.target}{' (lazily)' if e.lazy else ''}"
        hint = " (ask the policy providers, quad_attitude_env.providers)" if src == "evaluation" else ""
        bad.append(f"{where}: {src} must not import {dst}{hint}")
    return bad


def cycles(modules: list[str], edges: list[Edge]) -> list[list[str]]:
    """Strongly connected components with more than one module (import cycles, lazy edges included)."""
    succ: dict[str, list[str]] = {m: [] for m in modules}
    for e in edges:
        succ[e.source].append(e.target)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def strong(v: str) -> None:  # Tarjan
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in succ[v]:
            if w not in index:
                strong(w)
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
                out.append(sorted(comp))

    sys.setrecursionlimit(max(1000, 10 * len(modules)))
    for m in modules:
        if m not in index:
            strong(m)
    return sorted(out)


def report(root: str | Path) -> str:
    """The graph (one line per importing module, ``~`` marks a lazy import), its cycles and the violations."""
    modules, edges = import_graph(root)
    lines = [f"# import graph of {Path(root).resolve()} ({len(modules)} modules, {len(edges)} imports)"]
    for mod in modules:
        targets = [f"{'~' if e.lazy else ''}{e.target}" for e in edges if e.source == mod]
        if targets:
            lines.append(f"[{layer(mod)}] {mod} -> {', '.join(targets)}")
    layer_edges = sorted({(layer(e.source), layer(e.target)) for e in edges if layer(e.source) != layer(e.target)})
    lines.append("# layer edges: " + ", ".join(f"{a}->{b}" for a, b in layer_edges))
    found = cycles(modules, edges)
    lines.append(f"# cycles: {len(found)}")
    lines.extend("  " + " <-> ".join(c) for c in found)
    bad = violations(edges)
    lines.append(f"# layer violations: {len(bad)}")
    lines.extend("  " + b for b in bad)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("root", nargs="?", default=".", help="checkout to read (default: %(default)s)")
    args = parser.parse_args(argv)
    print(report(args.root))
    return 0


if __name__ == "__main__":
    sys.exit(main())
