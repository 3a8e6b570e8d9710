"""The layering of DESIGN.md, asserted from the imports: each module imports only its own layer or lower ones, and
the pure layer touches no files, clocks, sockets, threads or processes."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

# lower number = lower layer; a module may import its own layer or lower
LAYERS: dict[str, int] = {
    "follow.errors": 0, "follow.frames": 0, "follow.profile": 0,
    "follow.perception": 1, "follow.kinematics": 1, "follow.mapping": 1, "follow.safety": 1, "follow.evaluate": 1,
    "follow.smoothing": 1, "follow.depth_codecs": 1, "follow.servoj": 1, "follow.latency": 1, "follow.lead_guard": 1,
    "follow.planning": 2,
    "follow.cameras": 3, "follow.robots": 3, "follow.recording": 3, "follow.rosmsg": 3, "follow.trajectories": 3,
    "follow.runlog": 3, "follow.pcd": 3, "follow.importers": 3, "follow.plots": 3, "follow.reference_robot": 3,
    "follow.realtime": 3, "follow.color_images": 3, "follow.pacing": 3,
    "follow.engine": 4, "follow.record": 4, "follow.demo": 4, "follow.live": 4, "follow.live_loop": 4, "follow.live_capture": 4,
    "follow.control_loop": 4,
    "follow.inspect_tools": 4, "follow.sweep": 4,
    "cli": 5,
}
PURE_LAYER = 1
IMPURE_MODULES = {"time", "socket", "threading", "os", "pathlib", "subprocess", "multiprocessing", "asyncio", "io",
                  "shutil", "tempfile", "signal", "select"}


def _layer(module: str) -> int | None:
    if module == "follow":
        return 0  # the package itself holds only its version
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        if n == 1 and parts[0] == "follow":
            break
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


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
    return names


SOURCES = sorted([*ROOT.joinpath("follow").rglob("*.py"), *ROOT.joinpath("cli").rglob("*.py")])


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_follow_the_layering(path: Path) -> None:
    module = _module_name(path)
    own = _layer(module)
    assert own is not None, f"{module} is not placed in a layer: add it to LAYERS (and to DESIGN.md's layering)"
    for imported in _imports(path):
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
