"""``invariant-recognition render still|trajectory``: synthetic bags with exact ground truth.

Renders frames with :mod:`invariant_recognition.render` and writes, in
``--out DIR``:

- ``DIR/<name>.mcap``: ``/camera/image_raw`` (``sensor_msgs/Image``) and
  ``/camera/camera_info`` (``sensor_msgs/CameraInfo``), same stamp and
  ``frame_id`` (``camera_optical_frame``) per frame, stamps at ``--rate`` Hz
  from ``--start-time``;
- ``DIR/<name>.ground_truth.json``: the sequence's ground truth
  (:func:`invariant_recognition.render.ground_truth.sequence_document`);
- ``DIR/models/<label>.yaml``: a model file for every card of the entries
  the scenes are drawn from (``--labels`` / ``--label``; a 3-D object gives
  one per labelled face, and its object model, ``kind: object``, under its
  own name), whether or not a given frame shows it — the model base the
  bag is meant to be recognised against.

``still`` places 1..3 (``--per-frame``) of the ``--labels`` entries per frame
at random poses; ``scenes`` renders frames of a scene class
(``--scene-class``, :mod:`invariant_recognition.render.scene_classes`: its
labels, camera, background and image formation, frame ``k`` from
``(seed, k)``); ``trajectory`` moves the camera around one entry along an
``orbit`` or a ``fly-by``.  Everything is deterministic in ``--seed``: the
poses, the clutter and the noise of frame ``k`` come from ``(seed, k)``.
For a trajectory the clutter is the same in every frame (a backdrop fixed
to the camera), only the noise changes.  Exit codes: 0 done, 2 a package
error (unknown label, a view that cannot fit, ...).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ..camera import DISTORTION_MODELS, Intrinsics
from ..errors import InputError
from ..model_file import dump_model_file
from ..objects.model_file import dump_object_file
from ..render import (
    BACKGROUNDS,
    ENCODINGS,
    OBJECT_NAMES,
    SCENE_CLASSES,
    SCENE_INTRINSICS,
    RenderedFrame,
    RenderSettings,
    SceneClass,
    catalogue_item,
    catalogue_names,
    object_spec,
    fly_by,
    frame_stamp_ns,
    make_background,
    model_specs,
    orbit,
    render_frame,
    scene_class,
    still_scenes,
    trajectory_scenes,
)
from ..render.ground_truth import sequence_document

__all__ = ["register", "parse_size", "parse_distortion", "parse_range", "camera_from_args"]

#: frame_id of every message (REP 103 optical frame).
FRAME_ID = "camera_optical_frame"
IMAGE_TOPIC = "/camera/image_raw"
CAMERA_INFO_TOPIC = "/camera/camera_info"
_NS = 1_000_000_000


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``render`` with its sub-commands ``still``, ``scenes`` and ``trajectory``."""
    parser = subparsers.add_parser(
        "render", help="render synthetic scenes into a bag with ground truth and model files",
        description="Render synthetic scenes of catalogue labels, gaskets and 3-D objects into a rosbag2 MCAP bag, "
                    "with exact ground truth (JSON) and a model file per card.")
    commands = parser.add_subparsers(dest="render_command", metavar="RENDER_COMMAND", required=True)

    still = commands.add_parser("still", help="random still views of some catalogue entries")
    still.add_argument("--labels", required=True, type=_names, metavar="A,B,...",
                       help="catalogue entries to draw from (labels, gaskets, 3-D objects); 'all-labels' for every label")
    still.add_argument("--per-frame", type=parse_range, default=(1, 3), metavar="MIN-MAX",
                       help="how many entries each frame shows (default 1-3)")
    still.add_argument("--slant-max", type=float, default=50.0, metavar="DEG",
                       help="largest slant of a card, degrees (default 50)")
    still.add_argument("--distance", type=_float_pair, default=(0.35, 0.7), metavar="MIN,MAX",
                       help="distance range of an entry's origin from the camera, metres (default 0.35,0.7)")
    still.add_argument("--overlap", action="store_true", help="let entries overlap (occlude) each other")
    _common(still, "still")
    still.set_defaults(func=_still)

    scenes = commands.add_parser("scenes", help="frames of a scene class (textured, lighting, jpeg, occluded, ...)",
                                 description="Frames of one scene class of the renderer, its camera and image "
                                             "formation included (invariant_recognition.render.scene_classes).")
    scenes.add_argument("--scene-class", required=True, type=_scene_class, metavar="NAME",
                        help=f"the scene class: {', '.join(SCENE_CLASSES)}")
    scenes.add_argument("--frames", type=int, default=20, metavar="N", help="number of frames (default 20)")
    scenes.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    scenes.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory (created)")
    scenes.add_argument("--name", default=None, help="base name of the bag and ground truth (default: the class name)")
    scenes.add_argument("--rate", type=float, default=30.0, metavar="HZ", help="frame rate of the stamps (default 30)")
    scenes.add_argument("--start-time", type=float, default=1_700_000_000.0, metavar="SEC",
                        help="stamp of the first frame, seconds since the epoch (default 1700000000)")
    scenes.add_argument("--compression", default="zstd", help="bag chunk compression (default zstd)")
    scenes.set_defaults(func=_scenes)

    traj = commands.add_parser("trajectory", help="a smooth camera path around one catalogue entry")
    traj.add_argument("--label", required=True, help="the catalogue entry the camera looks at")
    traj.add_argument("--path", choices=("orbit", "fly-by"), default="orbit", help="camera path (default orbit)")
    traj.add_argument("--distance", type=float, default=0.45, metavar="M",
                      help="orbit: start distance from the entry, metres (default 0.45)")
    traj.add_argument("--distance-end", type=float, default=None, metavar="M",
                      help="orbit: end distance, metres (default: as --distance)")
    traj.add_argument("--slant", type=float, default=35.0, metavar="DEG",
                      help="orbit: angle between viewing line and card normal, degrees (default 35)")
    traj.add_argument("--azimuth-start", type=float, default=-60.0, metavar="DEG", help="orbit: start azimuth (default -60)")
    traj.add_argument("--azimuth-span", type=float, default=120.0, metavar="DEG", help="orbit: azimuth swept (default 120)")
    traj.add_argument("--depth", type=float, default=0.5, metavar="M", help="fly-by: distance of the path from the card plane (default 0.5)")
    traj.add_argument("--span", type=float, default=0.4, metavar="M", help="fly-by: length of the path, metres (default 0.4)")
    traj.add_argument("--height", type=float, default=0.0, metavar="M", help="fly-by: offset of the path along card Y, metres")
    _common(traj, "trajectory")
    traj.set_defaults(func=_trajectory)


