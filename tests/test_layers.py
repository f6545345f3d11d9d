"""The import direction: the library never imports the command line, and no modules import each other.

Every module of ``jaxwalk/`` and ``optimize/`` is parsed with ``ast``; its imports are collected at
module level *and* inside functions (a function-level import is still a dependency, only a later one).
Command-line modules are those named ``cli*.py`` or ``__main__.py``; every other module is library.
"""

import ast
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("jaxwalk", "optimize")


def _module_name(path: Path) -> str:
    parts = path.relative_to(REPO_ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {
    _module_name(p): p
    for pkg in PACKAGES
    for p in sorted((REPO_ROOT / pkg).rglob("*.py"))
    if "__pycache__" not in p.parts
}


def is_cli(module: str) -> bool:
    """A command-line module: ``cli*.py`` or ``__main__.py``."""
    leaf = module.rsplit(".", 1)[-1]
    return leaf.startswith("cli") or leaf == "__main__"


def _resolve(name: str) -> str | None:
    """The module of ours that an imported dotted name refers to (its longest known prefix), or None."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def imports_of(module: str) -> dict[str, int]:
    """Our modules that ``module`` imports (anywhere in its file) -> line of the first such import."""
    tree = ast.parse(MODULES[module].read_text(), filename=str(MODULES[module]))
    is_pkg = MODULES[module].name == "__init__.py"
    found: dict[str, int] = {}
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the module's package
                base = module.split(".")
                base = base[: len(base) - node.level + (1 if is_pkg else 0)]
                prefix = ".".join([*base, node.module] if node.module else base)
            else:
                prefix = node.module
            # "from pkg import sub" imports the submodule pkg.sub when there is one
            names = [f"{prefix}.{a.name}" if f"{prefix}.{a.name}" in MODULES else prefix for a in node.names]
        for name in names:
            target = _resolve(name)
            if target is not None and target != module:
                found.setdefault(target, node.lineno)
    return found


GRAPH = {m: imports_of(m) for m in MODULES}


def test_the_modules_are_found():
    assert {"jaxwalk.cli", "jaxwalk.sweep", "jaxwalk.simulate", "optimize.cli", "optimize.loop"} <= set(
        MODULES
    )
    assert GRAPH["jaxwalk.cli"]["jaxwalk.cli_common"]  # "from jaxwalk import cli_common as cc"


def test_no_library_module_imports_the_command_line():
    bad = [
        f"{MODULES[m].relative_to(REPO_ROOT)}:{line} imports {target}"
        for m, deps in GRAPH.items()
        if not is_cli(m)
        for target, line in deps.items()
        if is_cli(target)
    ]
    assert not bad, "library -> command line imports:\n" + "\n".join(bad)


def _cycles(graph: dict[str, dict]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles():
    cycles = _cycles(GRAPH)
    assert not cycles, "import cycles (module or function level):\n" + "\n".join(
        " <-> ".join(c) for c in cycles
    )


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b": 1}, "b": {"c": 1}, "c": {"a": 1}, "d": {"a": 1}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b": 1}, "b": {}}) == []


@pytest.mark.parametrize(
    "module", ["jaxwalk.sweep", "jaxwalk.reproduce", "jaxwalk.design_map", "jaxwalk.runner"]
)
def test_library_modules_that_once_imported_the_cli(module):
    assert not [t for t in GRAPH[module] if is_cli(t)]
