"""``invariant-recognition demo``: the whole pipeline on a bundled bag, printed as it runs.

Builds a model base from the bag's model files, starts the real nodes
(``model_base``, ``conic_detector``, ``invariant_descriptor``,
``recognizer`` as separate processes, or the one-process ``pipeline``),
replays the bag into them, prints every frame's labels and poses as the
``/recognizer/detections`` messages arrive — next to the ground truth that
sits beside the bag, when there is one — and stops everything cleanly.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

from ..errors import InputError

__all__ = ["register", "bundled_bags"]


def bundled_bags() -> Path:
    """The ``bags/`` folder: beside the package in a checkout, else in its ROS share directory."""
    here = Path(__file__).resolve().parents[2] / "bags"
    if here.is_dir():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("invariant_recognition")) / "bags"
    except (ImportError, LookupError, ValueError):
        raise InputError("cannot find the bundled bags (no bags/ beside the package, no ROS share directory)") from None


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="replay a bundled bag through the real nodes and print what they recognise",
        description=__doc__.split("\n\n")[1],
    )
    parser.add_argument("--bag", default="labels_still", help="a bundled bag's name or a path to an .mcap (default labels_still)")
    parser.add_argument("--models", help="model files (a folder of YAML); default: the bundled models")
    parser.add_argument("--one-process", action="store_true", help="run the one-process pipeline node instead of four nodes")
    parser.add_argument("--rate", type=float, default=0.5, help="playback speed factor (default 0.5: nothing is dropped on two cores)")
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for the nodes to start, and for the last frame (default 60)")
    parser.set_defaults(func=run)


def _resolve_bag(name: str) -> Path:
    path = Path(name)
    if path.suffix == ".mcap" or path.exists():
        if not path.exists():
            raise InputError(f"{path}: no such bag")
        return path
    path = bundled_bags() / f"{name}.mcap"
    if not path.exists():
        known = sorted(p.stem for p in bundled_bags().glob("*.mcap"))
        raise InputError(f"no bundled bag {name!r}; bundled: {', '.join(known)}")
    return path


def _truth_by_stamp(bag: Path) -> dict[int, list[dict]]:
    path = bag.with_name(bag.stem + ".ground_truth.json")
    if not path.exists():
        return {}
    document = json.loads(path.read_text())
    out: dict[int, list[dict]] = {}
    for frame in document.get("frames", []):
        visible = [c for c in frame["cards"] if max((k["visible_fraction"] for k in c["conics"]), default=0) > 0.5]
        out[int(frame["stamp_ns"])] = visible
    return out


def _pose_text(pose: dict | None) -> str:
    if pose is None:
        return "no pose (uncalibrated)"
    x, y, z = pose["position"]
    return f"at ({x:+.3f}, {y:+.3f}, {z:+.3f}) m, slant {pose['slant_deg']:5.1f} deg, tilt {pose['tilt_deg']:6.1f} deg"


def run(args: argparse.Namespace) -> int:
    # rclpy and the message types load only here, so `--help` stays fast.
    import rclpy
    from diagnostic_msgs.srv import AddDiagnostics
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from std_msgs.msg import String

    from msg_adapters.bag import BagReader
    from msg_adapters.detections import parse_detections

    from ..model_file import load_any_model_file
    from ..modelbase import ModelBase
    from ..nodes.bag_player import BagPlayer, PlayOptions
    from ..nodes._node_base import BackgroundSpin
    from ..launcher import (NodeProcesses, PipelineWatch, dds_environment, input_subscribers, inputs_read,
                                pipeline_commands, pipeline_ready)

    bag = _resolve_bag(args.bag)
    models_dir = Path(args.models) if args.models else bundled_bags() / "models"
    model_files = sorted(models_dir.glob("*.yaml"))
    if not model_files:
        raise InputError(f"{models_dir}: no model files (*.yaml)")
    reader = BagReader(bag)
    topics = {t.name: t for t in reader.topics()}
    image_topics = [n for n, t in topics.items() if t.type in ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")]
    info_topics = [n for n, t in topics.items() if t.type == "sensor_msgs/msg/CameraInfo"]
    if len(image_topics) != 1 or len(info_topics) != 1:
        raise InputError(f"{bag}: needs one image and one camera_info topic, has {image_topics} and {info_topics}")
    frames = topics[image_topics[0]].count
    truth = _truth_by_stamp(bag)

    with tempfile.TemporaryDirectory(prefix="ir-demo-") as tmp:
        database = Path(tmp) / "models.sqlite"
        with ModelBase.open(database, writable=True) as base:
            base.add_many([load_any_model_file(p) for p in model_files])
        print(f"model base: {len(model_files)} models from {models_dir}")
        print(f"bag: {bag} ({frames} frames on {image_topics[0]})")
        commands = pipeline_commands(database, image_topics[0], info_topics[0], one_process=args.one_process,
                                     queue_size=_QUEUE_SIZE, reliable_inputs=True)
        print("starting: " + ", ".join(commands))
        # This process replays the images: it needs the nodes' Fast DDS profile too.
        os.environ.update(dds_environment())
        rclpy.init()
        node = rclpy.create_node("invariant_recognition_demo")
        arrived: list[dict] = []
        done = threading.Event()

        def on_detections(msg: String) -> None:
            obj = parse_detections(msg)
            arrived.append(obj)
            _print_frame(len(arrived), frames, obj, truth)
            if len(arrived) >= frames:
                done.set()

        detections = node.create_subscription(String, "/recognizer/detections", on_detections, QoSProfile(depth=100))
        lookup = node.create_client(AddDiagnostics, "/model_base/lookup")
        watch = PipelineWatch(node)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spinner = BackgroundSpin(executor)
        waits = input_subscribers(image_topics[0], info_topics[0], args.one_process)
        player = BagPlayer(node, reader, PlayOptions(rate=args.rate, wait_for=waits, wait_timeout_s=args.timeout,
                                                     depth=_QUEUE_SIZE, ack_timeout_s=args.timeout))
        status = 0
        with NodeProcesses(commands) as procs:
            try:
                deadline = time.monotonic() + args.timeout
                # Every link matched at both ends: a reliable, volatile message sent before that is lost.
                while not (pipeline_ready(node, lookup, image_topics[0], info_topics[0], watch, args.one_process)
                           and watch.matched("/recognizer", "/recognizer/detections") >= 1
                           and detections.get_publisher_count() >= 1
                           and inputs_read(watch, image_topics[0], info_topics[0], args.one_process)):
                    if procs.exited() or time.monotonic() > deadline:
                        raise InputError(f"the nodes did not come up: {procs.exited() or 'timed out'}")
                    time.sleep(0.05)
                print(f"replaying at rate {args.rate:g}...\n")
                result = player.play()
                if not done.wait(args.timeout):
                    print(f"\nonly {len(arrived)} of {frames} frames came back within {args.timeout:g} s", file=sys.stderr)
                    status = 1
            except InputError:
                for name in procs.exited():
                    print(f"--- {name} log:\n{procs.log(name)}", file=sys.stderr)
                raise
            finally:
                spinner.close()
                node.destroy_node()
                rclpy.try_shutdown()
        bad = {s.name: s.returncode for s in procs.stopped.values() if s.returncode not in (0, -2, 130)}
        print(f"\nplayed {result.published} messages; stopped {', '.join(procs.stopped)} cleanly" if not bad
              else f"\nprocesses that did not stop cleanly: {bad}")
        _print_summary(arrived, truth)
        return status or (1 if bad else 0)


#: Frames each node (and the replayer's publishers) keep: a bundled bag replayed at any
#: rate is delivered whole however far behind the pipeline falls.
_QUEUE_SIZE = 64


def _stamp(obj: dict) -> int:
    return int(obj["stamp"]["sec"]) * 1_000_000_000 + int(obj["stamp"]["nanosec"])


def _print_frame(n: int, frames: int, obj: dict, truth: dict[int, list[dict]]) -> None:
    stamp = _stamp(obj)
    print(f"frame {n:3d}/{frames}  stamp {obj['stamp']['sec']}.{obj['stamp']['nanosec']:09d}  "
          f"{len(obj['detections'])} recognised")
    for det in obj["detections"]:
        if det.get("kind") == "object":
            angle = det["invariants"].get("angle_deg", {}).get("value")
            between = f"  planes at {angle:.1f} deg" if angle is not None else ""
            print(f"    {det['label']:<16} score {det['score']:.2f}  object of detections {det['faces'] or det['conics']}"
                  f"{between}  {_pose_text(det['pose'])}")
            continue
        print(f"    {det['label']:<16} score {det['score']:.2f}  {_pose_text(det['pose'])}")
    cards = truth.get(stamp)
    if cards is not None:
        shown = ", ".join(f"{c['label']} (slant {c['pose']['slant_deg']:.1f} deg, z {c['pose']['t'][2]:.3f} m)" for c in cards)
        print(f"    truth: {shown or 'nothing fully visible'}")


def _print_summary(arrived: list[dict], truth: dict[int, list[dict]]) -> None:
    if not truth:
        print(f"{len(arrived)} frames; no ground truth beside the bag")
        return
    expected = found = wrong = 0
    objects_expected = objects_found = objects_wrong = 0
    slant_errors = []
    for obj in arrived:
        labels = {c["label"]: c for c in truth.get(_stamp(obj), [])}
        seen = {d["label"]: d for d in obj["detections"] if d.get("kind") != "object"}  # the labels of cards
        expected += len(labels)
        found += len(set(labels) & set(seen))
        wrong += len(set(seen) - set(labels))
        # A 3-D object counts as in view when two of its faces are (each face is one card of the truth): a pair
        # of faces is what it is recognised from.
        faces: dict[str, int] = {}
        for card in labels.values():
            if card.get("object"):
                faces[card["object"]] = faces.get(card["object"], 0) + 1
        in_view = {name for name, count in faces.items() if count >= 2}
        objects = {d["label"] for d in obj["detections"] if d.get("kind") == "object"}
        objects_expected += len(in_view)
        objects_found += len(in_view & objects)
        objects_wrong += len(objects - in_view)
        for label in set(labels) & set(seen):
            if seen[label]["pose"] is not None:
                slant_errors.append(abs(seen[label]["pose"]["slant_deg"] - labels[label]["pose"]["slant_deg"]))
    slant_errors.sort()
    median = slant_errors[len(slant_errors) // 2] if slant_errors else math.nan
    print(f"recognised {found} of {expected} visible labels, {wrong} wrong label{'' if wrong == 1 else 's'}; "
          f"median slant error {median:.2f} deg over {len(slant_errors)} poses")
    if objects_expected or objects_wrong:
        print(f"recognised {objects_found} of {objects_expected} 3-D objects in view (two faces visible), "
              f"{objects_wrong} wrong")