def _common(parser: argparse.ArgumentParser, default_name: str) -> None:
    parser.add_argument("--frames", type=int, default=20, metavar="N", help="number of frames (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory (created)")
    parser.add_argument("--name", default=default_name, help=f"base name of the bag and ground truth (default {default_name})")
    parser.add_argument("--size", type=parse_size, default=(640, 480), metavar="WxH", help="image size in pixels (default 640x480)")
    parser.add_argument("--focal", type=float, default=520.0, metavar="PX",
                        help="focal length fx = fy in pixels; principal point at the image centre (default 520)")
    parser.add_argument("--distortion", type=parse_distortion, default=("plumb_bob", ()), metavar="MODEL:C1,C2,...",
                        help="lens distortion, e.g. plumb_bob:-0.2,0.05,0,0,0 or equidistant:0.05,0,0,0 (default none)")
    parser.add_argument("--noise", type=float, default=0.0, metavar="SIGMA", help="additive Gaussian noise, grey levels (default 0)")
    parser.add_argument("--blur", type=float, default=0.0, metavar="SIGMA", help="Gaussian blur, pixels (default 0)")
    parser.add_argument("--background", choices=sorted(BACKGROUNDS), default="clutter", help="background (default clutter)")
    parser.add_argument("--encoding", choices=sorted(ENCODINGS), default="mono8", help="image encoding (default mono8)")
    parser.add_argument("--supersampling", type=int, default=4, metavar="S", help="samples per pixel along each axis (default 4)")
    parser.add_argument("--rate", type=float, default=30.0, metavar="HZ", help="frame rate of the stamps (default 30)")
    parser.add_argument("--start-time", type=float, default=1_700_000_000.0, metavar="SEC",
                        help="stamp of the first frame, seconds since the epoch (default 1700000000)")
    parser.add_argument("--compression", default="zstd", help="bag chunk compression (default zstd)")


def parse_size(text: str) -> tuple[int, int]:
    """``"640x480"`` -> ``(640, 480)``."""
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not match or int(match[1]) == 0 or int(match[2]) == 0:
        raise argparse.ArgumentTypeError(f"size must be WIDTHxHEIGHT in pixels, got {text!r}")
    return int(match[1]), int(match[2])


