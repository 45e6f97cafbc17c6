"""Imports go one way, down the layers (docs/architecture.md), and no module imports itself round a cycle.

Every import of the package's own modules (module level and inside functions, read with ``ast``) is
checked against the layer table below: a module may import its own layer and anything lower, never a
higher one; and the module graph has no cycle."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "motionbridge"

# lowest first; a name is a top-level module or package of motionbridge
LAYERS = [
    {"__init__", "kernel_cache", "errors", "config", "conventions", "output", "pacing", "realtime"},
    {"platform", "flightmodel"},  # pure math of the platform; the flight model (JSBSim)
    {"cueing", "io"},  # motion cueing (on the platform's workspace); CAN, the valve node, recording
    {"monitors", "supervisor", "snapshot"},
    {"latency", "host", "host_link"},  # the transport-delay probe; the host process and the linked source
    {"runtime"},
    {"faults", "experiments", "dashboard"},
    {"live"},  # the live system: the motion computer, the host and the dashboard processes
    {"bench"},  # measures the stages and the experiments' closed loop
    {"commands"},
    {"cli"},
    {"__main__"},
]
RANK = {name: i for i, names in enumerate(LAYERS) for name in names}


def _modules():
    out = {}
    for p in sorted(ROOT.rglob("*.py")):
        parts = p.relative_to(ROOT.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = p
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def _imports(path: Path, package: str):
    """(line, module) of every import of the package's modules, except those only for type checkers
    (``if TYPE_CHECKING:``), which do not run."""
    tree = ast.parse(path.read_text())
    typing_only = {id(n) for block in ast.walk(tree)
                   if isinstance(block, ast.If) and ast.unparse(block.test).endswith("TYPE_CHECKING")
                   for stmt in block.body for n in ast.walk(stmt)}
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.startswith("motionbridge"):
                for a in node.names:
                    yield node.lineno, _resolve(f"{mod}.{a.name}") or _resolve(mod)
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("motionbridge"):
                    yield node.lineno, _resolve(a.name)


def _top(name: str) -> str:
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


EDGES = {m: {(line, t) for line, t in _imports(p, m if p.name == "__init__.py" else m.rpartition(".")[0])
             if t is not None and t != m}
         for m, p in MODULES.items()}


def test_every_module_is_in_a_layer():
    assert len(MODULES) > 50
    missing = sorted({_top(m) for m in MODULES} - set(RANK))
    assert not missing, f"not in the layer table of tests/test_layers.py: {missing}"


def test_imports_go_down_the_layers():
    bad = []
    for m, edges in EDGES.items():
        for line, t in sorted(edges):
            a, b = _top(m), _top(t)
            if a != b and RANK[b] > RANK[a]:
                bad.append(f"{MODULES[m].relative_to(ROOT.parent)}:{line} imports {t} (layer {RANK[b]} above {RANK[a]})")
    assert not bad, "\n".join(bad)


def test_no_import_cycle():
    graph = {m: {t for _, t in e} for m, e in EDGES.items()}
    state, cycles = {}, []

    def visit(m, path):
        state[m] = 1
        for t in sorted(graph.get(m, ())):
            if state.get(t) == 1:
                cycles.append(" -> ".join(path[path.index(t):] + [t]) if t in path else f"{m} -> {t}")
            elif t not in state:
                visit(t, path + [t])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not cycles, "\n".join(cycles)
