"""The README's demo: a bundled bag through the real node processes, printed frame by frame."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from invariant_recognition.cli import main

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_demo_recognises_the_orbit_bag_through_the_nodes(ros_env, tmp_path: Path) -> None:
    models = tmp_path / "models"
    models.mkdir()
    (models / "pair_03.yaml").write_text((ROOT / "bags" / "models" / "pair_03.yaml").read_text())
    out = subprocess.run(
        [sys.executable, "-m", "invariant_recognition", "demo", "--bag", "labels_orbit", "--models", str(models), "--timeout", "120"],
        env=dict(ros_env, OPENBLAS_NUM_THREADS="1"), capture_output=True, text=True, timeout=290, cwd=ROOT,
    )
    # At the demo's default rate (0.5): at full speed (30 Hz) the nodes fall behind and a
    # frame can be lost, which is what the node benchmark measures.
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    frames = json.loads((ROOT / "bags" / "labels_orbit.ground_truth.json").read_text())["frames"]
    printed = re.findall(r"^frame +\d+/(\d+) ", out.stdout, re.M)
    assert len(printed) == len(frames) and printed[0] == str(len(frames))
    assert out.stdout.count("pair_03          score") == len(frames)  # the orbited label, every frame
    assert "stopped model_base, conic_detector, invariant_descriptor, recognizer cleanly" in out.stdout
    found = re.search(r"recognised (\d+) of (\d+) visible labels, (\d+) wrong labels?", out.stdout)
    assert found and found.group(1) == found.group(2) and found.group(3) == "0"


def test_demo_rejects_an_unknown_bag(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--bag", "no_such_bag"]) == 2
    assert "no bundled bag 'no_such_bag'" in capsys.readouterr().err


def test_demo_rejects_an_empty_model_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--models", str(tmp_path)]) == 2
    assert "no model files" in capsys.readouterr().err


def test_a_frame_with_an_object_prints_it_apart_from_the_labels(capsys: pytest.CaptureFixture[str]) -> None:
    from invariant_recognition.cli.demo import _print_frame, _print_summary

    pose = {"position": [0.0, 0.01, 0.4], "orientation": [0, 0, 0, 1], "slant_deg": 20.0, "tilt_deg": 90.0,
            "distance": 0.4}
    frame = {"stamp": {"sec": 1, "nanosec": 0}, "detections": [
        {"label": "wedge_60_left", "score": 0.9, "pose": pose},
        {"label": "wedge_60_right", "score": 0.8, "pose": pose},
        {"kind": "object", "label": "wedge_60", "score": 0.85, "faces": [0, 1], "conics": [], "pose": pose,
         "invariants": {"angle_deg": {"value": 59.93, "sigma": 0.03, "focal_rate": 0.0}}}]}
    truth = {1_000_000_000: [{"label": name, "object": "wedge_60", "pose": {"slant_deg": 20.0, "t": [0.0, 0.0, 0.4]}}
                             for name in ("wedge_60_left", "wedge_60_right")]}
    _print_frame(1, 1, frame, truth)
    _print_summary([frame], truth)
    out = capsys.readouterr().out
    assert re.search(r"wedge_60 +score 0\.85  object of detections \[0, 1\]  planes at 59\.9 deg", out)
    assert "recognised 2 of 2 visible labels, 0 wrong labels" in out  # the object is no wrong label
    assert "recognised 1 of 1 3-D objects in view (two faces visible), 0 wrong" in out
    # An object reported where the truth has none of its faces is a wrong one.
    _print_summary([frame], {1_000_000_000: [{"label": "wedge_60_left", "pose": {"slant_deg": 20.0, "t": [0, 0, 0.4]}}]})
    assert "recognised 0 of 0 3-D objects in view (two faces visible), 1 wrong" in capsys.readouterr().out
