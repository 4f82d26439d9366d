"""The package's layers import one way: sosrl modules are imported at module top only, lazy
imports are kept for heavy optional packages, and no module imports itself through a circle."""

import ast
from pathlib import Path

import sosrl

ROOT = Path(sosrl.__file__).parent

LAZY = {
    "pygame",
    "pymunk",
    "matplotlib",
    "tensorboard",
    "dask",
    "distributed",
    "dask_jobqueue",
    "PIL",
    "imageio",
    "imageio_ffmpeg",
}
"""Top-level packages that may be imported inside a function: heavy and optional to a user."""
LAZY_MODULES = {"torch.utils.tensorboard"}


def module_names(root: Path = ROOT) -> dict[str, Path]:
    """Dotted name of every module of the package (a package by its ``__init__``)."""
    names = {}
    for path in sorted(root.rglob("*.py")):
        parts = [root.name, *path.relative_to(root).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts.pop()
        names[".".join(parts)] = path
    return names


def imports(source: str, modules: set[str], package: str = "") -> list[tuple[str, int, bool]]:
    """``(imported module, line, at module top)`` for every import in ``source``.

    ``from P import x`` imports the module ``P.x`` when that is a module of the package, else
    ``P`` itself; a relative ``from .P import x`` is read from ``package``, the package the
    source's module is in. An import is at module top unless it sits inside a function (a class
    body, an ``if`` or a ``try`` at module level run when the module is imported).
    """
    found = []

    def absolute(node: ast.ImportFrom) -> str:
        if not node.level:
            return node.module or ""
        base = package.split(".")[: len(package.split(".")) - node.level + 1]
        return ".".join([*base, *([node.module] if node.module else [])])

    def visit(node: ast.AST, inner: bool) -> None:
        for child in ast.iter_child_nodes(node):
            nested = inner or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                found.extend((a.name, child.lineno, not inner) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                module = absolute(child)
                for alias in child.names:
                    sub = f"{module}.{alias.name}"
                    target = sub if sub in modules else module
                    found.append((target, child.lineno, not inner))
            visit(child, nested)

    visit(ast.parse(source), inner=False)
    return found


def inner_imports_refused(
    source: str, modules: set[str], package: str = ""
) -> list[tuple[str, int]]:
    """The imports inside functions that are not of a heavy optional package."""
    refused = []
    for target, line, top in imports(source, modules, package):
        if top:
            continue
        if target.split(".")[0] in LAZY or any(
            target == m or target.startswith(m + ".") for m in LAZY_MODULES
        ):
            continue
        refused.append((target, line))
    return refused


def package_of(name: str, packages: set[str]) -> str:
    """The package a module is in: itself for a package's ``__init__``."""
    return name if name in packages else name.rpartition(".")[0]


def import_graph(sources: dict[str, str], packages: set[str] = frozenset()) -> dict[str, set[str]]:
    """Module → the package modules its import executes first (module-top imports only).

    An import depends on the module it names (``from P import name`` on ``P`` itself, whose
    ``__init__`` must have defined ``name``). Importing ``a.b.c`` also runs the ``__init__`` of
    ``a`` and ``a.b``, unless the importer sits inside them (its own packages are already being
    imported): those edges count too, for a package ``__init__`` that imports a module which
    imports back into it is a circle at run time.
    """
    modules = set(sources)
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, source in sources.items():
        own = {".".join(name.split(".")[:i]) for i in range(1, name.count(".") + 2)}
        for target, _, top in imports(source, modules, package_of(name, packages)):
            if not top or target not in modules:
                continue
            if target != name:
                graph[name].add(target)
            parts = target.split(".")
            for i in range(1, len(parts)):
                step = ".".join(parts[:i])
                if step in modules and step not in own:
                    graph[name].add(step)
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected set of more than one module (Tarjan), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                found.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return sorted(found)


def package_sources() -> dict[str, str]:
    return {name: path.read_text() for name, path in module_names().items()}


def packages() -> set[str]:
    return {name for name, path in module_names().items() if path.name == "__init__.py"}


def test_sosrl_imports_sit_at_module_top_and_lazy_ones_are_heavy_optional_packages():
    sources = package_sources()
    modules, pkgs = set(sources), packages()
    refused = {}
    for name, source in sources.items():
        if bad := inner_imports_refused(source, modules, package_of(name, pkgs)):
            refused[name] = bad
    assert not refused, refused


def test_no_module_imports_itself_through_a_circle():
    assert circles(import_graph(package_sources(), packages())) == []


def test_the_checks_see_inner_imports_and_circles():
    modules = {"p", "p.a", "p.b"}
    source = "import os\n\ndef f():\n    import p.a\n    import pygame\n    import json\n"
    assert inner_imports_refused(source, modules) == [("p.a", 4), ("json", 6)]
    # p/__init__ imports p.a, which imports p.b, which imports a name from the package p.
    sources = {"p": "from p.a import x\n", "p.a": "import p.b\n", "p.b": "from p import x\n"}
    assert circles(import_graph(sources)) == [["p", "p.a", "p.b"]]
    # A module importing a sibling through their common package is no circle.
    sources = {"p": "from p.a import x\n", "p.a": "import p.b\n", "p.b": "import os\n"}
    assert circles(import_graph(sources)) == []
    # Importing p.b.c runs p.b's __init__ first: a circle when that imports the importer.
    sources = {"p": "", "p.a": "import p.b.c\n", "p.b": "import p.a\n", "p.b.c": ""}
    assert circles(import_graph(sources)) == [["p.a", "p.b"]]
    # Relative imports are read from the module's package, inside functions too.
    sources = {"p": "from .a import x\n", "p.a": "from . import b\n", "p.b": "from . import x\n"}
    assert circles(import_graph(sources, {"p"})) == [["p", "p.a", "p.b"]]
    inner = "def f():\n    from .a import x\n    from . import b\n"
    assert inner_imports_refused(inner, modules, "p") == [("p.a", 2), ("p.b", 3)]


DEVELOPMENT = Path(__file__).resolve().parent.parent / "docs" / "development.md"


def layer_units(sources: dict[str, str]) -> set[str]:
    """The units the layers order: the first name below ``sosrl`` (a package or a top-level
    module); the package's own ``__init__`` is ``sosrl``."""
    return {name.split(".")[1] if "." in name else name for name in sources}


def stated_layers(text: str) -> list[set[str]]:
    """The layers ``docs/development.md`` states, from the bottom: the ```` ```text ```` block
    after its ``### Layers`` heading lists them top first, one layer a line, units separated by
    commas (``cli`` on the first line, ``errors`` on the last)."""
    block = text.split("### Layers", 1)[1].split("```text\n", 1)[1].split("```", 1)[0]
    lines = [line.split("#")[0].strip() for line in block.splitlines()]
    return [{u.strip() for u in line.split(",")} for line in reversed(lines) if line]


def layer_violations(graph: dict[str, set[str]], layers: list[set[str]]) -> list[str]:
    """Every import of a unit in the same layer or a higher one than the importer's, as
    ``'a.b -> c.d'`` (module to module; imports within a unit are free)."""

    def unit(name: str) -> str:
        return name.split(".")[1] if "." in name else name

    level = {u: i for i, layer in enumerate(layers) for u in layer}
    found = []
    for importer, targets in sorted(graph.items()):
        for target in sorted(targets):
            a, b = unit(importer), unit(target)
            if a != b and level[b] >= level[a]:
                found.append(f"{importer} -> {target}")
    return found


def test_every_package_imports_only_the_layers_below_it_as_the_development_guide_states():
    sources = package_sources()
    layers = stated_layers(DEVELOPMENT.read_text())
    listed = [u for layer in layers for u in layer]
    assert len(listed) == len(set(listed)), "a unit is listed in two layers"
    assert set(listed) == layer_units(sources), "the guide's layers list every unit, no other"
    assert layer_violations(import_graph(sources, packages()), layers) == []


def test_the_layer_check_sees_an_import_upwards_or_sideways():
    text = "### Layers\n\n```text\ncli\nstudies, bench   # side by side\nerrors\n```\n"
    layers = stated_layers(text)
    assert layers == [{"errors"}, {"studies", "bench"}, {"cli"}]
    graph = {
        "sosrl.cli.main": {"sosrl.studies.runner", "sosrl.cli.common"},
        "sosrl.studies.runner": {"sosrl.errors", "sosrl.bench.envs"},  # sideways
        "sosrl.errors": {"sosrl.cli.main"},  # upwards
        "sosrl.bench.envs": set(),
        "sosrl.cli.common": set(),
    }
    assert layer_violations(graph, layers) == [
        "sosrl.errors -> sosrl.cli.main",
        "sosrl.studies.runner -> sosrl.bench.envs",
    ]
