"""``invariant-recognition models add|remove|list|show|export``: manage a model base.

Every command takes ``--db PATH``, the SQLite model-base file.  ``add``
creates it if needed and reads every model file (and acquires every model
from images) before it writes anything, then stores them all in one
transaction, so a bad file (or a label already present, unless
``--replace``) leaves the database exactly as it was.  Model files may be
of any kind: conic models, point sets and 3-D objects (``kind: object``);
an object whose face labels no conic model of the base has is stored, and
``add`` and ``list`` say which labels it lacks.

Acquisition from images (:mod:`invariant_recognition.modelbase.acquisition`)::

    models add --db DB --label NAME --image view.png [--image more.png ...]
        [--camera-info calib.yaml | --fx FX --fy FY --cx CX --cy CY]
        [--calibration-circle RADIUS_MM | --calibration-model target.yaml]
        [--region X0,Y0,X1,Y1] [--min-tolerance REL]

Without a calibration target the model is in image pixels (recognition
only, no metric pose); with a target and the intrinsics its conics are
metric (target units).  Images are read with OpenCV (colour is converted to
grey).  ``--camera-info`` reads a ROS camera calibration YAML
(``image_width``, ``image_height``, ``camera_matrix``, ``distortion_model``,
``distortion_coefficients``, as written by camera_calibration); ``--fx ..
--cy`` give a pinhole camera without distortion, in pixels, for images of
the size of the first one.  The
other commands open the base read-only, except ``remove``.  Models are named
by id (digits) or label (anything else; ``--by-label`` for labels made of
digits).  Exit codes: 0 done, 2 a package error (the message says which file
and field).
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from ..camera import DISTORTION_MODELS, Intrinsics
from ..conic import matrix_to_ellipse
from ..errors import CalibrationError, GeometryError, InputError, ModelBaseError
from ..model_file import dump_model_file, load_any_model_file, load_model_file, model_to_mapping
from ..objects.geometry import INVARIANT_NAMES
from ..objects.model_file import ObjectSpec, dump_object_file, object_to_mapping
from ..shape.model_file import PointSetSpec, dump_point_set_file, point_set_to_mapping
from ..yaml_text import load_yaml
from ..modelbase import DEFAULT_RELATIVE_TOLERANCE, Model, ModelBase, ModelSummary, model_from_spec, model_to_spec
from ..modelbase.acquisition import (
    DEFAULT_MIN_RELATIVE_TOLERANCE,
    AcquisitionParams,
    CalibrationCircle,
    CalibrationConics,
    CalibrationTarget,
    acquire_model,
)

__all__ = ["register", "format_list", "format_model", "format_point_set", "format_object"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``models`` and its sub-commands."""
    parser = subparsers.add_parser("models", help="add, remove, list, show and export models of a model base",
                                   description="Manage the model base (SQLite file) used for recognition.")
    commands = parser.add_subparsers(dest="models_command", metavar="MODELS_COMMAND", required=True)

    def command(name: str, help_text: str, func) -> argparse.ArgumentParser:
        sub = commands.add_parser(name, help=help_text, description=help_text)
        sub.add_argument("--db", type=Path, required=True, metavar="PATH", help="model base (SQLite file)")
        sub.set_defaults(func=func)
        return sub

    add = command("add", "add models from model files (YAML) or acquire one from images, all or none", _add)
    add.add_argument("files", nargs="*", type=Path, metavar="FILE.yaml", help="model files")
    add.add_argument("--replace", action="store_true", help="replace models whose label is already stored")
    add.add_argument("--tolerance", type=float, default=DEFAULT_RELATIVE_TOLERANCE, metavar="REL",
                     help="base relative tolerance (one sigma) of the model files' pair invariants "
                          f"(default {DEFAULT_RELATIVE_TOLERANCE:g}, i.e. {100 * DEFAULT_RELATIVE_TOLERANCE:g} %%)")
    acq = add.add_argument_group("acquisition from images")
    acq.add_argument("--label", help="label of the model acquired from --image")
    acq.add_argument("--image", action="append", type=Path, default=[], metavar="IMAGE",
                     help="image of the object (repeat for several views: tolerances from their spread)")
    acq.add_argument("--camera-info", type=Path, metavar="CALIB.yaml", help="ROS camera calibration YAML")
    for name in ("fx", "fy", "cx", "cy"):
        acq.add_argument(f"--{name}", type=float, metavar="PX", help=f"camera matrix {name}, pixels")
    target = acq.add_mutually_exclusive_group()
    target.add_argument("--calibration-circle", type=float, metavar="RADIUS_MM",
                        help="radius (mm) of a calibration circle on the object's plane, with a second circle "
                             "concentric with it (a ring)")
    target.add_argument("--calibration-model", type=Path, metavar="TARGET.yaml",
                        help="model file of known calibration conics on the object's plane")
    acq.add_argument("--region", metavar="X0,Y0,X1,Y1",
                     help="pixel rectangle holding the object's conic centres (the target lies outside it)")
    acq.add_argument("--min-tolerance", type=float, default=DEFAULT_MIN_RELATIVE_TOLERANCE, metavar="REL",
                     help="least relative tolerance (one sigma) of the acquired invariants "
                          f"(default {DEFAULT_MIN_RELATIVE_TOLERANCE:g})")

    remove = command("remove", "remove models by id or label, all or none", _remove)
    remove.add_argument("keys", nargs="+", metavar="MODEL", help="model id or label")
    remove.add_argument("--by-label", action="store_true", help="treat every MODEL as a label")

    listing = command("list", "print a table of the stored models", _list)
    listing.add_argument("--json", action="store_true", help="one JSON object per model instead of a table")

    show = command("show", "print one model: its conics and pair invariants with tolerances (an object: its faces "
                           "and their Euclidean invariants)", _show)
    show.add_argument("key", metavar="MODEL", help="model id or label")
    show.add_argument("--by-label", action="store_true", help="treat MODEL as a label")
    show.add_argument("--json", action="store_true", help="print JSON instead of tables")

    export = command("export", "write one model back to a model file (YAML)", _export)
    export.add_argument("key", metavar="MODEL", help="model id or label")
    export.add_argument("--by-label", action="store_true", help="treat MODEL as a label")
    export.add_argument("--out", required=True, metavar="FILE.yaml", help="file to write ('-' for stdout)")
    export.add_argument("--form", choices=("ellipse", "matrix"), default="ellipse",
                        help="write conics as ellipse parameters (default) or matrices")


