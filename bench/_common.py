"""What every bench shares: the import path, the camera and render settings, timing, and ``--json``.

Importing this module puts the checkout's root (for ``invariant_recognition``
and ``msg_adapters``) and ``bench/`` (for the ``_*`` support modules and
benches that reuse each other) first on ``sys.path``, so a bench runs as
``.venv/bin/python bench/<name>.py`` from any directory.  It imports only the
standard library at load time: a bench that limits the math libraries'
threads (:func:`one_thread`) imports it before numpy.

Every bench takes ``--json OUT`` (:func:`add_json_option`) and writes one
JSON object there when it is done (:class:`JsonReport`)::

    {"bench": "bench_bag_io",                   # the script's name
     "date": "2026-12-24T00:00:00+00:00",       # ISO 8601, UTC, when the bench started
     "host": {"hostname": ..., "cpu_count": ..., "cpu_model": ..., "platform": ..., "python": ...},
     "load": {"start": [1, 5, 15 min], "end": [1, 5, 15 min]},   # os.getloadavg()
     "results": {...}}                          # the figures the bench printed

``results`` holds the same numbers the bench prints, unrounded; times in
the unit their key names (``_ms``, ``_us``, ``_s``), ratios as plain numbers,
NaN and infinities as ``null``.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import math
import os
import platform
import sys
import timeit
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

if TYPE_CHECKING:
    import numpy as np

    from invariant_recognition.camera import Intrinsics
    from invariant_recognition.render import RenderSettings

__all__ = [
    "BENCH_DIR",
    "FOCAL_PX",
    "HEIGHT",
    "JsonReport",
    "LoadAverage",
    "NOISE_SIGMA",
    "ROOT",
    "WIDTH",
    "add_json_option",
    "bag_frames",
    "best_seconds",
    "centred_camera",
    "host_description",
    "jsonable",
    "one_thread",
    "render_settings",
    "scene_camera",
]

#: The checkout's root and the benches' folder.
ROOT = Path(__file__).resolve().parents[1]
BENCH_DIR = ROOT / "bench"

for _folder in (BENCH_DIR, ROOT):
    if str(_folder) not in sys.path:
        sys.path.insert(0, str(_folder))

#: The benches' image, px: what the renderer's scene classes and the bundled bags use.
WIDTH, HEIGHT = 640, 480
#: Focal length of the scene classes' camera, px.
FOCAL_PX = 600.0
#: Sensor noise of the rendered benches, sigma in grey levels (0-255).
NOISE_SIGMA = 2.0


def one_thread() -> None:
    """One thread for OpenBLAS and OpenMP, as the executables run (unless the environment already says).

    The pipeline is single-threaded; on a shared machine OpenBLAS's thread
    pool makes each small LAPACK call slower.  Call before numpy is imported.
    """
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def scene_camera() -> Intrinsics:
    """The scene classes' camera: 640x480 px, f = 600 px, principal point (320, 240) px, no distortion."""
    from invariant_recognition.render.scene_classes import SCENE_INTRINSICS

    return SCENE_INTRINSICS


def centred_camera(scale: int = 1, focal_px: float = FOCAL_PX) -> Intrinsics:
    """A pinhole camera of ``scale`` times 640x480 px, focal length ``scale * focal_px`` px.

    The principal point is the image centre, ``((w - 1) / 2, (h - 1) / 2)``
    in pixel-centre coordinates.
    """
    import numpy as np

    from invariant_recognition.camera import Intrinsics

    width, height, f = WIDTH * scale, HEIGHT * scale, focal_px * scale
    k = np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])
    return Intrinsics(width, height, k)


def render_settings(blur_sigma_px: float = 1.0, noise_sigma: float = NOISE_SIGMA,
                    supersampling: int = 4) -> RenderSettings:
    """Render settings of the benches' frames: the scene classes' blur (px) and noise (grey levels) by default."""
    from invariant_recognition.render import RenderSettings

    return RenderSettings(supersampling=supersampling, blur_sigma_px=blur_sigma_px, noise_sigma=noise_sigma)


