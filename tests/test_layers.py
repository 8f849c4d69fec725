"""The import graph of the package, lazy imports included: no cycle, and every arrow points down the
layers sim / control <- learning <- methods <- harness <- cli (ARCHITECTURE.md); the deployment runtime
sits beside learning on control alone (its exporter with the harness)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("latent_mpc", "baselines", "analysis")
#: layer of each module prefix (the longest matching prefix decides); an import may only go to a lower
#: or equal layer, and sim and control never import each other
LAYERS = {"latent_mpc": 0, "latent_mpc.config": 0, "latent_mpc.atomic": 0, "latent_mpc.faults": 0,
          "latent_mpc.sim": 1, "latent_mpc.control": 1, "latent_mpc.learning": 2, "latent_mpc.deploy": 2,
          "latent_mpc.deploy.export": 4,
          "latent_mpc.methods": 3, "baselines": 3, "latent_mpc.harness": 4,
          "latent_mpc.cli": 5, "latent_mpc.cliargs": 5, "latent_mpc.__main__": 5, "analysis": 6}


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """Project modules ``name`` imports anywhere in its file (top level, functions, methods)."""
    found = set()
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(ast.parse(path.read_text())):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolve against this module's package
                pkg = name.split(".") if is_pkg else name.split(".")[:-1]
                base = ".".join(pkg[: len(pkg) - node.level + 1] + ([base] if base else []))
            targets = [f"{base}.{a.name}" for a in node.names] + [base]
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def _layer(module: str) -> tuple[int, str]:
    key = max((k for k in LAYERS if module == k or module.startswith(k + ".")), key=len)
    return LAYERS[key], key


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    return {m: _imports(m, p, set(mods)) for m, p in mods.items()}


def test_the_import_graph_has_no_cycle():
    graph, index, low, stack, on, cycles = _graph(), {}, {}, [], set(), []

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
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
                cycles.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_every_import_points_down_the_layers():
    upward = []
    for m, deps in _graph().items():
        (lm, km) = _layer(m)
        for d in deps:
            (ld, kd) = _layer(d)
            if ld > lm or (ld == lm == 1 and kd != km):
                upward.append(f"{m} -> {d}")
    assert not upward, "imports against the layers: " + ", ".join(sorted(upward))


def test_the_graph_sees_lazy_imports(tmp_path):
    """A function-level import counts like a top-level one (the walk is not fooled by laziness)."""
    f = tmp_path / "m.py"
    f.write_text("def f():\n    from latent_mpc.harness.train import train\n    return train\n")
    assert _imports("latent_mpc.sim.m", f, {"latent_mpc.harness.train", "latent_mpc.harness"}) == {
        "latent_mpc.harness.train"}