def parse_range(text: str) -> tuple[int, int]:
    """``"1-3"`` -> ``(1, 3)``; ``"2"`` -> ``(2, 2)``."""
    match = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", text)
    if not match:
        raise argparse.ArgumentTypeError(f"expected MIN-MAX (e.g. 1-3), got {text!r}")
    lo = int(match[1])
    hi = int(match[2]) if match[2] else lo
    if not 1 <= lo <= hi:
        raise argparse.ArgumentTypeError(f"need 1 <= MIN <= MAX, got {text!r}")
    return lo, hi


def parse_distortion(text: str) -> tuple[str, tuple[float, ...]]:
    """``"none"`` or ``"MODEL:c1,c2,..."`` -> ``(model, coefficients)``."""
    if text.strip().lower() == "none":
        return "plumb_bob", ()
    model, _, values = text.partition(":")
    model = model.strip()
    if model not in DISTORTION_MODELS:
        raise argparse.ArgumentTypeError(f"unknown distortion model {model!r}; known: {', '.join(DISTORTION_MODELS)}")
    try:
        coefficients = tuple(float(v) for v in values.split(",")) if values.strip() else ()
    except ValueError:
        raise argparse.ArgumentTypeError(f"distortion coefficients must be numbers, got {values!r}") from None
    if coefficients and len(coefficients) != DISTORTION_MODELS[model]:
        raise argparse.ArgumentTypeError(
            f"{model} takes {DISTORTION_MODELS[model]} coefficients, got {len(coefficients)}")
    return model, coefficients


