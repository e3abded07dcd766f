"""DESIGN.md: imports run one way (backend -> pipeline) and pipeline/ stays pure."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ALLOWED_THIRD_PARTY = {"numpy", "scipy", "sklearn"}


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