def best_seconds(call: Callable[[], object], repeat: int, number: int = 1) -> float:
    """Seconds of one call of ``call``: the fastest of ``repeat`` runs of ``number`` calls each.

    Other load on the machine only adds time, so the fastest run is the
    steadier figure.  Timed by :mod:`timeit` (garbage collection off while timing).
    """
    return min(timeit.repeat(call, number=number, repeat=repeat)) / number


def bag_frames(path: Path) -> list[tuple[np.ndarray, Intrinsics | None]]:
    """The grey images of a bag of the package's layout (``*image_raw`` and ``*camera_info``), each with the
    intrinsics of the camera_info of its stamp, in stamp order; images without one are left out."""
    from msg_adapters.bag import BagReader
    from msg_adapters.camera_info import camera_info_to_intrinsics
    from msg_adapters.image import message_to_gray

    images, infos = {}, {}
    for message in BagReader(path).messages():
        msg = message.deserialize()
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if message.topic.endswith("image_raw"):
            images[stamp] = message_to_gray(msg)
        elif message.topic.endswith("camera_info"):
            infos[stamp] = camera_info_to_intrinsics(msg)
    return [(images[s], infos[s]) for s in sorted(images) if s in infos]


class LoadAverage(NamedTuple):
    """``os.getloadavg()``: runnable processes averaged over 1, 5 and 15 minutes."""

    one: float
    five: float
    fifteen: float

    @classmethod
    def now(cls) -> LoadAverage:
        return cls(*os.getloadavg())


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as info:
            for line in info:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def host_description() -> dict[str, Any]:
    """The machine a bench ran on: hostname, CPU count and model, OS and Python."""
    return {
        "hostname": platform.node(),
        "cpu_count": os.cpu_count(),
        "cpu_model": _cpu_model(),
        "platform": platform.platform(),
        "python": platform.python_version(),
    }


def jsonable(value: Any) -> Any:
    """``value`` as JSON data: mappings (keys as strings), sequences, numbers (NaN and infinities as None).

    Numpy scalars and arrays, dataclasses, named tuples and paths are
    converted; anything else is refused.
    """
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Path):
        return str(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple) and hasattr(value, "_asdict"):
        return {k: jsonable(v) for k, v in value._asdict().items()}
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set, frozenset)):
        return [jsonable(v) for v in value]
    tolist = getattr(value, "tolist", None)  # numpy scalars and arrays
    if callable(tolist):
        return jsonable(tolist())
    raise TypeError(f"cannot write {type(value).__name__} {value!r} as JSON")


def add_json_option(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add ``--json OUT`` to a bench's parser; returns the parser."""
    parser.add_argument("--json", type=Path, metavar="OUT", default=None,
                        help="also write the figures to OUT as JSON: {bench, date, host, load, results} "
                             "(see bench/README.md)")
    return parser


class JsonReport:
    """One bench run's record for ``--json``: started when the bench starts, written when it is done."""

    def __init__(self, bench: str, out: Path | None) -> None:
        self.bench = bench
        self.out = out
        self.date = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        self.host = host_description()
        self.load_start = LoadAverage.now()

    @classmethod
    def start(cls, script: str, args: argparse.Namespace) -> JsonReport:
        """The record of the bench ``script`` (its ``__file__``), writing to ``args.json`` (None: nowhere)."""
        return cls(Path(script).stem, getattr(args, "json", None))

    def document(self, results: Mapping[str, Any]) -> dict[str, Any]:
        """The whole record, with the load average now as its end."""
        return {
            "bench": self.bench,
            "date": self.date,
            "host": self.host,
            "load": {"start": list(self.load_start), "end": list(LoadAverage.now())},
            "results": jsonable(results),
        }

    def write(self, results: Mapping[str, Any]) -> None:
        """Write the record with ``results`` to the ``--json`` file, if one was given."""
        if self.out is None:
            return
        text = json.dumps(self.document(results), indent=2, allow_nan=False)
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.out.write_text(text + "\n")
