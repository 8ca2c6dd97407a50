"""The benchmarks run with the shipped defaults: those of the CLI, the nodes and the model-base service."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import sys
from pathlib import Path

import pytest

from invariant_recognition.cli import build_parser
from invariant_recognition.frame import FrameParams
from invariant_recognition.modelbase import DEFAULT_RELATIVE_TOLERANCE
from invariant_recognition.modelbase.acquisition import DEFAULT_MIN_RELATIVE_TOLERANCE, AcquisitionParams

ROOT = Path(__file__).resolve().parents[2]


def _bench(name: str):
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", ROOT / "bench" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is built
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def recognition_bench():
    return _bench("bench_recognition")


@pytest.fixture(scope="module")
def clutter_bench():
    return _bench("bench_clutter")


def _cli_tolerances() -> dict[str, float]:
    parser = build_parser()
    return {
        "models add": parser.parse_args(["models", "add", "--db", "m.sqlite", "a.yaml"]).tolerance,
        "process --models": parser.parse_args(["process", "in.mcap", "--out", "o.mcap", "--models", "m"]).tolerance,
    }


def test_benches_store_models_at_the_cli_default_tolerance(recognition_bench, clutter_bench) -> None:
    settings = recognition_bench.bench_settings(recognition_bench.parse_args([]))
    assert settings.overrides == ()
    for command, tolerance in _cli_tolerances().items():
        assert settings.tolerance == tolerance == clutter_bench.TOLERANCE, command
    assert DEFAULT_MIN_RELATIVE_TOLERANCE == DEFAULT_RELATIVE_TOLERANCE == AcquisitionParams().min_relative_tolerance
    acquire = build_parser().parse_args(["models", "add", "--db", "m.sqlite", "--label", "x", "--image", "v.png"])
    assert acquire.min_tolerance == settings.tolerance


def test_model_base_service_adds_at_the_same_default() -> None:
    from msg_adapters.model_service import add_request, parse_add_request

    model = {"label": "tape", "units": "mm", "conics": [
        {"ellipse": {"cx": -20.0, "cy": 0.0, "a": 12.0, "b": 7.0, "theta_deg": 10.0}},
        {"ellipse": {"cx": 25.0, "cy": 3.0, "a": 9.0, "b": 8.0, "theta_deg": -30.0}}]}
    request = parse_add_request(add_request([model]))
    assert json.loads(add_request([model]))["tolerance"] is None
    assert request.models[0].provenance.tolerance == f"relative:{DEFAULT_RELATIVE_TOLERANCE:g}"


def test_benches_process_frames_with_what_process_and_the_nodes_run(recognition_bench, clutter_bench) -> None:
    from invariant_recognition.nodes import conic_detector, invariant_descriptor, recognizer

    frame = recognition_bench.bench_settings(recognition_bench.parse_args([])).frame
    assert frame == FrameParams() == clutter_bench.PARAMS  # `process` calls process_frame with FrameParams()
    checked = 0
    for specs, params in ((conic_detector.PARAMS, frame.detector), (recognizer.PARAMS, frame.recognition),
                          (invariant_descriptor.PARAMS, frame)):
        fields = {f.name for f in dataclasses.fields(params)}
        for spec in specs:
            if spec.name in fields:
                assert getattr(params, spec.name) == spec.default, spec.name
                checked += 1
    assert checked >= 15
    assert frame.detector.optics_blur_sigma == 0.0  # a camera of unknown blur, as the node parameter says


def test_overrides_are_off_by_default_and_named_when_used(recognition_bench) -> None:
    args = recognition_bench.parse_args(["--camera-blur", "1", "--tolerance", "0.05", "--set", "min_score=0.6"])
    settings = recognition_bench.bench_settings(args)
    assert settings.frame.detector.optics_blur_sigma == 1.0 and settings.tolerance == 0.05
    assert settings.frame.recognition.min_score == 0.6
    assert settings.overrides == ("camera blur 1 px", "min_score=0.6", "tolerance 0.05")


def test_process_frame_and_the_node_ask_the_model_base_for_the_same_hits(clutter_bench) -> None:
    from invariant_recognition.nodes import recognizer

    node_default = next(spec.default for spec in recognizer.PARAMS if spec.name == "max_hits")
    assert node_default == clutter_bench.PARAMS.recognition.max_hits == FrameParams().recognition.max_hits
    assert "max_hits" in recognizer._RECOGNITION_FIELDS  # the node's lookups take it from its RecognitionParams


def test_the_recognition_bench_takes_another_camera_or_lens_and_refuses_a_malformed_one(recognition_bench) -> None:
    assert recognition_bench.parse_args([]).camera is None  # the scene classes' own camera by default
    wide = recognition_bench.parse_args(["--camera", "640x480:380"]).camera
    assert (wide.width, wide.height) == (640, 480)
    assert wide.K.tolist() == [[380.0, 0.0, 319.5], [0.0, 380.0, 239.5], [0.0, 0.0, 1.0]]
    lens = recognition_bench.parse_args(["--camera", "640x480:380:-0.3,0.1,0,0"]).camera
    assert lens.distortion_model == "plumb_bob" and lens.D.tolist() == [-0.3, 0.1, 0.0, 0.0, 0.0]
    assert lens.K.tolist() == wide.K.tolist() and not wide.has_distortion
    for bad in ("640x480", "640:380", "8x8:100", "640x480:-5", "640x480:nan", "640x480:380:-0.3,0.1",
                "640x480:380:-0.3,0.1,0,0:1", "640x480:380:a,b,c,d", "640x480:380:nan,0,0,0"):
        with pytest.raises(SystemExit):
            recognition_bench.parse_args(["--camera", bad])
