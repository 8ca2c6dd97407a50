"""The launch files and config/params.yaml name only what the package has.

The launch packages are not installed here, so the files are checked
against the package instead of run: every ``<node>`` names an executable of
setup.py, its ``name`` is the one that executable gives its node, each
``<remap from>`` is a topic one of the executable's nodes uses, each
``<param name>`` is one of its parameters, and ``<param from>`` is the
installed params.yaml.  params.yaml holds, per node, every parameter the
node declares at its declared default, and nothing else.
"""

from __future__ import annotations

import ast
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import rclpy
import yaml
from rclpy.parameter import Parameter

from invariant_recognition.nodes import (conic_detector, invariant_descriptor, model_base, point_recognizer, recognizer,
                                         shape_acquisition)
from invariant_recognition.nodes._node_base import COMMON_PARAMS
from invariant_recognition.nodes.pipeline import make_pipeline

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILES = sorted((ROOT / "launch").glob("*.launch.xml"))
PARAMS_FILE = "$(find-pkg-share invariant_recognition)/config/params.yaml"
MODULES = {"conic_detector": conic_detector, "invariant_descriptor": invariant_descriptor,
           "model_base": model_base, "recognizer": recognizer, "shape_acquisition": shape_acquisition,
           "point_recognizer": point_recognizer}


def _console_scripts() -> set[str]:
    tree = ast.parse((ROOT / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "CONSOLE_SCRIPTS" for t in node.targets):
            return {ast.literal_eval(elt).split("=")[0].strip() for elt in node.value.elts}
    raise AssertionError("setup.py has no CONSOLE_SCRIPTS list")


@pytest.fixture(scope="module")
def nodes_of(tmp_path_factory) -> dict[str, list]:
    """Each executable's nodes, made as it makes them (the model base without opening a file)."""
    context = rclpy.Context()
    rclpy.init(context=context)
    quiet = [Parameter("autostart", value=False)]
    made = {"pipeline": make_pipeline(context=context, parameter_overrides=quiet)}
    made.update({exe: [module.__dict__[cls](context=context, parameter_overrides=quiet)]
                 for exe, module, cls in (("conic_detector", conic_detector, "ConicDetectorNode"),
                                          ("invariant_descriptor", invariant_descriptor, "InvariantDescriptorNode"),
                                          ("model_base", model_base, "ModelBaseNode"),
                                          ("recognizer", recognizer, "RecognizerNode"),
                                          ("shape_acquisition", shape_acquisition, "ShapeAcquisitionNode"),
                                          ("point_recognizer", point_recognizer, "PointRecognizerNode"))})
    yield made
    for nodes in made.values():
        for node in nodes:
            node.destroy_node()
    context.try_shutdown()


def _topics(node) -> set[str]:
    names = {s.topic_name for s in node.subscriptions} | {p.topic_name for p in node.publishers}
    names |= {s.srv_name for s in node.services} | {c.srv_name for c in node.clients}
    return names


def test_there_is_a_launch_file_for_the_four_processes_and_one_for_the_pipeline() -> None:
    executables = [{n.get("exec") for n in ET.parse(path).getroot().iter("node")} for path in LAUNCH_FILES]
    assert {"model_base", "recognizer", "invariant_descriptor", "conic_detector"} in executables
    assert {"pipeline"} in executables


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=[p.name for p in LAUNCH_FILES])
def test_a_launch_file_names_only_what_the_package_has(ros_env, nodes_of, path: Path) -> None:
    root = ET.parse(path).getroot()
    assert root.tag == "launch"
    args = {a.get("name") for a in root.iter("arg")}
    scripts = _console_scripts()
    for element in root.iter("node"):
        exe = element.get("exec")
        assert element.get("pkg") == "invariant_recognition" and exe in scripts, exe
        nodes = nodes_of[exe]
        if exe == "pipeline":
            assert element.get("name") is None  # a name would rename all four nodes of the process
        else:
            assert element.get("name") == nodes[0].get_name()
        topics = set().union(*(_topics(n) for n in nodes))
        for remap in element.iter("remap"):
            assert "/" + remap.get("from") in topics, f"{exe} has no topic {remap.get('from')}"
        declared = set().union(*({p for p in n._parameters} for n in nodes))
        for param in element.iter("param"):
            if param.get("from") is not None:
                assert param.get("from") in (PARAMS_FILE, "$(var params_file)")
                continue
            assert param.get("name") in declared, f"{exe} has no parameter {param.get('name')}"
        used = re.findall(r"\$\(var (\w+)\)", ET.tostring(element, encoding="unicode"))
        assert set(used) <= args, f"{path.name} uses undeclared args {set(used) - args}"
    defaults = {a.get("name"): a.get("default") for a in root.iter("arg")}
    assert defaults.get("params_file") == PARAMS_FILE


def test_params_yaml_has_every_parameter_of_every_node_at_its_default() -> None:
    sections = yaml.safe_load((ROOT / "config" / "params.yaml").read_text())
    assert set(sections) == set(MODULES)
    for name, module in MODULES.items():
        expected = {spec.name: spec.default for spec in (*module.PARAMS, *COMMON_PARAMS)}
        got = sections[name]["ros__parameters"]
        assert got == expected, f"{name}: differs in {sorted(k for k in expected.keys() | got.keys() if got.get(k) != expected.get(k))}"
        assert all(type(got[k]) is type(v) for k, v in expected.items()), f"{name}: a value of another type"
