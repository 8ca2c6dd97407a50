"""The import direction of docs/architecture.md's layers holds in every source file.

1. Core (``invariant_recognition/`` except ``nodes/``, ``cli/``, ``launcher`` and ``__main__``): numpy,
   OpenCV, yaml and the standard library; never rclpy, message packages,
   bag libraries or ``msg_adapters``.
2. Adapters (``msg_adapters/``): may import the core, never the nodes or CLI.
3. Nodes and CLI: anything.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Top-level modules the core must never import.
FORBIDDEN_IN_CORE = {"rclpy", "rosidl_runtime_py", "rosbag2_py", "mcap", "mcap_ros2", "msg_adapters", "cv_bridge", "ament_index_python"}
MESSAGE_PACKAGE_SUFFIXES = ("_msgs", "_interfaces")


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
        elif isinstance(node, ast.ImportFrom) and node.level > 0:
            # Resolve relative imports against the file's package.
            package = path.relative_to(ROOT).with_suffix("").parts[:-1]
            base = package[: len(package) - node.level + 1]
            names.add(".".join(base + ((node.module,) if node.module else ())))
    return names


def _core_files() -> list[Path]:
    pkg = ROOT / "invariant_recognition"
    glue = ("nodes", "cli", "launcher.py", "__main__.py")
    return sorted(p for p in pkg.rglob("*.py") if p.relative_to(pkg).parts[0] not in glue)


def _top(name: str) -> str:
    return name.split(".")[0]


@pytest.mark.parametrize("path", _core_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_core_imports_no_ros(path: Path) -> None:
    bad = sorted(
        n for n in _imports(path)
        if _top(n) in FORBIDDEN_IN_CORE or _top(n).endswith(MESSAGE_PACKAGE_SUFFIXES)
        or n.startswith(("invariant_recognition.nodes", "invariant_recognition.cli"))
    )
    assert not bad, f"{path.relative_to(ROOT)} (core) imports {bad}"


@pytest.mark.parametrize("path", sorted((ROOT / "msg_adapters").rglob("*.py")), ids=lambda p: str(p.relative_to(ROOT)))
def test_adapters_do_not_import_nodes_or_cli(path: Path) -> None:
    bad = sorted(n for n in _imports(path) if n.startswith(("invariant_recognition.nodes", "invariant_recognition.cli")))
    assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_the_scan_sees_a_violation(tmp_path: Path) -> None:
    # Guard against a scanner that silently finds nothing.
    probe = ROOT / "invariant_recognition" / "conic.py"
    assert "numpy" in _imports(probe)
    assert "invariant_recognition.errors" in _imports(probe)
