"""``invariant-recognition process``: a rendered bag in, the input plus five result topics out.

The input bag comes from ``invariant-recognition render still`` (three
frames of catalogue labels over clutter, blur 1 px, noise 2 grey levels,
with ground truth JSON and one model file per label); the model base is
built from those files with ``--models`` at 5 % relative tolerance (see
``test/core/test_recognition_recognizer.py`` for why).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from invariant_recognition.cli import main
from invariant_recognition.frame import describe, process_frame
from invariant_recognition.modelbase import ModelBase, model_from_spec
from invariant_recognition.model_file import load_any_model_file, load_model_file
from invariant_recognition.objects.model_file import ObjectSpec, dump_object_file
from invariant_recognition.render.catalogue import object_spec
from invariant_recognition.render.ground_truth import frames_from_document
from msg_adapters.bag import BagReader, BagWriter
from msg_adapters.conics import pointcloud2_to_conics
from msg_adapters.descriptors import pointcloud2_to_descriptors
from msg_adapters.detections import parse_detections
from msg_adapters.image import message_to_gray
from msg_adapters.stamps import header_ns

NS = 1_000_000_000
OUTPUTS = ("/conics", "/descriptors", "/detections", "/poses", "/markers")
POSITION_TOL = 0.03  # of the distance, m/m


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("render")
    code = main(["render", "still", "--labels", "pair_01,pair_05,pair_09", "--frames", "3", "--seed", "2",
                 "--out", str(out), "--name", "scene", "--noise", "2", "--blur", "1"])
    assert code == 0
    return out


def _read(bag: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    for message in BagReader(bag).messages():
        out.setdefault(message.topic, []).append((message.log_time_ns, message.deserialize()))
    return out


def test_process_writes_inputs_and_results(rendered: Path, tmp_path: Path, ros_env, capsys) -> None:
    out = tmp_path / "out.mcap"
    code = main(["process", "--models", str(rendered / "models"), str(rendered / "scene.mcap"),
                 "--out", str(out), "--tolerance", "0.05"])
    assert code == 0
    err = capsys.readouterr().err
    assert "processed 3/3 images" in err  # plain progress lines: stderr is not a terminal here
    assert "processed 3 images (3 with calibration, 0 skipped)" in err

    truth = frames_from_document(json.loads((rendered / "scene.ground_truth.json").read_text()))
    messages = _read(out)
    assert set(messages) == {"/camera/image_raw", "/camera/camera_info", *OUTPUTS}
    images = messages["/camera/image_raw"]
    assert len(images) == 3 and len(messages["/camera/camera_info"]) == 3
    for topic in OUTPUTS:
        assert [t for t, _ in messages[topic]] == [t for t, _ in images]
        if topic == "/detections":  # a String: the header is inside the JSON
            continue
        for (_, msg), (_, image) in zip(messages[topic], images):
            header = msg.markers[0].header if topic == "/markers" else msg.header
            assert header_ns(header) == header_ns(image.header)
            assert header.frame_id == image.header.frame_id
    for (_, msg), (_, image) in zip(messages["/detections"], images):
        doc = parse_detections(msg)
        assert doc["stamp"] == {"sec": image.header.stamp.sec, "nanosec": image.header.stamp.nanosec}
        assert doc["frame_id"] == image.header.frame_id

    for k, frame in enumerate(truth):
        doc = parse_detections(messages["/detections"][k][1])
        assert sorted(d["label"] for d in doc["detections"]) == sorted(c.label for c in frame.cards)
        conics = pointcloud2_to_conics(messages["/conics"][k][1])
        descriptors = pointcloud2_to_descriptors(messages["/descriptors"][k][1])
        # The exact conics' pairs that lie within the descriptor's pair reach: what describe gives.
        assert [d.features for d in descriptors] == [d.features for d in describe(conics)]
        assert all(conics[i].kind == "exact" and conics[j].kind == "exact" for i, j in (d.features for d in descriptors))
        poses = messages["/poses"][k][1].poses
        assert len(poses) == len(doc["detections"])
        for det, pose in zip(doc["detections"], poses):
            card = frame.card(det["label"])
            assert all(0 <= i < len(conics) for i in det["conics"])
            position = np.array(det["pose"]["position"])
            np.testing.assert_allclose([pose.position.x, pose.position.y, pose.position.z], position)
            assert np.linalg.norm(position - card.pose.t) < POSITION_TOL * np.linalg.norm(card.pose.t)
        # DELETEALL, then per posed detection one strip per model conic and a label.
        markers = messages["/markers"][k][1].markers
        assert len(markers) == 1 + sum(len(frame.card(d["label"]).conics) + 1 for d in doc["detections"])


def test_process_with_a_model_base_file(rendered: Path, tmp_path: Path, ros_env) -> None:
    db = tmp_path / "models.sqlite"
    with ModelBase.open(db, writable=True) as base:
        base.add_many([model_from_spec(load_model_file(p), tolerance=0.05)
                       for p in sorted((rendered / "models").glob("*.yaml"))])
    out = tmp_path / "out.mcap"
    assert main(["process", "--db", str(db), str(rendered / "scene.mcap"), "--out", str(out)]) == 0
    first = parse_detections(_read(out)["/detections"][0][1])
    assert first["detections"]


def test_without_camera_info_poses_are_null(rendered: Path, tmp_path: Path, ros_env) -> None:
    images_only = tmp_path / "images.mcap"
    with BagWriter(images_only) as writer:
        for message in BagReader(rendered / "scene.mcap").messages(["/camera/image_raw"]):
            writer.write_serialized(message.topic, message.type_name, message.data, message.log_time_ns)
    out = tmp_path / "out.mcap"
    assert main(["process", "--models", str(rendered / "models"), str(images_only), "--out", str(out),
                 "--tolerance", "0.05"]) == 0
    messages = _read(out)
    labels = 0
    for (_, det_msg), (_, poses) in zip(messages["/detections"], messages["/poses"]):
        doc = parse_detections(det_msg)
        labels += len(doc["detections"])
        assert all(d["pose"] is None for d in doc["detections"])
        assert poses.poses == []
    assert labels > 0


def test_unknown_image_topic_is_refused(rendered: Path, tmp_path: Path, capsys) -> None:
    code = main(["process", "--models", str(rendered / "models"), str(rendered / "scene.mcap"),
                 "--out", str(tmp_path / "o.mcap"), "--image-topic", "/nope"])
    assert code == 2
    assert "--image-topic /nope is not in the bag" in capsys.readouterr().err


def test_missing_model_base_is_refused(rendered: Path, tmp_path: Path, capsys) -> None:
    code = main(["process", "--db", str(tmp_path / "none.sqlite"), str(rendered / "scene.mcap"),
                 "--out", str(tmp_path / "o.mcap")])
    assert code == 2
    assert "does not exist" in capsys.readouterr().err
    assert not (tmp_path / "none.sqlite").exists()


def test_missing_model_files_are_refused(rendered: Path, tmp_path: Path, capsys) -> None:
    code = main(["process", "--models", str(tmp_path / "nothing"), str(rendered / "scene.mcap"),
                 "--out", str(tmp_path / "o.mcap")])
    assert code == 2
    assert "no such file or directory" in capsys.readouterr().err


def test_output_over_input_is_refused(rendered: Path, capsys) -> None:
    bag = rendered / "scene.mcap"
    code = main(["process", "--models", str(rendered / "models"), str(bag), "--out", str(bag)])
    assert code == 2
    assert "is the input bag" in capsys.readouterr().err


def test_negative_stamp_tolerance_is_refused(rendered: Path, tmp_path: Path, capsys) -> None:
    code = main(["process", "--models", str(rendered / "models"), str(rendered / "scene.mcap"),
                 "--out", str(tmp_path / "o.mcap"), "--stamp-tolerance", "-1"])
    assert code == 2
    assert "--stamp-tolerance" in capsys.readouterr().err


# -- the bags users bring: damaged, sqlite3, types not installed, bad metadata.yaml ---------------

BATTERY_MSG = "float32 voltage\nuint8 cells\nstring serial\n"
BATTERY = "my_robot_msgs/msg/Battery"  # a type not installed here


def _rosbags_input(rendered: Path, path: Path, storage: str) -> list[tuple[int, float, int, str]]:
    """The rendered scene's images and camera infos plus 4 Battery messages, written by rosbags; the Batteries."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(BATTERY_MSG, BATTERY))
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    batteries = [(1_000 + k, 11.1 + k, 3, f"SN{k}") for k in range(4)]
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for message in BagReader(rendered / "scene.mcap").messages():
            if message.topic not in conns:
                conns[message.topic] = writer.add_connection(message.topic, message.type_name, typestore=store)
            writer.write(conns[message.topic], message.log_time_ns, message.data)
        battery = writer.add_connection("/battery", BATTERY, typestore=store)
        cls = store.types[BATTERY]
        for stamp, volts, cells, serial in batteries:
            writer.write(battery, stamp, store.serialize_cdr(cls(voltage=volts, cells=cells, serial=serial), BATTERY))
    return batteries


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_type_not_installed_is_copied_with_its_schema(rendered: Path, tmp_path: Path, ros_env, capsys,
                                                        storage) -> None:
    """The output opens in rosbags, which decodes the copied messages from the schema alone."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    bag = tmp_path / "input"
    batteries = _rosbags_input(rendered, bag, storage)
    out = tmp_path / "out.mcap"
    assert main(["process", "--models", str(rendered / "models"), str(bag), "--out", str(out),
                 "--tolerance", "0.05"]) == 0
    err = capsys.readouterr().err
    assert "processed 3 images (3 with calibration, 0 skipped)" in err
    assert f"copied /battery ({BATTERY}, not installed here) with the definition the input stores" in err
    with AnyReader([out], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        got = [(t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()
               if c.topic == "/battery"]
    assert counts["/camera/image_raw"] == 3 and all(counts[t] == 3 for t in OUTPUTS)
    assert [(t, round(m.voltage, 4), m.cells, m.serial) for t, m in got] == [
        (s, round(v, 4), c, n) for s, v, c, n in batteries]


def test_a_type_not_installed_without_a_definition_is_left_out_with_a_note(rendered: Path, tmp_path: Path,
                                                                             ros_env, capsys) -> None:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from msg_adapters.bag import MessageDefinition

    bag = tmp_path / "mystery.mcap"
    with BagWriter(bag) as writer:
        for message in BagReader(rendered / "scene.mcap").messages():
            writer.write_serialized(message.topic, message.type_name, message.data, message.log_time_ns)
        writer.add_topic("/mystery", "no_such_msgs/msg/Thing",
                         definition=MessageDefinition("no_such_msgs/msg/Thing", "unknown", ""), type_hash="")
        writer.write_serialized("/mystery", "no_such_msgs/msg/Thing", b"\x00\x01\x00\x00", 5)
    out = tmp_path / "out.mcap"
    assert main(["process", "--models", str(rendered / "models"), str(bag), "--out", str(out),
                 "--tolerance", "0.05"]) == 0
    err = capsys.readouterr().err
    assert "left out /mystery: its type no_such_msgs/msg/Thing is not installed and the input stores no definition" in err
    with AnyReader([out], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        topics = {c.topic for c in reader.connections}
        assert sum(1 for _ in reader.messages()) == 6 + 3 * len(OUTPUTS)
    assert topics == {"/camera/image_raw", "/camera/camera_info", *OUTPUTS}


def _image_chunk_ends(path: Path) -> list[tuple[int, int]]:
    """(byte offset where each chunk ends, images in it), read with the mcap library."""
    from mcap.records import Channel, Chunk, Message
    from mcap.stream_reader import StreamReader, breakup_chunk

    out, channels = [], {}
    with open(path, "rb") as stream:
        for record in StreamReader(stream, emit_chunks=True).records:
            if isinstance(record, Chunk):
                images = 0
                for inner in breakup_chunk(record):
                    if isinstance(inner, Channel):
                        channels[inner.id] = inner.topic
                    elif isinstance(inner, Message):
                        images += channels[inner.channel_id] == "/camera/image_raw"
                out.append((stream.tell(), images))
    return out


def test_a_damaged_bag_is_processed_up_to_the_damage(rendered: Path, tmp_path: Path, ros_env, capsys) -> None:
    whole = tmp_path / "whole.mcap"
    with BagWriter(whole, chunk_size=1) as writer:  # one message a chunk
        for message in BagReader(rendered / "scene.mcap").messages():
            writer.write_serialized(message.topic, message.type_name, message.data, message.log_time_ns)
    ends = _image_chunk_ends(whole)
    cut_at = [end for end, images in ends if images][1] + 100  # just past the chunk of the second image
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole.read_bytes()[:cut_at])
    assert sum(images for end, images in ends if end <= cut_at) == 2
    out = tmp_path / "out.mcap"
    code = main(["process", "--models", str(rendered / "models"), str(cut), "--out", str(out), "--tolerance", "0.05"])
    err = capsys.readouterr().err
    assert code == 1
    assert "processed 2 images (2 with calibration, 0 skipped)" in err
    assert f"{cut} is damaged; stopped there after 2 images: truncated" in err
    messages = _read(out)
    assert len(messages["/camera/image_raw"]) == 2 and len(messages["/detections"]) == 2


def test_a_bag_damaged_before_its_first_message_is_refused(rendered: Path, tmp_path: Path, capsys) -> None:
    cut = tmp_path / "head.mcap"
    cut.write_bytes((rendered / "scene.mcap").read_bytes()[:200])
    code = main(["process", "--models", str(rendered / "models"), str(cut), "--out", str(tmp_path / "o.mcap")])
    assert code == 2
    assert f"error: {cut}: damaged before its first message, nothing to process" in capsys.readouterr().err


def test_a_bag_directory_with_bad_metadata_is_refused(rendered: Path, tmp_path: Path, capsys) -> None:
    bag = tmp_path / "input"
    _rosbags_input(rendered, bag, "mcap")
    (bag / "metadata.yaml").write_bytes((bag / "metadata.yaml").read_bytes().replace(b"storage_identifier: mcap",
                                                                                     b"storage_identifier: [mcap]"))
    code = main(["process", "--models", str(rendered / "models"), str(bag), "--out", str(tmp_path / "o.mcap")])
    assert code == 2
    err = capsys.readouterr().err
    assert f"error: {bag}/metadata.yaml: rosbag2_bagfile_information.storage_identifier must be a string" in err
    assert "Traceback" not in err


def test_a_bag_directory_whose_metadata_is_not_utf8_is_refused(rendered: Path, tmp_path: Path, capsys) -> None:
    bag = tmp_path / "input"
    _rosbags_input(rendered, bag, "mcap")
    (bag / "metadata.yaml").write_bytes(b"# \xc0\n" + (bag / "metadata.yaml").read_bytes())
    code = main(["process", "--models", str(rendered / "models"), str(bag), "--out", str(tmp_path / "o.mcap")])
    assert code == 2
    assert f"error: {bag}/metadata.yaml: not UTF-8 text (byte 0xc0 at offset 2)" in capsys.readouterr().err


@pytest.fixture(scope="module")
def wedge_bag(tmp_path_factory) -> Path:
    """Two random still views of wedge_60 (blur 1 px, noise 2), with its face models and its object model file."""
    out = tmp_path_factory.mktemp("wedge")
    assert main(["render", "still", "--labels", "wedge_60", "--frames", "2", "--seed", "4", "--out", str(out),
                 "--name", "scene", "--noise", "2", "--blur", "1"]) == 0
    dump_object_file(object_spec("wedge_60"), out / "models" / "wedge_60.yaml")
    return out


def test_process_writes_the_objects_the_pipeline_recognises(wedge_bag: Path, tmp_path: Path, ros_env) -> None:
    # The object files of --models go into the base; each frame's detections JSON, poses and markers carry the
    # objects that process_frame (the nodes' code) finds in the image, and the wedge is found with its angle.
    out = tmp_path / "out.mcap"
    assert main(["process", "--models", str(wedge_bag / "models"), str(wedge_bag / "scene.mcap"),
                 "--out", str(out), "--tolerance", "0.05"]) == 0
    truth = frames_from_document(json.loads((wedge_bag / "scene.ground_truth.json").read_text()))
    messages = _read(out)
    found = 0
    with ModelBase.open(tmp_path / "check.sqlite", writable=True) as base:
        for path in sorted((wedge_bag / "models").glob("*.yaml")):
            spec = load_any_model_file(path)
            base.add_many([spec if isinstance(spec, ObjectSpec) else model_from_spec(spec, tolerance=0.05)])
        for k, frame in enumerate(truth):
            doc = parse_detections(messages["/detections"][k][1])
            objects = [d for d in doc["detections"] if d.get("kind") == "object"]
            image = message_to_gray(messages["/camera/image_raw"][k][1])
            expected = process_frame(image, frame.intrinsics, base).objects
            assert [o["label"] for o in objects] == [o.label for o in expected]
            for obj in objects:
                found += 1
                assert obj["invariants"]["angle_deg"]["value"] == pytest.approx(
                    frame.objects[0].invariants["angle_deg"], abs=1.0)
                true_t = np.asarray(frame.objects[0].pose.t)
                assert np.linalg.norm(np.asarray(obj["pose"]["position"]) - true_t) <= 0.01 * np.linalg.norm(true_t)
            planes = [d for d in doc["detections"] if "kind" not in d]
            assert len(messages["/poses"][k][1].poses) == len(planes) + len(objects)
    assert found >= 1


def test_a_point_set_model_is_refused(rendered: Path, tmp_path: Path, capsys) -> None:
    models = tmp_path / "models"
    models.mkdir()
    (models / "points.yaml").write_text(
        "version: 1\nkind: point_set\nlabel: four\nunits: px\nprojection: weak_perspective\nbasis: [0, 1, 2, 3]\n"
        "B: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\npoints: [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]\n")
    code = main(["process", "--models", str(models), str(rendered / "scene.mcap"), "--out", str(tmp_path / "o.mcap")])
    assert code == 2
    assert "a point-set model; process recognises conic labels and 3-D objects" in capsys.readouterr().err
