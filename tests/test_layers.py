"""The package's layers, read from its imports (every one, those inside functions included).

``framework`` <- ``mechanism`` <- ``hardware`` and ``digital`` <- ``experiments`` <-
``reproduction``, ``studies`` and ``analysis`` <- ``cli``: a module imports only from its own
subpackage or from a lower layer. The simulated rig (``hardware``) and the 3 ms computer
(``digital``) never import each other, nor do the three top layers. No import cycle, no
relative import, no private name taken from another module. The compiled kernels
(``*_kernel.py``) import only other kernels and the framework's compiled helpers: their
on-disk cache is stamped with those files (framework/compiled.py), so a constant they
froze from any other module could go stale.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "stewart_drake"
#: Each subpackage's layer; a module may import from its own subpackage or a lower layer.
LAYERS = {
    "framework": 0,
    "mechanism": 1,
    "hardware": 2,
    "digital": 2,
    "experiments": 3,
    "reproduction": 4,
    "studies": 4,
    "analysis": 4,
}
#: The package's own top-level modules (the command line above every layer).
TOP_MODULES = {"__init__", "__main__", "cli"}
TOP_RANK = 5
KERNEL_SUPPORT = {"stewart_drake.framework.compiled", "stewart_drake.framework.layouts"}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


KNOWN = modules()


def resolve(name: str) -> str | None:
    """The package module that ``import name`` loads (the longest known prefix)."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        candidate = ".".join(parts[:k])
        if candidate in KNOWN:
            return candidate
    return None


class Imports(ast.NodeVisitor):
    """Every import of one module: ``(line, imported module, names taken from it)``, and
    its relative imports and attribute reads of another module's private names."""

    def __init__(self):
        self.edges, self.relative, self.aliases, self.private_reads = [], [], {}, []

    def visit_Import(self, node):
        for alias in node.names:
            if alias.name.startswith("stewart_drake"):
                target = resolve(alias.name)
                self.edges.append((node.lineno, target, ()))
                self.aliases[alias.asname or alias.name] = target
        self.generic_visit(node)

    def visit_ImportFrom(self, node):
        if node.level:
            self.relative.append(node.lineno)
        elif node.module and node.module.startswith("stewart_drake"):
            for alias in node.names:
                sub = resolve(f"{node.module}.{alias.name}")
                if sub is not None and sub == f"{node.module}.{alias.name}":
                    self.edges.append((node.lineno, sub, ()))  # a module of a package
                    self.aliases[alias.asname or alias.name] = sub
                else:
                    self.edges.append((node.lineno, resolve(node.module), (alias.name,)))
        self.generic_visit(node)

    def visit_Attribute(self, node):
        if (
            isinstance(node.value, ast.Name)
            and node.value.id in self.aliases
            and node.attr.startswith("_")
            and not node.attr.startswith("__")
        ):
            self.private_reads.append((node.lineno, f"{node.value.id}.{node.attr}"))
        self.generic_visit(node)


def read(path: Path) -> Imports:
    visitor = Imports()
    visitor.visit(ast.parse(path.read_text(), str(path)))
    return visitor


GRAPH = {name: read(path) for name, path in KNOWN.items()}


def layer(module: str) -> tuple[str, int]:
    """(subpackage, or "top" for the top-level modules; rank) of a package module."""
    part = module.split(".")[1] if "." in module else "__init__"
    if part in LAYERS:
        return part, LAYERS[part]
    assert part in TOP_MODULES, f"{module}: not in a layer (stewart_drake/{part})"
    return "top", TOP_RANK


def test_every_module_is_in_a_layer_and_the_top_holds_three_modules_at_most():
    top = {p.stem for p in PACKAGE.glob("*.py")}
    assert top <= TOP_MODULES, f"top-level modules besides {TOP_MODULES}: {top - TOP_MODULES}"
    assert {
        p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()
    } == set(LAYERS)
    for module in KNOWN:
        layer(module)
    assert len(KNOWN) > 60  # the package was read


def edge_violation(module: str, target: str | None) -> str | None:
    """Why ``module`` may not import ``target`` (None: it may)."""
    if target is None or target == "stewart_drake" and module != "stewart_drake":
        return f"{module} imports {target!r}, not one module of a layer"
    (here, rank), (there, target_rank) = layer(module), layer(target)
    if there != here and not target_rank < rank:
        return f"{module} ({here}, layer {rank}) imports {target} ({there}, layer {target_rank})"
    return None


def violations() -> list[str]:
    return [
        f"line {line}: {why}"
        for module, imports in GRAPH.items()
        for line, target, _ in imports.edges
        if (why := edge_violation(module, target)) is not None
    ]


def test_imports_point_down_the_layers_and_never_between_hardware_and_digital():
    assert violations() == []


def test_the_check_fails_on_an_upward_and_a_sideways_edge_and_a_cycle():
    """The rules on made-up edges: hardware importing digital, digital importing
    experiments, mechanism importing hardware and studies importing analysis are each
    reported, a downward edge is not; a made-up cycle is found."""
    bad = (
        ("stewart_drake.hardware.plant", "stewart_drake.digital.gains"),
        ("stewart_drake.digital.gains", "stewart_drake.experiments.runner"),
        ("stewart_drake.mechanism.geometry", "stewart_drake.hardware.plant"),
        ("stewart_drake.studies.report", "stewart_drake.analysis.leg_pd"),
    )
    assert all(edge_violation(m, t) for m, t in bad)
    assert (
        edge_violation("stewart_drake.experiments.runner", "stewart_drake.hardware.plant") is None
    )
    assert cycles({"a": ["b"], "b": ["c"], "c": ["a"], "d": ["a"]}) == [["a", "b", "c"]]


def module_graph() -> dict[str, list[str]]:
    return {
        m: sorted({t for _, t, _ in i.edges if t is not None and t != "stewart_drake"})
        for m, i in GRAPH.items()
    }


def cycles(graph: dict) -> list[list[str]]:
    """The cycles of an import graph (Tarjan's strongly connected components of more
    than one module, or a module importing itself)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in graph.get(v, ()):
                out.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle():
    assert cycles(module_graph()) == []


#: Code another tool writes (LCM's lcm-gen: relative imports in its package's __init__),
#: regenerated from its definitions and checked against them by tests/test_hil.py.
GENERATED = {m for m, path in KNOWN.items() if "generated by lcm-gen" in path.read_text()[:200]}


def test_absolute_imports_and_no_private_name_taken_from_another_module():
    assert GENERATED == {"stewart_drake.experiments.messages.stewart_lcm"}
    relative = [
        f"{m}:{line}" for m, i in GRAPH.items() if m not in GENERATED for line in i.relative
    ]
    private = [
        f"{m}:{line} imports {target}.{name}"
        for m, i in GRAPH.items()
        for line, target, names in i.edges
        for name in names
        if name.startswith("_") and not name.startswith("__") and target != m
    ]
    reads = [
        f"{m}:{line} reads {what}" for m, i in GRAPH.items() for line, what in i.private_reads
    ]
    assert (relative, private, reads) == ([], [], [])


@pytest.mark.parametrize("module", sorted(m for m in KNOWN if m.endswith("_kernel")))
def test_a_kernel_imports_only_kernels_and_the_compiled_helpers(module):
    targets = {t for _, t, _ in GRAPH[module].edges}
    assert all(t.endswith("_kernel") or t in KERNEL_SUPPORT for t in targets), targets