# --- commands ---------------------------------------------------------------------


def _add(args: argparse.Namespace) -> int:
    # Read and check every file, and acquire from the images, before touching the database.
    acquired = _acquire(args)
    if not args.files and acquired is None:
        raise InputError("give model files or --label NAME --image IMAGE")
    records: list[Model | PointSetSpec | ObjectSpec] = []
    for path in args.files:
        spec = load_any_model_file(path)
        records.append(spec if isinstance(spec, (PointSetSpec, ObjectSpec))
                       else model_from_spec(spec, tolerance=args.tolerance))
    if acquired is not None:
        records.append(acquired)
    labels = [m.label for m in records]
    for label in labels:
        if labels.count(label) > 1:
            files = [str(_source(m)) for m in records if m.label == label]
            raise ModelBaseError(f"label {label!r} is given by more than one file: {', '.join(files)}")
    with ModelBase.open(args.db, writable=True) as base:
        ids = base.add_many(records, replace=args.replace)
        missing = {m.label: base.missing_face_labels(m) for m in records if isinstance(m, ObjectSpec)}
    for model_id, model in zip(ids, records):
        if isinstance(model, PointSetSpec):
            print(f"added {model_id} {model.label} (point set: {len(model.b)} points) from {model.source}")
            continue
        if isinstance(model, ObjectSpec):
            faces = len(model.faces)
            print(f"added {model_id} {model.label} (object: {faces} faces, {faces * (faces - 1) // 2} pairs)"
                  f" from {model.source}")
            if missing[model.label]:
                print(f"warning: {_lacks(model.label, missing[model.label])}", file=sys.stderr)
            continue
        frame = "" if model.provenance.file else f", frame {model.frame}"
        print(f"added {model_id} {model.label} ({len(model.conics)} conics, {len(model.pairs)} pairs{frame})"
              f" from {_source(model)}")
    return 0


def _lacks(label: str, missing: Sequence[str]) -> str:
    return (f"object {label!r}: no conic model of the base has its face label(s) {', '.join(map(repr, missing))}"
            " (add them to recognise it)")


