"""``invariant-recognition process``: run the per-frame pipeline over a bag.

    invariant-recognition process --db models.sqlite IN.mcap --out OUT.mcap
        [--image-topic T] [--camera-info-topic T] [--models DIR_OR_FILE ...]

Reads every image (``sensor_msgs/Image`` or ``CompressedImage``) of ``IN``
and its ``CameraInfo`` (paired by header stamp: the same stamp, or the
nearest one within ``--stamp-tolerance`` seconds), runs
:func:`invariant_recognition.frame.process_frame` (the code the nodes run)
and writes ``OUT`` holding every input topic unchanged plus, per image,
``conics``, ``descriptors`` (``sensor_msgs/PointCloud2``), ``detections``
(``std_msgs/String`` JSON: plane detections, then 3-D objects), ``poses``
(``geometry_msgs/PoseArray``) and ``markers``
(``visualization_msgs/MarkerArray``) under ``--namespace``, each with the
image's header and log time, as the recognizer node publishes them.
Without camera info (or with an uncalibrated one) frames are recognised
without pose and without 3-D objects.

``IN`` is any bag :class:`msg_adapters.bag.BagReader` opens (MCAP or
sqlite3, split, compressed).  A topic whose type is not installed here is
copied with the definition the input stores for it, or left out with a note
when it stores none, so ``OUT`` always carries a definition for every
channel.  A damaged input is processed up to the damage; the summary says
where it stopped and the exit code is 1.

``--models`` builds a temporary model base from model files (YAML; a
directory stands for its ``*.yaml`` and ``*.yml`` files; comma-separated or
repeated: conic models and 3-D object models, ``kind: object``) instead of
``--db``, with ``--tolerance`` as the relative tolerance of every conic
pair invariant (objects keep the tolerances of their files).
Frames that cannot be decoded are skipped with a reason; the summary says
how many.  Progress goes to stderr: a bar on a terminal, a line every 10 %
otherwise.
"""

from __future__ import annotations

import argparse
import bisect
import os
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TextIO

from msg_adapters.stamps import header_ns

from ..camera import Intrinsics
from ..errors import BagCorruptError, BagError, CalibrationError, InputError, InvariantRecognitionError
from ..frame import FrameParams, FrameResult, process_frame
from ..model_file import ModelSpec, load_any_model_file
from ..modelbase import DEFAULT_RELATIVE_TOLERANCE, ModelBase, model_from_spec
from ..modelbase.model import Model
from ..objects.model_file import ObjectSpec
from ..shape.model_file import PointSetSpec
from ..recognition import model_outlines

__all__ = ["register", "run"]

_IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
_CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
_OUTPUTS = {
    "conics": "sensor_msgs/msg/PointCloud2",
    "descriptors": "sensor_msgs/msg/PointCloud2",
    "detections": "std_msgs/msg/String",
    "poses": "geometry_msgs/msg/PoseArray",
    "markers": "visualization_msgs/msg/MarkerArray",
}


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``process`` sub-command."""
    parser = subparsers.add_parser(
        "process",
        help="run recognition over every image of a bag and write a bag with the results",
        description=__doc__.split("\n\n")[0],
    )
    parser.add_argument("input", metavar="IN", help="input bag (a rosbag2 directory, or an .mcap or .db3 file)")
    parser.add_argument("--out", required=True, metavar="OUT.mcap", help="output bag (.mcap file, overwritten)")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--db", metavar="DB", help="model base (SQLite file), opened read-only")
    source.add_argument("--models", action="append", metavar="DIR_OR_FILES",
                        help="model files (YAML) or directories of them, comma-separated or repeated, "
                             "loaded into a temporary model base")
    parser.add_argument("--tolerance", type=float, default=DEFAULT_RELATIVE_TOLERANCE, metavar="REL",
                        help="with --models: relative tolerance of the pair invariants (one sigma; default "
                             f"{DEFAULT_RELATIVE_TOLERANCE:g})")
    parser.add_argument("--image-topic", help="image topic (default: the bag's only Image/CompressedImage topic)")
    parser.add_argument("--camera-info-topic",
                        help="camera info topic (default: the bag's only CameraInfo topic, if any)")
    parser.add_argument("--stamp-tolerance", type=float, default=0.05, metavar="SECONDS",
                        help="largest stamp difference (s) when pairing an image with camera info (default 0.05)")
    parser.add_argument("--namespace", default="",
                        help="prefix of the output topics, e.g. /recognizer (default: none, so /conics, ...)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Process ``args.input`` into ``args.out``; returns the exit code (0, or 1 for a damaged input)."""
    from msg_adapters.bag import BagReader, BagWriter

    if args.stamp_tolerance < 0:
        raise InputError(f"--stamp-tolerance must be >= 0 seconds, got {args.stamp_tolerance}")
    if Path(args.out).resolve() == Path(args.input).resolve():
        raise InputError(f"--out {args.out} is the input bag; choose another file")
    reader = BagReader(args.input, on_damage="stop")
    if reader.damage is not None and reader.message_count == 0:
        raise BagCorruptError(f"{reader.path}: damaged before its first message, nothing to process: {reader.damage}")
    image_topic, info_topic = _choose_topics(reader, args.image_topic, args.camera_info_topic)
    cameras = _CameraInfos(reader, info_topic, int(round(args.stamp_tolerance * 1e9)))
    names = {key: _topic_name(args.namespace, key) for key in _OUTPUTS}
    total = next(t.count for t in reader.topics() if t.name == image_topic)
    stats = _Summary()
    with _model_base(args) as base, BagWriter(args.out) as writer:
        copied = _add_input_topics(reader, writer, stats)
        for key, type_name in _OUTPUTS.items():
            writer.add_topic(names[key], type_name)
        progress = _Progress(total, sys.stderr)
        for message in reader.messages(copied, skip_unknown_types=False):
            writer.write_serialized(message.topic, message.type_name, message.data,
                                    message.log_time_ns, message.publish_time_ns)
            if message.topic != image_topic:
                continue
            _process_image(message, cameras, base, writer, names, stats)
            progress.step()
        progress.done()
    print(stats.report(args.out, names), file=sys.stderr)
    if reader.damage is not None:
        print(f"invariant-recognition process: {reader.path} is damaged; stopped there after {stats.frames} images: "
              f"{reader.damage}", file=sys.stderr)
        return 1
    return 0


def _add_input_topics(reader: Any, writer: Any, stats: _Summary) -> list[str]:
    """Declare in ``writer`` every input topic that can be copied; returns their names.

    A type that is not installed is copied with the definition and type
    hash the input stores; a topic without a stored definition is left out
    with a note (a channel without a schema does not open in other tools).
    """
    from msg_adapters.bag import message_class

    copied = []
    for info in reader.topics():
        qos = list(info.qos_profiles) or None
        try:
            message_class(info.type)
        except BagError:
            definition = reader.definition(info.name)
            if definition is None:
                stats.note(f"left out {info.name}: its type {info.type} is not installed and the input stores "
                           "no definition of it")
                continue
            writer.add_topic(info.name, info.type, qos, definition=definition,
                             type_hash=reader.type_hashes().get(info.name, ""))
            stats.note(f"copied {info.name} ({info.type}, not installed here) with the definition the input stores")
        else:
            writer.add_topic(info.name, info.type, qos)
        copied.append(info.name)
    return copied


