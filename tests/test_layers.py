"""The import graph of the project's own modules: no cycle, no upward import across the
layers tapsuite -> validation -> edmd -> analysis (docs/architecture.md), and imports of our
own modules at module top (a function-level import hides the graph; only optional heavy
third-party ones may wait for the function that needs them)."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = {"analysis": 0, "edmd": 1, "validation": 2, "tapsuite": 3}
#: Modules whose function-level imports of our own modules are there by design, and why.
#: tapsuite.cli: each command imports the layers it runs inside its function, so that
#: `tapsuite --help`, `--version` and a bad argument load none of numpy, h5py, scipy,
#: matplotlib or LAMMPS (test_the_command_line_starts_without_the_heavy_modules): hoisted,
#: they would make every start of the command cost ~1.5 s instead of ~0.1 s. Elsewhere only
#: optional heavy third-party modules (lammps, distributed, matplotlib, MDAnalysis) wait for
#: the function that needs them. The list may only shrink.
LAZY_BY_DESIGN = {"tapsuite.cli"}
#: What the command line's start must not load (third-party, or our compiled core).
HEAVY = ("numpy", "h5py", "scipy", "matplotlib", "lammps", "distributed", "MDAnalysis", "edmd._core")


def modules() -> dict[str, Path]:
    out = {}
    for pkg in LAYERS:
        for py in sorted((ROOT / pkg).rglob("*.py")):
            parts = py.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = py
    return out


def imports(name: str, path: Path, mods) -> list[tuple[str, int, bool]]:
    """(imported project module, line, at module top) for every import in the file."""
    tree = ast.parse(path.read_text())
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    top = {id(n) for n in tree.body}
    for n in tree.body:  # a top-level try/if block is still the module's top
        if isinstance(n, (ast.Try, ast.If)):
            top |= {id(x) for x in ast.walk(n)}
    found = []
    for node in ast.walk(tree):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
        for t in targets:
            while t and t not in mods:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.append((t, node.lineno, id(node) in top))
    return found


def graph():
    mods = modules()
    return mods, {m: imports(m, p, mods) for m, p in mods.items()}


def test_no_upward_import_across_the_layers():
    _, g = graph()
    bad = [f"{m}:{line} imports {t}" for m, edges in g.items() for t, line, _ in edges
           if LAYERS[t.split(".")[0]] > LAYERS[m.split(".")[0]]]
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_no_import_cycle():
    _, g = graph()
    edges = {m: sorted({t for t, _, _ in e if t.rpartition(".")[0] != m and not m.startswith(t + ".")})
             for m, e in g.items()}
    # Tarjan's strongly connected components
    index, low, stack, on, sccs, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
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
                sccs.append(sorted(comp))

    for v in edges:
        if v not in index:
            visit(v)
    assert not sccs, "import cycles: " + "; ".join(" <-> ".join(c) for c in sccs)


def test_own_modules_are_imported_at_module_top():
    _, g = graph()
    late = [f"{m}:{line} imports {t} inside a function" for m, edges in g.items()
            for t, line, at_top in edges if not at_top and m not in LAZY_BY_DESIGN]
    assert not late, "function-level imports of our own modules:\n" + "\n".join(late)


def test_the_command_line_starts_without_the_heavy_modules():
    # why tapsuite.cli is in LAZY_BY_DESIGN: building the parser (what --help and a bad
    # argument need) imports none of the heavy modules
    code = ("import sys, tapsuite.cli as c; c._parser(); "
            f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == "", f"tapsuite --help would import {out.stdout.strip()}"