def _source(model: Model | PointSetSpec | ObjectSpec) -> str | None:
    if isinstance(model, (PointSetSpec, ObjectSpec)):
        return model.source
    return model.provenance.file if model.provenance.file else model.provenance.image


def _acquire(args: argparse.Namespace) -> Model | None:
    """The model acquired from ``--image`` (None when no image is given)."""
    if not args.image:
        for option in ("label", "camera_info", "calibration_circle", "calibration_model", "region"):
            if getattr(args, option) is not None:
                raise InputError(f"--{option.replace('_', '-')} needs --image")
        return None
    if not args.label:
        raise InputError("--image needs --label NAME for the acquired model")
    images = [_read_image(path) for path in args.image]
    intrinsics = _intrinsics(args, images[0].shape)
    target: CalibrationTarget | None = None
    if args.calibration_circle is not None:
        target = CalibrationCircle(args.calibration_circle, "mm")
    elif args.calibration_model is not None:
        target = CalibrationConics(load_model_file(args.calibration_model))
    params = AcquisitionParams(region=_region(args.region), min_relative_tolerance=args.min_tolerance)
    return acquire_model(args.label, images, intrinsics=intrinsics, target=target, params=params,
                         names=[str(p) for p in args.image])


def _read_image(path: Path) -> np.ndarray:
    """A grey image from a file (colour converted with OpenCV's BGR weights)."""
    if not path.is_file():
        raise InputError(f"{path}: no such image file")
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputError(f"{path}: not an image OpenCV can read")
    if image.ndim == 3 and image.shape[2] in (3, 4):
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    return image


def _intrinsics(args: argparse.Namespace, shape: tuple[int, ...]) -> Intrinsics | None:
    given = {name: getattr(args, name) for name in ("fx", "fy", "cx", "cy") if getattr(args, name) is not None}
    if args.camera_info is not None:
        if given:
            raise InputError("give either --camera-info or --fx/--fy/--cx/--cy, not both")
        return _camera_yaml(args.camera_info)
    if not given:
        return None
    if len(given) != 4:
        missing = [f"--{n}" for n in ("fx", "fy", "cx", "cy") if n not in given]
        raise InputError(f"--fx, --fy, --cx and --cy go together; missing {', '.join(missing)}")
    K = np.array([[args.fx, 0.0, args.cx], [0.0, args.fy, args.cy], [0.0, 0.0, 1.0]])
    return Intrinsics(int(shape[1]), int(shape[0]), K)


def _camera_yaml(path: Path) -> Intrinsics:
    """Intrinsics from a ROS camera calibration YAML file (module docstring)."""
    try:
        data = load_yaml(path.read_text(), lambda reason: CalibrationError(f"{path}: not YAML: {reason}"))
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read camera info: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise CalibrationError(f"{path}: not YAML (not UTF-8 text)") from None
    if not isinstance(data, dict):
        raise CalibrationError(f"{path}: camera info must be a mapping, got {type(data).__name__}")
    try:
        width, height = int(data["image_width"]), int(data["image_height"])
        K = np.array(data["camera_matrix"]["data"], dtype=float).reshape(3, 3)
        D = np.array((data.get("distortion_coefficients") or {}).get("data") or [], dtype=float)
    except KeyError as exc:
        raise CalibrationError(f"{path}: camera info lacks {exc.args[0]!r}") from None
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{path}: malformed camera info: {exc}") from None
    model = data.get("distortion_model") or "plumb_bob"
    if model not in DISTORTION_MODELS:
        raise CalibrationError(f"{path}: distortion_model must be one of {', '.join(DISTORTION_MODELS)}, got {model!r}")
    try:
        return Intrinsics(width, height, K, D, model)
    except CalibrationError as exc:
        raise CalibrationError(f"{path}: {exc}") from None


def _region(text: str | None) -> tuple[float, float, float, float] | None:
    if text is None:
        return None
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 4:
        raise InputError(f"--region must be X0,Y0,X1,Y1 in pixels, got {text!r}")
    return values


def _remove(args: argparse.Namespace) -> int:
    keys = [_key(k, args.by_label) for k in args.keys]
    with ModelBase.open(args.db, writable=True) as base:
        labels = [_label(base, k) for k in keys]
        ids = base.remove_many(keys)
    for model_id, label in zip(ids, labels):
        print(f"removed {model_id} {label}")
    return 0