def _process_image(message: Any, cameras: _CameraInfos, base: ModelBase, writer: Any,
                   names: dict[str, str], stats: _Summary) -> None:
    """Decode one image message, run the pipeline, write the five outputs."""
    from msg_adapters.conics import conics_to_pointcloud2
    from msg_adapters.descriptors import descriptors_to_pointcloud2
    from msg_adapters.detections import detections_to_markers, detections_to_pose_array, detections_to_string
    from msg_adapters.image import message_to_gray

    try:
        msg = message.deserialize()
        grey = message_to_gray(msg)
    except InvariantRecognitionError as exc:
        stats.skip(f"{message.topic} at {message.log_time_ns} ns: {exc}")
        return
    intrinsics = cameras.for_stamp(header_ns(msg.header), stats)
    if intrinsics is not None and (intrinsics.width, intrinsics.height) != (grey.shape[1], grey.shape[0]):
        stats.note(f"camera info is for {intrinsics.width}x{intrinsics.height}, images are "
                   f"{grey.shape[1]}x{grey.shape[0]}: recognising without pose")
        intrinsics = None
    try:
        result = process_frame(grey, intrinsics, base, FrameParams())
    except InvariantRecognitionError as exc:
        stats.skip(f"{message.topic} at {message.log_time_ns} ns: {exc}")
        return
    stats.add(result, intrinsics is not None)
    header, log_time = msg.header, message.log_time_ns
    outlines = [model_outlines(base.get(d.model_id), d.pose) for d in result.detections]
    writer.write(names["conics"], conics_to_pointcloud2(header, result.conics), log_time)
    writer.write(names["descriptors"], descriptors_to_pointcloud2(header, result.descriptors), log_time)
    writer.write(names["detections"], detections_to_string(header, result.detections, result.objects), log_time)
    writer.write(names["poses"], detections_to_pose_array(header, result.detections, result.objects), log_time)
    writer.write(names["markers"], detections_to_markers(header, result.detections, outlines, objects=result.objects),
                 log_time)


def _choose_topics(reader: Any, image_topic: str | None, info_topic: str | None) -> tuple[str, str | None]:
    """The image topic and the camera info topic (or None) to use."""
    topics = {t.name: t.type for t in reader.topics()}
    if image_topic is None:
        images = sorted(n for n, t in topics.items() if t in _IMAGE_TYPES)
        if len(images) != 1:
            raise InputError(
                f"{reader.path}: found image topics {images or 'none'}; name one with --image-topic"
            )
        image_topic = images[0]
    elif topics.get(image_topic) not in _IMAGE_TYPES:
        raise InputError(
            f"{reader.path}: --image-topic {image_topic} is "
            f"{'not in the bag' if image_topic not in topics else 'of type ' + topics[image_topic]}; "
            f"image topics: {sorted(n for n, t in topics.items() if t in _IMAGE_TYPES) or 'none'}"
        )
    if info_topic is None:
        infos = sorted(n for n, t in topics.items() if t == _CAMERA_INFO_TYPE)
        if len(infos) > 1:
            raise InputError(f"{reader.path}: found camera info topics {infos}; name one with --camera-info-topic")
        info_topic = infos[0] if infos else None
    elif topics.get(info_topic) != _CAMERA_INFO_TYPE:
        raise InputError(f"{reader.path}: --camera-info-topic {info_topic} is not a CameraInfo topic of the bag")
    return image_topic, info_topic


def _topic_name(namespace: str, name: str) -> str:
    ns = namespace.strip("/")
    return f"/{ns}/{name}" if ns else f"/{name}"


class _CameraInfos:
    """The camera infos of a bag, by header stamp (ns), converted on first use."""

    def __init__(self, reader: Any, topic: str | None, tolerance_ns: int) -> None:
        self._messages: dict[int, Any] = {}
        self._intrinsics: dict[int, Intrinsics | None] = {}
        self._tolerance = tolerance_ns
        if topic is not None:
            for message in reader.messages([topic]):
                try:
                    msg = message.deserialize()
                except BagCorruptError:
                    continue  # an undecodable camera info pairs with nothing
                self._messages[header_ns(msg.header)] = msg
        self._stamps = sorted(self._messages)

    def for_stamp(self, stamp: int, stats: _Summary) -> Intrinsics | None:
        """Intrinsics for an image stamp, None when none pairs or it is uncalibrated."""
        from msg_adapters.camera_info import camera_info_to_intrinsics

        if not self._stamps:
            return None
        pos = bisect.bisect_left(self._stamps, stamp)
        near = [s for s in self._stamps[max(0, pos - 1): pos + 1]]
        best = min(near, key=lambda s: abs(s - stamp))
        if abs(best - stamp) > self._tolerance:
            stats.note("some images have no camera info within the stamp tolerance: recognised without pose")
            return None
        if best not in self._intrinsics:
            try:
                self._intrinsics[best] = camera_info_to_intrinsics(self._messages[best])
            except CalibrationError as exc:
                stats.note(f"camera info not used: {exc}")
                self._intrinsics[best] = None
        return self._intrinsics[best]


