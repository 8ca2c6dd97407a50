"""README.md stays true: every node parameter, executable and CLI command is documented."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

from invariant_recognition.cli import build_parser
from invariant_recognition.nodes.params import ParamSpec

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
NODES = ("conic_detector", "invariant_descriptor", "model_base", "recognizer", "shape_acquisition", "point_recognizer",
         "_node_base")


def _specs(module: str) -> list[ParamSpec]:
    mod = importlib.import_module(f"invariant_recognition.nodes.{module}")
    return [s for v in vars(mod).values() if isinstance(v, (list, tuple)) for s in v if isinstance(s, ParamSpec)]


@pytest.mark.parametrize("module", NODES)
def test_every_parameter_is_in_the_readme(module: str) -> None:
    specs = _specs(module)
    assert specs, f"found no ParamSpec list in nodes/{module}.py"
    missing = [s.name for s in specs if f"| `{s.name}` |" not in README]
    assert not missing, f"README lacks parameters of {module}: {missing}"


def test_every_executable_is_in_the_readme() -> None:
    names = re.findall(r'"([a-z_-]+) = invariant_recognition', (ROOT / "setup.py").read_text())
    assert "conic_detector" in names
    missing = [n for n in names if n not in README]
    assert not missing, f"README lacks executables {missing}"


def test_every_cli_command_is_in_the_readme() -> None:
    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices  # noqa: SLF001 - argparse has no public accessor
    missing = []
    for name, sub in commands.items():
        nested = [a for a in sub._actions if a.__class__.__name__ == "_SubParsersAction"]  # noqa: SLF001
        leaves = [f"{name} {leaf}" for leaf in nested[0].choices] if nested else [name]
        # In a table row such as `models remove|list|show ...` or `bag play BAG ...`.
        missing += [leaf for leaf in leaves if not re.search("`" + r"[^`]*".join(map(re.escape, leaf.split())) + r"[ `|\\]", README)]
    assert not missing, f"README lacks CLI commands {missing}"
