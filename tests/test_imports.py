"""The import graph: no cycles (function-level imports counted), no imports hidden in functions, every module
importable alone.

The graph is read from the source with ``ast``: an edge for every ``import`` and ``from … import`` of a
project module, wherever it stands (module level or inside a function), plus an edge to each subpackage
whose ``__init__`` Python runs first (``from .._fit._losses import x`` runs ``fitkit/_fit/__init__.py``).
The root packages' own ``__init__`` (the public surfaces) are not counted as imported by their submodules:
every submodule runs them first by construction, and they only re-export.
"""

import ast
import pathlib
import subprocess
import sys
import textwrap


ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = {"fitkit": "fitkit", "data_synth": "data_synth", "cli": "fitkit_cli"}  # folder -> import name
#: the only modules allowed to import project modules inside functions: lazy, for start-up time, and said
#: so in their docstrings (``fitkit --help`` must not import JAX)
LAZY = {"fitkit_cli._commands": "Lazy imports, for start-up time"}


def modules(root: pathlib.Path, packages: dict) -> dict:
    out = {}
    for folder, name in packages.items():
        for path in sorted((root / folder).rglob("*.py")):
            parts = [name, *path.relative_to(root / folder).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def import_edges(mods: dict):
    """(source, target, line, inside_a_function) for every import of a project module."""
    roots = {m.split(".")[0] for m in mods}
    edges = []
    for mod, path in mods.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        top = {id(n) for n in tree.body}
        is_pkg = path.name == "__init__.py"
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = mod.split(".")[: len(mod.split(".")) - node.level + (1 if is_pkg else 0)]
                    base = ".".join(base + ([node.module] if node.module else []))
                else:
                    base = node.module
                names = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            for target in names:
                if target.split(".")[0] not in roots:
                    continue
                while target not in mods and "." in target:
                    target = target.rpartition(".")[0]
                chain = [target]
                parent = target.rpartition(".")[0]
                while "." in parent and not mod.startswith(parent + "."):  # subpackages run first
                    chain.append(parent)
                    parent = parent.rpartition(".")[0]
                for t in chain:
                    if t in mods and t != mod:
                        edges.append((mod, t, node.lineno, id(node) not in top))
    return edges


def cycles(mods: dict, edges) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    graph = {m: sorted({t for s, t, _, _ in edges if s == m}) for m in mods}
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]
    for start in graph:
        if start in index:
            continue
        work = [(start, 0)]
        while work:
            v, i = work.pop()
            if i == 0:
                index[v] = low[v] = counter[0]
                counter[0] += 1
                stack.append(v)
                on.add(v)
            if i < len(graph[v]):
                work.append((v, i + 1))
                w = graph[v][i]
                if w not in index:
                    work.append((w, 0))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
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
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[v])
    return out


MODULES = modules(ROOT, PACKAGES)
EDGES = import_edges(MODULES)


def test_the_import_graph_has_no_cycle():
    found = cycles(MODULES, EDGES)
    assert not found, "import cycles (function-level imports counted): " + "; ".join(" ↔ ".join(c) for c in found)


def test_no_project_import_is_hidden_in_a_function():
    hidden = [f"{s} line {line} imports {t}" for s, t, line, inside in EDGES if inside and s not in LAZY]
    assert not hidden, "function-level imports of project modules: " + "; ".join(hidden)
    for mod, phrase in LAZY.items():
        assert phrase in (ast.get_docstring(ast.parse(MODULES[mod].read_text(encoding="utf-8"))) or ""), \
            f"{mod} imports lazily: its docstring must say so ({phrase!r})"


def test_the_checks_find_a_cycle_hidden_in_a_function(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .sub.b import g\n\ndef f():\n    return g()\n")
    (pkg / "sub" / "__init__.py").write_text("from .b import g\n")
    (pkg / "sub" / "b.py").write_text("def g():\n    from ..a import f  # hides the cycle\n    return f\n")
    (pkg / "c.py").write_text("from .a import f\n")
    mods = modules(tmp_path, {"pkg": "pkg"})
    edges = import_edges(mods)
    assert cycles(mods, edges) == [["pkg.a", "pkg.sub", "pkg.sub.b"]]
    assert [(s, t, inside) for s, t, _, inside in edges if inside] == [("pkg.sub.b", "pkg.a", True)]


def test_every_module_imports_alone():
    """Each module imported first in a fresh module table (JAX and NumPy stay loaded: they are not ours)."""
    script = textwrap.dedent("""
        import importlib, sys, traceback
        failed = []
        for name in sys.argv[1:]:
            for m in [m for m in sys.modules if m.split(".")[0] in ("fitkit", "fitkit_cli", "data_synth")]:
                del sys.modules[m]
            try:
                importlib.import_module(name)
            except Exception:
                failed.append(name + ": " + traceback.format_exc().strip().splitlines()[-1])
        print("\\n".join(failed))
        sys.exit(1 if failed else 0)
    """)
    run = subprocess.run([sys.executable, "-c", script, *MODULES], capture_output=True, text=True, cwd=ROOT,
                         timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr[-2000:]



def test_every_package_is_installed():
    """pyproject's explicit package list names every package folder (a non-editable install would drop one)."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    packages = {m for m, p in MODULES.items() if p.name == "__init__.py"}
    assert packages == listed, (sorted(packages - listed), sorted(listed - packages))
