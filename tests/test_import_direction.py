"""Dependencies point one way, tools -> safety -> reachability -> airsim: no module of a lower package imports a
higher one, checked on the source of every .py file in the repository (lazy imports inside functions included)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("airsim", "reachability", "safety", "tools")  # each may import only those before it
SKIP = {".venv", "build", "runs", ".git", "tests"}


def _imported_packages(tree: ast.AST) -> set[str]:
    """The top-level packages a module imports (absolute imports; relative ones stay in their package)."""
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module.split(".")[0])
    return found


def violations(root: Path = ROOT) -> list[str]:
    """``path imports package`` for every import against the direction, over the packages in ``LAYERS``."""
    bad = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root)
        if rel.parts[0] in SKIP or rel.parts[0] not in LAYERS:
            continue
        rank = LAYERS.index(rel.parts[0])
        for pkg in _imported_packages(ast.parse(path.read_text(), str(rel))):
            if pkg in LAYERS and LAYERS.index(pkg) > rank:
                bad.append(f"{rel} imports {pkg}")
    return bad


def test_no_module_imports_a_package_above_its_own() -> None:
    assert violations() == []


def test_the_check_sees_an_upward_import_even_inside_a_function(tmp_path: Path) -> None:
    (tmp_path / "airsim").mkdir()
    (tmp_path / "airsim" / "ok.py").write_text("import numpy\nfrom airsim import errors\n")
    (tmp_path / "airsim" / "up.py").write_text("def f():\n    from safety.detector import model\n")
    (tmp_path / "reachability").mkdir()
    (tmp_path / "reachability" / "up.py").write_text("import tools.cli\n")
    assert violations(tmp_path) == ["airsim/up.py imports safety", "reachability/up.py imports tools"]


def _stage_modules_imported(tree: ast.AST) -> set[str]:
    """The ``tools.stages`` modules a module imports (``tools.stages`` itself is the registry)."""
    found: set[str] = set()
    for node in ast.walk(tree):
        names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
        if isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        found.update(n for n in names if n.startswith("tools.stages."))
    return found


def test_the_cli_and_the_benchmarks_read_the_stage_records_but_run_no_stage_module() -> None:
    """Workflows are library functions: the CLI and the benchmarks call them, never a stage's ``run_<stage>``."""
    allowed = {"tools.stages.base", "tools.stages.base.Bench", "tools.stages.STAGES", "tools.stages.stages"}
    bad = {}
    for folder in ("tools/cli", "tools/bench"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            used = _stage_modules_imported(ast.parse(path.read_text())) - allowed
            if used:
                bad[str(path.relative_to(ROOT))] = sorted(used)
    assert bad == {}
