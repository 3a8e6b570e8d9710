"""The layering of DESIGN.md, asserted from the imports: each module imports only its own layer or lower ones, and
the pure layer touches no files, clocks, sockets, threads or processes."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

# lower number = lower layer; a module may import its own layer or lower. Keys are package (or module) prefixes.
LAYERS: dict[str, int] = {
    "follow": 0, "follow.errors": 0, "follow.frames": 0, "follow.profile": 0,
    # the pure core: numpy and the field libraries only
    "follow.perception": 1, "follow.kinematics": 1, "follow.mapping": 1, "follow.safety": 1, "follow.evaluate": 1,
    "follow.safety_kernels": 1,
    "follow.smoothing": 1, "follow.servoj": 1, "follow.latency": 1, "follow.lead_guard": 1, "follow.geometry": 1,
    "follow.profile_docs": 1,
    "follow.planning": 2,
    "follow.formats": 3, "follow.pacing": 3,
    "follow.cameras": 4, "follow.robots": 4, "follow.importers": 4,
    "follow.sessions": 5, "follow.live": 5, "follow.sweep": 5,
    "cli": 6,
}
PURE_LAYER = 1
IMPURE_MODULES = {"time", "socket", "threading", "os", "pathlib", "subprocess", "multiprocessing", "asyncio", "io",
                  "shutil", "tempfile", "signal", "select"}


def _layer(module: str) -> int | None:
    """The layer of ``module``: that of its longest prefix in :data:`LAYERS` (``follow`` itself holds only its
    version); None for a module outside the project."""
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        key = ".".join(parts[:n])
        if key in LAYERS:
            return LAYERS[key]
    return None


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path, module: str) -> list[str]:
    """Every module ``path`` imports, in each form: ``import a.b``, ``from a.b import c`` (``a.b.c`` when ``c`` is a
    module of the project, so ``from follow import rosmsg`` counts as ``follow.rosmsg``) and relative imports."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            names.append(base)
            for a in node.names:
                sub = f"{base}.{a.name}"
                if _is_project_module(sub):
                    names.append(sub)
    return names


def _is_project_module(name: str) -> bool:
    rel = Path(*name.split("."))
    return (ROOT / rel.with_suffix(".py")).is_file() or (ROOT / rel / "__init__.py").is_file()


SOURCES = sorted([*ROOT.joinpath("follow").rglob("*.py"), *ROOT.joinpath("cli").rglob("*.py")])


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_follow_the_layering(path: Path) -> None:
    module = _module_name(path)
    own = _layer(module)
    assert own is not None, f"{module} is not placed in a layer: add it to LAYERS (and to DESIGN.md's layering)"
    for imported in _imports(path, module):
        if imported.startswith("tests"):
            pytest.fail(f"{module} imports {imported}: production code never imports tests")
        other = _layer(imported)
        if other is not None:
            assert other <= own, f"{module} (layer {own}) imports {imported} (layer {other})"
        if own == PURE_LAYER:
            assert imported.split(".")[0] not in IMPURE_MODULES, f"pure module {module} imports {imported}"


def test_pure_modules_open_no_files() -> None:
    for path in SOURCES:
        if _layer(_module_name(path)) != PURE_LAYER:
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)]
        assert not [c for c in calls if c.func.id == "open"], f"{path} opens a file"  # type: ignore[attr-defined]