def _list(args: argparse.Namespace) -> int:
    with ModelBase.open(args.db) as base:
        rows = base.summaries()
    if args.json:
        for s in rows:
            print(json.dumps(s.__dict__))
    else:
        print(format_list(rows))
    for s in rows:
        if s.missing_labels:
            print(f"warning: {_lacks(s.label, s.missing_labels)}", file=sys.stderr)
    return 0


def _label(base: ModelBase, key: int | str) -> str:
    kind = base.kind(key)
    if kind == "point_set":
        return base.get_point_set(key)[1].label
    if kind == "object":
        return base.get_object(key)[1].label
    return base.get(key).label


def _show(args: argparse.Namespace) -> int:
    key = _key(args.key, args.by_label)
    with ModelBase.open(args.db) as base:
        if base.kind(key) == "point_set":
            model_id, spec = base.get_point_set(key)
            print(json.dumps({"model_id": model_id, **point_set_to_mapping(spec)}, indent=2) if args.json
                  else format_point_set(model_id, spec))
            return 0
        if base.kind(key) == "object":
            model_id, obj = base.get_object(key)
            print(json.dumps(_object_json(model_id, obj), indent=2) if args.json else format_object(model_id, obj))
            return 0
        model = base.get(key)
    if args.json:
        print(json.dumps(_model_json(model), indent=2))
    else:
        print(format_model(model))
    return 0


def _export(args: argparse.Namespace) -> int:
    key = _key(args.key, args.by_label)
    record: Any
    model_id: int | None
    dump: Callable[[Any, str], None]
    with ModelBase.open(args.db) as base:
        kind = base.kind(key)
        if kind == "point_set":
            model_id, record = base.get_point_set(key)
            mapping, dump = point_set_to_mapping(record), dump_point_set_file
        elif kind == "object":
            model_id, record = base.get_object(key)
            mapping, dump = object_to_mapping(record), dump_object_file
        else:
            model = base.get(key)
            model_id, record = model.model_id, model_to_spec(model)
            mapping = model_to_mapping(record, args.form)
            dump = functools.partial(dump_model_file, form=args.form)
    if args.out == "-":
        sys.stdout.write(yaml.safe_dump(mapping, sort_keys=False, default_flow_style=None))
    else:
        dump(record, args.out)
        print(f"exported {model_id} {record.label} to {args.out}")
    return 0


# --- formatting -------------------------------------------------------------------


def format_list(rows: Sequence[ModelSummary]) -> str:
    """A fixed-width table of :class:`~invariant_recognition.modelbase.ModelSummary` rows."""
    header = ("ID", "LABEL", "KIND", "UNITS", "FRAME", "CONICS", "PAIRS", "POINTS", "FACES", "TOLERANCE", "CREATED",
              "SOURCE")
    table = [header] + [
        (str(s.model_id), s.label, s.kind, s.units, s.frame, str(s.conics), str(s.pairs), str(s.points), str(s.faces),
         s.tolerance, s.created, s.source_file or s.source_image or "-")
        for s in rows
    ]
    return _table(table) + f"\n{len(rows)} model(s)"


def format_model(model: Model) -> str:
    """One model as text: provenance, conics as ellipses, pair invariants with tolerances."""
    p = model.provenance
    lines = [
        f"model {model.model_id}: {model.label}",
        f"  units {model.units}, frame {model.frame}" + ("" if model.is_metric else " (uncalibrated: no metric pose)"),
        f"  created {p.created}, tolerance {p.tolerance}",
        f"  file {p.file or '-'}, image {p.image or '-'}",
        "",
        "conics (centre, semi-axes, angle of the first axis from +X):",
    ]
    conics: list[tuple[str, ...]] = [("#", "CX", "CY", "A", "B", "THETA_DEG")]
    for k, c in enumerate(model.conics):
        try:
            e = matrix_to_ellipse(c)
            conics.append((str(k), *(f"{v + 0.0:.6g}" for v in (e.cx, e.cy, e.a, e.b, math.degrees(e.theta)))))
        except GeometryError as exc:
            conics.append((str(k), f"not an ellipse: {exc}", "", "", "", ""))
    lines.append(_table(conics))
    lines += ["", "pair invariants, I1 = Tr(Ci^-1 Cj), I2 = Tr(Cj^-1 Ci) (det C = 1), S1 = I1 + I2, S2 = I1 I2:"]
    pairs: list[tuple[str, ...]] = [("I", "J", "I1", "SIGMA_I1", "I2", "SIGMA_I2", "S1", "S2")]
    for q in model.pairs:
        pairs.append((str(q.i), str(q.j), *(f"{v:.8g}" for v in (q.i1, q.sigma1, q.i2, q.sigma2, q.s1, q.s2))))
    lines.append(_table(pairs))
    return "\n".join(lines)


