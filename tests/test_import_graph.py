"""The package has no import cycles: no module imports, directly or through others (function-level
imports and package __init__ files included), a module that imports it back."""

import ast
from pathlib import Path

import shellinfer


def _modules() -> dict:
    """Dotted module name -> source file. The subpackages mapped from other folders (solver/ is
    shellinfer.solver, lookup_tables/ is shellinfer.lookup_tables) are found through the import
    system, so this works on an installed and on an editable checkout alike."""
    import shellinfer.lookup_tables
    import shellinfer.solver

    out = {}
    for package in (shellinfer, shellinfer.solver, shellinfer.lookup_tables):
        root = Path(package.__file__).parent
        for path in root.rglob("*.py"):
            parts = tuple(package.__name__.split(".")) + path.relative_to(root).with_suffix("").parts
            out.setdefault(".".join(parts[:-1] if parts[-1] == "__init__" else parts), path)
    return out


def _targets(module: str, node: ast.ImportFrom, modules: dict, is_package: bool) -> list:
    base = module.split(".") if is_package else module.split(".")[:-1]
    if node.level:
        base = base[: len(base) - (node.level - 1)]
        target = ".".join(base + ([node.module] if node.module else []))
    else:
        target = node.module
    return [f"{target}.{a.name}" if f"{target}.{a.name}" in modules else target for a in node.names]


def _graph(modules: dict) -> dict:
    graph = {m: set() for m in modules}
    for m, path in modules.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                names = _targets(m, node, modules, path.name == "__init__.py")
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            for t in names:
                # importing a.b.c runs a/__init__ and a/b/__init__ first
                parts = t.split(".")
                for k in range(1, len(parts) + 1):
                    dep = ".".join(parts[:k])
                    if dep in modules and dep != m and not m.startswith(dep + "."):
                        graph[m].add(dep)
    return graph


def _cycles(graph: dict) -> list:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter[0]
        counter[0] += 1
        stack.append(start)
        on.add(start)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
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
    return out


def test_no_import_cycles():
    modules = _modules()
    assert "shellinfer.solver.deflate" in modules and "shellinfer.report.html" in modules
    assert _cycles(_graph(modules)) == []


def test_the_cycle_finder_finds_a_cycle():
    """The check can fail: a two-module and a three-module cycle are reported, a chain is not."""
    graph = {"a": {"b"}, "b": {"a"}, "c": {"d"}, "d": {"e"}, "e": {"c"}, "f": {"a"}}
    assert sorted(_cycles(graph)) == [["a", "b"], ["c", "d", "e"]]