@contextmanager
def _model_base(args: argparse.Namespace) -> Iterator[ModelBase]:
    """The model base of ``--db`` (read-only), or a temporary one built from ``--models``."""
    if args.db is not None:
        if not os.path.exists(args.db):
            raise InputError(f"model base {args.db} does not exist")
        with ModelBase.open(args.db) as base:
            yield base
        return
    files = _model_files(args.models)
    with tempfile.TemporaryDirectory(prefix="invariant-recognition-") as tmp:
        with ModelBase.open(os.path.join(tmp, "models.sqlite"), writable=True) as base:
            base.add_many([_model_entry(load_any_model_file(f), f, args.tolerance) for f in files])
            yield base


def _model_entry(spec: ModelSpec | PointSetSpec | ObjectSpec, path: str, tolerance: float) -> Model | ObjectSpec:
    """What a ``--models`` file adds to the base: a conic model with ``tolerance``, or an object as it is."""
    if isinstance(spec, ObjectSpec):
        return spec
    if isinstance(spec, ModelSpec):
        return model_from_spec(spec, tolerance=tolerance)
    raise InputError(f"--models {path}: a point-set model; process recognises conic labels and 3-D objects")


def _model_files(entries: list[str]) -> list[str]:
    files: list[str] = []
    for entry in (part for value in entries for part in value.split(",") if part):
        path = Path(entry)
        if path.is_dir():
            found = sorted(str(p) for p in path.iterdir() if p.suffix in (".yaml", ".yml"))
            if not found:
                raise InputError(f"--models {entry}: directory holds no .yaml model files")
            files.extend(found)
        elif path.is_file():
            files.append(str(path))
        else:
            raise InputError(f"--models {entry}: no such file or directory")
    return files


class _Summary:
    """Counts for the closing report, and notes said once each."""

    def __init__(self) -> None:
        self.frames = 0
        self.posed_frames = 0
        self.skipped: list[str] = []
        self.labels: Counter[str] = Counter()
        self.seconds = 0.0
        self._notes: set[str] = set()

    def add(self, result: FrameResult, calibrated: bool) -> None:
        self.frames += 1
        self.posed_frames += int(calibrated)
        self.labels.update(d.label for d in result.detections)
        self.labels.update(o.label for o in result.objects)
        self.seconds += result.timings.get("total", 0.0)

    def skip(self, reason: str) -> None:
        if len(self.skipped) < 5:
            print(f"invariant-recognition process: skipped {reason}", file=sys.stderr)
        self.skipped.append(reason)

    def note(self, text: str) -> None:
        if text not in self._notes:
            self._notes.add(text)
            print(f"invariant-recognition process: {text}", file=sys.stderr)

    def report(self, out: str, names: dict[str, str]) -> str:
        per_frame = 1e3 * self.seconds / self.frames if self.frames else 0.0
        labels = ", ".join(f"{label} x{n}" for label, n in sorted(self.labels.items())) or "none"
        return (
            f"processed {self.frames} images ({self.posed_frames} with calibration, "
            f"{len(self.skipped)} skipped), {per_frame:.1f} ms per image; detections: {labels}; "
            f"wrote {out} with {', '.join(names.values())}"
        )


class _Progress:
    """A progress bar on a terminal, a plain line every 10 % otherwise."""

    def __init__(self, total: int, stream: TextIO) -> None:
        self.total = max(total, 1)
        self.count = 0
        self.stream = stream
        self.tty = stream.isatty()
        self.start = time.monotonic()
        self._last_tenth = -1

    def step(self) -> None:
        self.count += 1
        fraction = min(self.count / self.total, 1.0)
        if self.tty:
            width = 30
            filled = int(width * fraction)
            rate = self.count / max(time.monotonic() - self.start, 1e-9)
            self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {self.count}/{self.total} "
                              f"images, {rate:.1f}/s")
            self.stream.flush()
        else:
            tenth = int(10 * fraction)
            if tenth != self._last_tenth:
                self._last_tenth = tenth
                print(f"processed {self.count}/{self.total} images", file=self.stream)

    def done(self) -> None:
        if self.tty and self.count:
            self.stream.write("\n")
            self.stream.flush()
