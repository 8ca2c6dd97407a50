"""The one-process pipeline's stages linked inside the process (``make_pipeline(direct=True)``).

Expected values: :func:`invariant_recognition.frame.process_frame` on the
same pixels (identical labels and conics, poses to 1e-9) and the renderer's
ground truth (labels exact); the topics between the stages are published
only while someone subscribes, and the recognizer reads no topic of its own.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String

from _node_rig import (INTRINSICS, Rig, assert_same_as_core, camera_info_msg, fast_diagnostics, frames, image_msg,
                       model_base_file)
from invariant_recognition.detection.detector import detect_conics
from invariant_recognition.frame import process_frame
from invariant_recognition.modelbase import ModelBase
from invariant_recognition.nodes.pipeline import make_pipeline
from msg_adapters.conics import pointcloud2_to_conics
from msg_adapters.detections import parse_detections


@pytest.fixture
def database(tmp_path: Path) -> Path:
    return model_base_file(tmp_path / "models.sqlite")


@pytest.fixture
def rig(ros_env, database: Path) -> Iterator[Rig]:
    overrides = [Parameter("database", value=str(database)), *fast_diagnostics()]
    rig = Rig(lambda ctx: make_pipeline(direct=True, context=ctx, parameter_overrides=overrides))
    rig.listen("/recognizer/detections", String)
    rig.wait_subscribed("/recognizer/detections")
    yield rig
    rig.close()


def _send(rig: Rig, shot) -> None:
    rig.publish("/image", image_msg(shot), subscribers=1)
    rig.publish("/camera_info", camera_info_msg(shot.stamp_ns), subscribers=1)


def test_detections_match_the_core_and_the_ground_truth(rig: Rig, database: Path) -> None:
    shots = frames(2)
    for k, shot in enumerate(shots):
        _send(rig, shot)
        rig.wait_messages("/recognizer/detections", k + 1, timeout=30)
    with ModelBase.open(database) as base:
        for shot, msg in zip(shots, rig.messages("/recognizer/detections")):
            answer = parse_detections(msg)
            expected = process_frame(shot.image, INTRINSICS, base).detections
            assert_same_as_core(answer, expected)
            assert sorted(d["label"] for d in answer["detections"]) == sorted(shot.labels)


def test_stages_hand_frames_on_without_publishing_to_nobody(rig: Rig) -> None:
    # Only the detector reads the inputs; nothing reads the stages' topics.
    assert rig.probe.count_subscribers("/camera_info") == 1 and rig.probe.count_subscribers("/image") == 1
    assert rig.probe.count_subscribers("/conics") == 0 and rig.probe.count_subscribers("/descriptors") == 0
    _send(rig, frames(1)[0])
    rig.wait_messages("/recognizer/detections", timeout=30)
    detector = rig.wait_counter("/conic_detector", "passed.conics")
    descriptor = rig.wait_counter("/invariant_descriptor", "passed.descriptors")
    # A report sent between the hand-off and the publication counts the one
    # but not yet the other: wait for the publication.
    recognizer = rig.wait_counter("/recognizer", "published.detections")
    assert "published.conics" not in detector and "published.descriptors" not in descriptor
    assert recognizer["published.detections"] == "1" and recognizer["received.direct"] == "1"
    assert not any(key.startswith("received.") and key != "received.direct" for key in recognizer)


def test_stage_topics_are_published_while_someone_subscribes(rig: Rig) -> None:
    rig.listen("/conics", PointCloud2)
    rig.listen("/descriptors", PointCloud2)
    rig.wait_subscribed("/conics")
    rig.wait_subscribed("/descriptors")
    shot = frames(1)[0]
    _send(rig, shot)
    (conics,) = rig.wait_messages("/conics", timeout=30)
    rig.wait_messages("/descriptors", timeout=30)
    got = pointcloud2_to_conics(conics)
    expected = detect_conics(shot.image, INTRINSICS).conics
    assert len(got) == len(expected) > 0
    for g, e in zip(got, expected):
        np.testing.assert_allclose(g.matrix, e.matrix, rtol=0, atol=1e-15)


def test_an_inactive_recognizer_drops_handed_frames(rig: Rig) -> None:
    recognizer = rig.nodes[2]
    recognizer.trigger_deactivate()
    _send(rig, frames(1)[0])
    values = rig.wait_counter("/recognizer", "ignored.inactive")
    assert "published.detections" not in values
    recognizer.trigger_activate()
    _send(rig, frames(2)[1])
    rig.wait_messages("/recognizer/detections", timeout=30)