def _float_pair(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected MIN,MAX, got {text!r}") from None
    return lo, hi


def _names(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if names == ["all-labels"]:
        from ..render import LABEL_NAMES
        return list(LABEL_NAMES)
    if not names:
        raise argparse.ArgumentTypeError("give at least one catalogue entry")
    unknown = [n for n in names if n not in catalogue_names()]
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown catalogue entries {unknown}; known: {', '.join(catalogue_names())}")
    return names


def _scene_class(text: str) -> SceneClass:
    try:
        return scene_class(text.strip())
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def camera_from_args(args: argparse.Namespace) -> Intrinsics:
    """The pinhole camera of ``--size``, ``--focal`` and ``--distortion``."""
    width, height = args.size
    k = np.array([[args.focal, 0.0, (width - 1) / 2], [0.0, args.focal, (height - 1) / 2], [0.0, 0.0, 1.0]])
    model, coefficients = args.distortion
    return Intrinsics(width, height, k, np.array(coefficients, dtype=float), model)


def _settings(args: argparse.Namespace) -> RenderSettings:
    if args.frames < 1:
        raise InputError(f"--frames must be at least 1, got {args.frames}")
    if args.rate <= 0:
        raise InputError(f"--rate must be positive, got {args.rate}")
    return RenderSettings(args.supersampling, args.blur, args.noise, args.encoding)


def _stream_seed(seed: int, frame: int, stream: int) -> int:
    """An independent 32-bit seed for one use (``stream``) in one frame."""
    return int(np.random.SeedSequence([seed, frame, stream]).generate_state(1)[0])


def _still(args: argparse.Namespace) -> int:
    settings = _settings(args)
    intr = camera_from_args(args)
    scenes = still_scenes(args.labels, intr, args.frames, args.seed, args.per_frame, args.slant_max, args.distance,
                          args.overlap)
    backgrounds = [make_background(args.background, _stream_seed(args.seed, k, 1)) for k in range(args.frames)]
    extra = {"command": "still", "labels": args.labels, "per_frame": list(args.per_frame), "slant_max_deg": args.slant_max,
             "distance_m": list(args.distance), "overlap": args.overlap}
    return _write(args, intr, settings.encoding, _placed(intr, settings, scenes, backgrounds, args.seed), args.labels,
                  {**_settings_dict(args), **extra})


def _scenes(args: argparse.Namespace) -> int:
    cls: SceneClass = args.scene_class
    if args.frames < 1:
        raise InputError(f"--frames must be at least 1, got {args.frames}")
    if args.rate <= 0:
        raise InputError(f"--rate must be positive, got {args.rate}")
    args.name = args.name or cls.name
    intr = SCENE_INTRINSICS
    settings = {"command": "scenes", "scene_class": cls.name, "description": cls.description, "seed": args.seed,
                "frames": args.frames, "size": [intr.width, intr.height], "focal_px": float(intr.K[0, 0]),
                "labels": list(cls.labels)}
    return _write(args, intr, cls.settings.encoding, lambda k, stamp: cls.render(args.seed, k), list(cls.labels),
                  settings)


def _placed(intr: Intrinsics, settings: RenderSettings, scenes: list, backgrounds: list, seed: int):
    """Frame ``k`` of placed scenes: ``(k, stamp_ns) -> RenderedFrame``."""
    def frame(k: int, stamp: int) -> RenderedFrame:
        return render_frame(intr, scenes[k], settings, backgrounds[k], seed=_stream_seed(seed, k, 2), index=k,
                            stamp_ns=stamp)
    return frame


def _settings_dict(args: argparse.Namespace) -> dict[str, Any]:
    return {
        "size": list(args.size), "focal_px": args.focal, "distortion": [args.distortion[0], list(args.distortion[1])],
        "noise_sigma": args.noise, "blur_sigma_px": args.blur, "background": args.background,
        "encoding": args.encoding, "supersampling": args.supersampling, "seed": args.seed, "frames": args.frames,
    }


def _trajectory(args: argparse.Namespace) -> int:
    settings = _settings(args)
    intr = camera_from_args(args)
    catalogue_item(args.label)  # unknown names fail before any work
    if args.path == "orbit":
        cams = orbit(args.frames, args.distance, args.slant, args.azimuth_start, args.azimuth_span, args.distance_end)
        extra = {"path": "orbit", "distance_m": args.distance, "distance_end_m": args.distance_end,
                 "slant_deg": args.slant, "azimuth_start_deg": args.azimuth_start, "azimuth_span_deg": args.azimuth_span}
    else:
        cams = fly_by(args.frames, args.depth, args.span, args.height)
        extra = {"path": "fly-by", "depth_m": args.depth, "span_m": args.span, "height_m": args.height}
    scenes = trajectory_scenes(args.label, cams)
    backdrop = make_background(args.background, _stream_seed(args.seed, 0, 1))
    extra = {"command": "trajectory", "label": args.label, **extra}
    return _write(args, intr, settings.encoding, _placed(intr, settings, scenes, [backdrop] * args.frames, args.seed),
                  [args.label], {**_settings_dict(args), **extra})


def _write(args: argparse.Namespace, intr: Intrinsics, encoding: str, frame_at, entries: list[str],
           settings_dict: dict[str, Any]) -> int:
    """Write ``args.frames`` frames ``frame_at(k, stamp_ns)``, their ground truth and the entries' model files."""
    # The adapters (and rclpy with them) are needed only to write the bag.
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header

    from msg_adapters.bag import BagWriter
    from msg_adapters.camera_info import intrinsics_to_camera_info
    from msg_adapters.image import array_to_image

    out: Path = args.out
    (out / "models").mkdir(parents=True, exist_ok=True)
    bag_path = out / f"{args.name}.mcap"
    start_ns = int(round(args.start_time * _NS))
    truths = []
    with BagWriter(bag_path, compression=args.compression) as bag:
        for k in range(args.frames):
            stamp = frame_stamp_ns(k, args.rate, start_ns)
            frame = frame_at(k, stamp)
            truth = frame.truth if frame.truth.stamp_ns == stamp else replace(frame.truth, stamp_ns=stamp)
            header = Header(stamp=Time(sec=stamp // _NS, nanosec=stamp % _NS), frame_id=FRAME_ID)
            bag.write(IMAGE_TOPIC, array_to_image(frame.image, encoding, header), stamp)
            bag.write(CAMERA_INFO_TOPIC, intrinsics_to_camera_info(intr, header), stamp)
            truths.append(truth)
    files = 0
    for name in entries:
        for spec in model_specs(name):
            dump_model_file(spec, out / "models" / f"{spec.label}.yaml")
            files += 1
        if name in OBJECT_NAMES:
            dump_object_file(object_spec(name), out / "models" / f"{name}.yaml")
            files += 1
    document = sequence_document(args.name, truths, FRAME_ID, {"image": IMAGE_TOPIC, "camera_info": CAMERA_INFO_TOPIC},
                                 args.rate, settings_dict)
    gt_path = out / f"{args.name}.ground_truth.json"
    tmp = gt_path.with_name(gt_path.name + f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(document, indent=1) + "\n", encoding="utf-8")
    tmp.replace(gt_path)
    size_mb = bag_path.stat().st_size / 1e6
    print(f"wrote {bag_path} ({len(truths)} frames, {size_mb:.2f} MB), {gt_path.name}, "
          f"{files} model files in {out / 'models'}", file=sys.stdout)
    return 0
