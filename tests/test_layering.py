"""DESIGN.md: imports run one way (backend -> pipeline) and pipeline/ stays pure."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# threadpoolctl is scikit-learn's own dependency (its public thread limiter).
ALLOWED_THIRD_PARTY = {"numpy", "scipy", "sklearn", "threadpoolctl"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def test_pipeline_imports_only_stdlib_numpy_scipy_sklearn() -> None:
    stdlib = set(sys.stdlib_module_names) | {"__future__"}
    offenders = {}
    for path in sorted((ROOT / "pipeline").rglob("*.py")):
        bad = _imports(path) - stdlib - ALLOWED_THIRD_PARTY - {"pipeline"}
        if bad:
            offenders[str(path.relative_to(ROOT))] = sorted(bad)
    assert offenders == {}


def test_pipeline_does_no_io_or_threads() -> None:
    forbidden = {"threading", "socket", "asyncio", "subprocess", "time", "os", "pathlib"}
    offenders = {}
    for path in sorted((ROOT / "pipeline").rglob("*.py")):
        bad = _imports(path) & forbidden
        if bad:
            offenders[str(path.relative_to(ROOT))] = sorted(bad)
    assert offenders == {}


def test_backend_is_never_imported_by_pipeline() -> None:
    for path in (ROOT / "pipeline").rglob("*.py"):
        assert "backend" not in _imports(path), path


def test_the_layer_contracts_of_pyproject_hold() -> None:
    """import-linter's contracts (pyproject.toml): commands -> api -> live -> ... -> pipeline."""
    import subprocess

    lint = Path(sys.executable).with_name("lint-imports")
    done = subprocess.run([str(lint), "--no-cache"], cwd=ROOT, capture_output=True, text=True,
                          check=False)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    assert "0 broken" in done.stdout


def test_no_import_cycles_between_modules() -> None:
    """Not even through imports inside functions (grimp sees those too)."""
    import grimp

    graph = grimp.build_graph("backend", "pipeline")
    ours = ("backend", "pipeline")
    edges = {m: {i for i in graph.find_modules_directly_imported_by(m)
                 if i.split(".")[0] in ours} for m in graph.modules}
    cycles = [c for c in _strongly_connected(edges) if len(c) > 1]
    assert cycles == []


def _strongly_connected(edges: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components (iterative: the graph is a few hundred nodes)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for root in sorted(edges):
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, children = work[-1]
            w = next(children, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(edges.get(w, ())))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                component = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    component.append(w)
                    if w == v:
                        break
                found.append(component)
    return found


def test_the_cycle_finder_finds_a_cycle() -> None:
    edges = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert sorted(sorted(c) for c in _strongly_connected(edges) if len(c) > 1) == [
        ["a", "b", "c"]]
