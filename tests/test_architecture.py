"""The package arrows of docs/architecture.md, checked on the source: the base layer imports
nothing above it, a stage package (frontend/, backend/, semantics/) imports only itself and the
base layer, the pipeline never imports its consumers, SE(3) helpers live in slam/se3.py only,
and no function of the package code is longer than 120 lines."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("slam", "frontend", "backend", "semantics")
BASE = {"slam.types", "slam.config", "slam.errors", "slam.trajectory", "slam.jsonio", "slam.se3", "slam.atomic_files", "slam.progress"}
STAGES = ("frontend", "backend", "semantics")
SE3_NAMES = {"skew", "invert", "se3_exp", "se3_log", "exp", "log", "rotation_angle_rad", "rotation_angle_deg", "umeyama_alignment", "transform_points"}


def _modules() -> dict[str, ast.Module]:
    out = {}
    for top in PACKAGES:
        for path in (ROOT / top).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
            out[name] = ast.parse(path.read_text(), filename=str(path))
    return out


def _imports(tree: ast.Module) -> set[str]:
    """Project modules a module imports, at any depth (function-level imports included)."""
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [f"{node.module}.{a.name}" for a in node.names] if node.module in PACKAGES else [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        found.update(n for n in names if n.split(".")[0] in PACKAGES)
    return found


def test_imports_point_down_only():
    problems = []
    for name, tree in _modules().items():
        targets = _imports(tree)
        top = name.split(".")[0]
        if name in BASE:
            problems += [f"{name} (base) imports {t}" for t in targets if t not in BASE]
        elif top in STAGES:
            problems += [f"{name} (stage) imports {t}" for t in targets if t.split(".")[0] != top and t not in BASE]
        elif name.startswith("slam.pipeline"):
            problems += [f"{name} imports its consumer {t}" for t in targets if t.startswith(("slam.localize", "slam.batch", "slam.cli"))]
    assert problems == [], problems


def test_se3_helpers_have_one_module():
    defined = [
        f"{name}.{node.name}"
        for name, tree in _modules().items() if name != "slam.se3"
        for node in ast.walk(tree)
        if isinstance(node, ast.FunctionDef) and node.name.lstrip("_") in SE3_NAMES
    ]
    assert defined == [], defined


def test_no_function_over_120_lines():
    long = [
        f"{name}.{node.name}: {node.end_lineno - node.lineno + 1} lines"
        for name, tree in _modules().items()
        for node in ast.walk(tree)
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno + 1 > 120
    ]
    assert long == [], long
