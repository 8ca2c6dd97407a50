"""``invariant-recognition render``: the bag, its ground truth and the model files agree.

Renders are clean (no noise, no blur) so that the edges in the bag's images
can be measured against the ground-truth conics to 0.3 px, as in
``test/core/test_render_geometry.py``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from invariant_recognition.cli import main
from invariant_recognition.conic import sample_ellipse
from invariant_recognition.invariants.projective import conic_pair_invariants
from invariant_recognition.model_file import load_model_file
from invariant_recognition.objects.model_file import load_object_file
from invariant_recognition.render.ground_truth import frames_from_document
from msg_adapters.bag import BagReader
from msg_adapters.camera_info import camera_info_to_intrinsics
from msg_adapters.image import image_to_array
from msg_adapters.stamps import header_ns

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "core"))
from _render_edges import conic_normals, edge_offsets  # noqa: E402

NS = 1_000_000_000


def _read(bag: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    for message in BagReader(bag).messages():
        out.setdefault(message.topic, []).append((message.log_time_ns, message.deserialize()))
    return out


def test_still_bag_frames_match_their_ground_truth(tmp_path: Path, ros_env, capsys) -> None:
    code = main(["render", "still", "--labels", "pair_03,ring_01,wedge_60", "--frames", "3", "--seed", "7",
                 "--out", str(tmp_path), "--name", "scene", "--distortion", "plumb_bob:-0.1,0.02,0,0,0"])
    assert code == 0
    assert "3 frames" in capsys.readouterr().out
    doc = json.loads((tmp_path / "scene.ground_truth.json").read_text())
    frames = frames_from_document(doc)
    messages = _read(tmp_path / "scene.mcap")
    images, infos = messages["/camera/image_raw"], messages["/camera/camera_info"]
    assert len(images) == len(infos) == len(frames) == 3
    stamps = [t for t, _ in images]
    assert stamps == [t for t, _ in infos] == [f.stamp_ns for f in frames]
    np.testing.assert_allclose(np.diff(stamps), NS / 30, atol=1)
    for (stamp, image), (_, info), truth in zip(images, infos, frames):
        assert image.header.frame_id == info.header.frame_id == doc["frame_id"] == "camera_optical_frame"
        assert header_ns(image.header) == stamp
        intr = camera_info_to_intrinsics(info)
        np.testing.assert_allclose(intr.K, truth.intrinsics.K)
        np.testing.assert_allclose(intr.D, truth.intrinsics.D)
        pixels = image_to_array(image)
        assert pixels.shape == (480, 640) and pixels.dtype == np.uint8
        for card in truth.cards:
            for conic in card.conics:
                if conic.visible_fraction < 1.0:
                    continue
                pts = sample_ellipse(conic.ellipse, 60)
                normals = conic_normals(conic.image_conic, pts)
                ahead, behind = intr.distort_points(pts + 0.25 * normals), intr.distort_points(pts - 0.25 * normals)
                seen = (ahead - behind) / np.linalg.norm(ahead - behind, axis=1, keepdims=True)
                offsets = edge_offsets(pixels, intr.distort_points(pts), seen)
                assert np.max(np.abs(offsets)) < 0.3, (truth.index, card.label, conic.index)


def test_model_files_are_written_for_every_card_of_the_entries(tmp_path: Path, ros_env) -> None:
    assert main(["render", "still", "--labels", "pair_05,circles_90", "--per-frame", "2", "--frames", "1",
                 "--out", str(tmp_path), "--size", "320x240", "--focal", "260", "--distance", "0.5,0.8"]) == 0
    truth = frames_from_document(json.loads((tmp_path / "still.ground_truth.json").read_text()))[0]
    files = sorted(p.stem for p in (tmp_path / "models").glob("*.yaml"))
    # One per card, and the 3-D object's own model (kind: object) under its name.
    assert files == sorted([*(c.label for c in truth.cards), "circles_90"])
    assert sorted(c.label for c in truth.cards) == ["circles_90_a", "circles_90_b", "pair_05"]
    obj = load_object_file(tmp_path / "models" / "circles_90.yaml")
    assert [f.label for f in obj.faces] == ["circles_90_a", "circles_90_b"]
    assert obj.pair_invariants()[0, 1].values["angle_deg"] == pytest.approx(truth.objects[0].invariants["angle_deg"])
    # Entries the frames happen not to show get their models too.
    assert main(["render", "still", "--labels", "ring_01,ring_02", "--per-frame", "1", "--frames", "1",
                 "--out", str(tmp_path / "one"), "--size", "320x240", "--focal", "260"]) == 0
    assert sorted(p.stem for p in (tmp_path / "one" / "models").glob("*.yaml")) == ["ring_01", "ring_02"]
    assert truth.objects[0].name == "circles_90"
    for card in truth.cards:
        spec = load_model_file(tmp_path / "models" / f"{card.label}.yaml")
        model = conic_pair_invariants(spec.conics[0], spec.conics[1])
        seen = conic_pair_invariants(card.conics[0].image_conic, card.conics[1].image_conic)
        np.testing.assert_allclose(seen, model, rtol=1e-6)


def test_trajectory_bag_is_smooth_and_at_30_hz(tmp_path: Path, ros_env) -> None:
    assert main(["render", "trajectory", "--label", "ring_02", "--path", "orbit", "--frames", "4", "--size", "320x240",
                 "--focal", "260", "--encoding", "bgr8", "--noise", "1", "--out", str(tmp_path), "--name", "orbit"]) == 0
    frames = frames_from_document(json.loads((tmp_path / "orbit.ground_truth.json").read_text()))
    messages = _read(tmp_path / "orbit.mcap")
    assert [image_to_array(m).shape for _, m in messages["/camera/image_raw"]] == [(240, 320, 3)] * 4
    assert [m.encoding for _, m in messages["/camera/image_raw"]] == ["bgr8"] * 4
    slants = [f.cards[0].pose.slant_deg for f in frames]
    np.testing.assert_allclose(slants, 35.0, atol=1e-9)
    assert np.all(np.diff([f.stamp_ns for f in frames]) == [33333333, 33333334, 33333333])


def test_same_seed_writes_the_same_bag_content(tmp_path: Path, ros_env) -> None:
    args = ["render", "still", "--labels", "gasket_oval", "--frames", "1", "--size", "160x120", "--focal", "130",
            "--distance", "0.9,1.0", "--noise", "2"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    a, b = _read(tmp_path / "a" / "still.mcap"), _read(tmp_path / "b" / "still.mcap")
    assert bytes(a["/camera/image_raw"][0][1].data) == bytes(b["/camera/image_raw"][0][1].data)
    assert (tmp_path / "a" / "still.ground_truth.json").read_text() == (tmp_path / "b" / "still.ground_truth.json").read_text()


def test_a_view_that_cannot_fit_is_a_one_line_error(tmp_path: Path, capsys) -> None:
    code = main(["render", "still", "--labels", "pair_01", "--frames", "1", "--distance", "0.05,0.06",
                 "--out", str(tmp_path)])
    assert code == 2
    assert "no view of 'pair_01' fits" in capsys.readouterr().err


def test_unknown_label_is_rejected_by_the_parser(tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["render", "still", "--labels", "pair_01,nope", "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert "unknown catalogue entries ['nope']" in capsys.readouterr().err


def test_bad_distortion_is_rejected_by_the_parser(tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit):
        main(["render", "still", "--labels", "pair_01", "--distortion", "plumb_bob:0.1,0.2", "--out", str(tmp_path)])
    assert "plumb_bob takes 5 coefficients, got 2" in capsys.readouterr().err


def test_zero_frames_is_rejected(tmp_path: Path, capsys) -> None:
    assert main(["render", "trajectory", "--label", "ring_01", "--frames", "0", "--out", str(tmp_path)]) == 2
    assert "--frames must be at least 1" in capsys.readouterr().err


def test_all_labels_expands_to_the_catalogue_labels() -> None:
    from invariant_recognition.cli import build_parser
    from invariant_recognition.render import LABEL_NAMES

    args = build_parser().parse_args(["render", "still", "--labels", "all-labels", "--out", "x"])
    assert args.labels == list(LABEL_NAMES)


@pytest.mark.parametrize(("option", "value", "message"), [
    ("--size", "640by480", "size must be WIDTHxHEIGHT"),
    ("--size", "0x480", "size must be WIDTHxHEIGHT"),
    ("--per-frame", "one-two", "expected MIN-MAX"),
    ("--per-frame", "3-1", "need 1 <= MIN <= MAX"),
    ("--distortion", "fisheye:0.1", "unknown distortion model 'fisheye'"),
    ("--distortion", "plumb_bob:a,b,c,d,e", "distortion coefficients must be numbers"),
    ("--distance", "0.5", "expected MIN,MAX"),
    ("--labels", ",", "give at least one catalogue entry"),
])
def test_bad_option_values_are_rejected_by_the_parser(option, value, message, tmp_path: Path, capsys) -> None:
    argv = ["render", "still", "--labels", "pair_01", "--out", str(tmp_path), option, value]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