def format_point_set(model_id: int, spec: PointSetSpec) -> str:
    """One point-set model as text: its basis, B and every point's affine coordinates."""
    basis = ", ".join(f"{name} {int(spec.basis[k])}" for k, name in enumerate(("origin", "i", "j", "k")))
    lines = [f"model {model_id}: {spec.label} (point set, {spec.projection})", f"  units {spec.units}; basis {basis}",
             f"  rigidity residual {spec.residual_px:.4g} px over {spec.views} views", f"  file {spec.source or '-'}", "",
             "B (inverse Gramian of the basis):"]
    lines.append(_table([tuple(f"{v:.8g}" for v in row) for row in spec.B]))
    lines += ["", "points (affine coordinates b in the basis, index in the tracks):"]
    points: list[tuple[str, ...]] = [("#", "TRACK", "B1", "B2", "B3")]
    points += [(str(k), str(int(t)), *(f"{v:.8g}" for v in row)) for k, (t, row) in enumerate(zip(spec.track_points, spec.b))]
    lines.append(_table(points))
    return "\n".join(lines)


def format_object(model_id: int, spec: ObjectSpec) -> str:
    """One 3-D object model as text: its faces in the object frame and the Euclidean invariants of every face pair."""
    lines = [f"model {model_id}: {spec.label} (object, {len(spec.faces)} faces)", f"  units {spec.units}",
             "  tolerances " + ", ".join(f"{name} {spec.tolerances[name]:g}" for name in INVARIANT_NAMES),
             f"  file {spec.source or '-'}", "", "faces (origin and normal in the object frame):"]
    faces: list[tuple[str, ...]] = [("#", "NAME", "CARRIES", "X", "Y", "Z", "NX", "NY", "NZ")]
    for k, face in enumerate(spec.faces):
        carries = f"label {face.label}" if face.label is not None else f"circle r={face.circle_radius:g}"
        faces.append((str(k), face.name, carries, *(f"{v + 0.0:.6g}" for v in face.position),
                      *(f"{v + 0.0:.6g}" for v in face.normal)))
    lines.append(_table(faces))
    lines += ["", "face pair invariants (degrees; lengths in the object's units; '-' where not defined):"]
    names = list(INVARIANT_NAMES)
    pairs: list[tuple[str, ...]] = [("I", "J", *(n.upper() for n in names))]
    notes = []
    for (i, j), inv in spec.pair_invariants().items():
        pairs.append((str(i), str(j), *(f"{inv.values[n]:.6g}" if n in inv.values else "-" for n in names)))
        notes += [f"  ({i}, {j}) {name}: {reason}" for name, reason in inv.degenerate.items()]
    lines.append(_table(pairs))
    if notes:
        lines += ["degenerate:", *notes]
    return "\n".join(lines)


def _object_json(model_id: int, spec: ObjectSpec) -> dict[str, Any]:
    pairs = [{"i": i, "j": j, "values": dict(inv.values), "degenerate": dict(inv.degenerate)}
             for (i, j), inv in spec.pair_invariants().items()]
    return {"model_id": model_id, **object_to_mapping(spec), "pair_invariants": pairs}


def _model_json(model: Model) -> dict[str, Any]:
    p = model.provenance
    return {
        "model_id": model.model_id, "label": model.label, "units": model.units, "frame": model.frame,
        "provenance": {"file": p.file, "image": p.image, "created": p.created, "tolerance": p.tolerance},
        "conics": [c.tolist() for c in model.conics],
        "pairs": [{"i": q.i, "j": q.j, "I1": q.i1, "I2": q.i2, "S1": q.s1, "S2": q.s2,
                   "sigma_I1": q.sigma1, "sigma_I2": q.sigma2} for q in model.pairs],
    }


def _table(rows: Sequence[Sequence[str]]) -> str:
    widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]))]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows)


def _key(text: str, by_label: bool) -> int | str:
    return int(text) if text.isdigit() and not by_label else text
