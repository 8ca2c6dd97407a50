"""``invariant-recognition shape acquire|score``: point-set models from feature tracks (Weinshall §4).

Tracks files are ``.npz`` with an array ``tracks`` of shape
``(frames, points, 2)``, pixels, NaN where a point is unseen::

    shape acquire TRACKS.npz --out M.yaml [--label NAME] [--basis O,I,J,K] [--frames A:B]
        [--projection weak_perspective|orthographic]
    shape score M.yaml TRACKS.npz

``acquire`` learns ``B`` and ``b`` with the linear algorithm (the basis is
chosen when not given) and writes a point-set model file; it prints the
basis, the views used and the rigidity residual.  ``score`` prints one JSON
line per frame: ``{"frame": F, "f_B": v, "f_b": v, "points": n}`` (``null``
where a basis point, or every other point, is unseen).  Exit codes: 0 done,
2 a package error.
"""

from __future__ import annotations

import argparse
import json
import math
import zipfile
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..shape.acquire import acquire_point_set, score_point_set
from ..shape.model_file import dump_point_set_file, load_point_set_file
from ..shape.rigid import PROJECTIONS

__all__ = ["register", "load_tracks"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``shape`` and its sub-commands."""
    parser = subparsers.add_parser("shape", help="acquire and score point-set models from feature tracks",
                                   description="Invariant shape of 3-D point sets from tracked image features.")
    commands = parser.add_subparsers(dest="shape_command", metavar="SHAPE_COMMAND", required=True)
    acquire = commands.add_parser("acquire", help="learn a point-set model (B and b) from a tracks file")
    acquire.add_argument("tracks", type=Path, metavar="TRACKS.npz", help="tracks file: array 'tracks' (frames, points, 2)")
    acquire.add_argument("--out", type=Path, required=True, metavar="M.yaml", help="point-set model file to write")
    acquire.add_argument("--label", help="the model's label (default: the tracks file's name)")
    acquire.add_argument("--basis", metavar="O,I,J,K", help="origin and basis points (default: chosen from the tracks)")
    acquire.add_argument("--frames", metavar="A:B", help="learn from frames A to B-1 only (Python slice)")
    acquire.add_argument("--projection", choices=tuple(PROJECTIONS), default="weak_perspective",
                         help="camera model (default weak_perspective: B up to scale)")
    acquire.set_defaults(func=_acquire)
    score = commands.add_parser("score", help="f_B and f_b of a model on every frame of a tracks file")
    score.add_argument("model", type=Path, metavar="M.yaml", help="point-set model file")
    score.add_argument("tracks", type=Path, metavar="TRACKS.npz", help="tracks file numbered like the model's")
    score.set_defaults(func=_score)


def load_tracks(path: Path) -> np.ndarray:
    """The ``tracks`` array of an ``.npz`` file; InputError when it cannot be read or has none."""
    try:
        with np.load(path, allow_pickle=False) as data:
            if "tracks" not in data.files:
                raise InputError(f"{path}: no array 'tracks' (it holds {', '.join(data.files) or 'nothing'})")
            return np.asarray(data["tracks"])
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise InputError(f"{path}: not a readable .npz file: {exc}") from None


def _frames(text: str | None) -> slice | None:
    if text is None:
        return None
    parts = text.split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        return slice(*(int(p) if p else None for p in parts))
    except ValueError:
        raise InputError(f"--frames must be A:B (integers, either may be empty), got {text!r}") from None


def _basis(text: str | None) -> list[int] | None:
    if text is None:
        return None
    try:
        return [int(v) for v in text.split(",")]
    except ValueError:
        raise InputError(f"--basis must be four comma-separated point indices, got {text!r}") from None


def _acquire(args: argparse.Namespace) -> int:
    tracks = load_tracks(args.tracks)
    label = args.label if args.label is not None else args.tracks.stem
    spec = acquire_point_set(tracks, label, _basis(args.basis), projection=args.projection, frames=_frames(args.frames))
    dump_point_set_file(spec, args.out)
    basis = [int(spec.track_points[p]) for p in spec.basis]
    print(f"{args.out}: {spec.label}: basis {basis} (track indices), {len(spec.b)} points, {spec.views} views, "
          f"rigidity residual {spec.residual_px:.3g} px")
    return 0


def _score(args: argparse.Namespace) -> int:
    spec = load_point_set_file(args.model)
    for view in score_point_set(spec, load_tracks(args.tracks)):
        print(json.dumps({"frame": view.frame, "f_B": _number(view.f_B), "f_b": _number(view.f_b),
                          "points": view.points}))
    return 0


def _number(value: float) -> float | None:
    return None if math.isnan(value) else value
