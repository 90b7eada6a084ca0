"""Layers point down only (DESIGN.md, README "Layers"): every module of the package is parsed,
every import resolved (relative ones too, and those inside functions), and the test fails on
any import cycle and on any import of a higher layer."""
import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"

# highest first; a layer imports only the layers after it (peers in one layer may import each
# other, but never in a cycle). bench sits under cli: dbfly-bench measures the serve layer too.
LAYERS = (
    ("cli",),
    ("bench",),
    ("serve", "report"),
    ("tracking",),
    ("evaluation",),
    ("policy",),
    ("model",),
    ("sim",),
    ("data",),
    ("prompting",),
    ("deliberation", "variants"),
    ("geometry", "vocab", "decision", "workers", ""),  # "": the dbfly package itself (its version)
)
RANK = {name: len(LAYERS) - i for i, layer in enumerate(LAYERS) for name in layer}


def _modules() -> dict[str, tuple[Path, bool]]:
    mods = {}
    for p in sorted((SRC / "dbfly").rglob("*.py")):
        parts = list(p.relative_to(SRC).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        mods[".".join(parts[:-1] if is_pkg else parts)] = (p, is_pkg)
    return mods


def _parents(mod: str) -> list[str]:
    parts = mod.split(".")
    return [".".join(parts[:i]) for i in range(2, len(parts))]


def import_graph() -> dict[str, set[str]]:
    """module -> the dbfly modules it imports (a module's parent packages are imported too, when
    the importer lives outside them: Python runs their __init__ first)."""
    mods = _modules()
    graph = {}
    for name, (path, is_pkg) in mods.items():
        package = name.split(".") if is_pkg else name.split(".")[:-1]
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets |= {a.name for a in node.names if a.name.split(".")[0] == "dbfly"}
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package[:len(package) - node.level + 1]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                if mod.split(".")[0] != "dbfly":
                    continue
                for a in node.names:  # `from pkg import submodule` imports the submodule
                    targets.add(f"{mod}.{a.name}" if f"{mod}.{a.name}" in mods else mod)
        for t in list(targets):
            assert t in mods, f"{name} imports {t}, which is not a module of the package"
            targets |= {p for p in _parents(t) if not (name + ".").startswith(p + ".")}
        graph[name] = targets - {name}
    return graph


def layer(mod: str) -> str:
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 else ""


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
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
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_every_package_has_a_layer():
    assert {layer(m) for m in import_graph()} <= set(RANK), "a new package needs its place in LAYERS (and README)"


def test_no_import_cycles():
    graph = import_graph()
    assert _cycles(graph) == []
    packages: dict[str, set[str]] = {}
    for m, ts in graph.items():
        packages.setdefault(layer(m), set()).update(layer(t) for t in ts if layer(t) != layer(m))
    assert _cycles(packages) == []


def test_layers_point_down():
    up = sorted(f"{m} -> {t}" for m, ts in import_graph().items() for t in ts if RANK[layer(t)] > RANK[layer(m)])
    assert up == []


def test_the_graph_sees_relative_and_function_level_imports():
    g = import_graph()
    assert "dbfly.vocab" in g["dbfly.deliberation.labelling"]  # `from .. import vocab`
    assert "dbfly.decision" in g["dbfly.policy.base"]
    assert "dbfly.model.factory" in g["dbfly.policy.factory"]  # the policy builder lives above the model
    assert "dbfly.policy.vlm" in g["dbfly.policy.factory"]  # imported inside a function
