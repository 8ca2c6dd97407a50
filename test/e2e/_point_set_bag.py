"""The bundled point-set bag ``bags/point_sets_turntable.mcap`` and its ground truth, made by the renderer.

A rigid set of :data:`POINTS` random points in the unit cube (seed
:data:`SEED`) turns on a turntable in front of a distant camera (full
perspective, close to weak perspective), :data:`FRAMES` frames at 30 Hz.
Each frame is one ``sensor_msgs/PointCloud2`` on ``/features``
(:mod:`msg_adapters.points`: ``x, y`` in pixels, ``id``): the object's
points with Gaussian noise of :data:`NOISE_PX`, track id = the point's
index, and :data:`CLUTTER` clutter features with ids never seen again, in
a shuffled order.  ``<bag>.ground_truth.json`` beside it holds the 3-D
points and, per frame, the stamp, every feature's id and exact position
(pixels; NaN-free) and which object point it is (-1 for clutter).

Regenerate (deterministic)::

    .venv/bin/python test/e2e/_point_set_bag.py bags/point_sets_turntable.mcap
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from invariant_recognition.render.point_views import turntable, view_points
from msg_adapters.bag import BagWriter
from msg_adapters.points import points_to_pointcloud2
from msg_adapters.stamps import ns_to_stamp
from std_msgs.msg import Header

TOPIC = "/features"
FRAMES = 30
POINTS = 10
CLUTTER = 2
SEED = 17
NOISE_PX = 0.3
#: Camera: 100 object units from the set's centre with a 20000 px focal length: the set spans about 200 px.
DISTANCE = 100.0
FOCAL_PX = 20000.0
START_NS = 1_700_000_000 * 10**9
PERIOD_NS = 33_333_333
FRAME_ID = "camera_optical_frame"


def frames() -> tuple[np.ndarray, list[dict[str, Any]], list[dict[str, Any]]]:
    """The 3-D points, and per frame the published features (noisy) and their ground truth (exact)."""
    rng = np.random.default_rng(SEED)
    points = rng.uniform(0, 1, (POINTS, 3))
    views = view_points(points, turntable(FRAMES, 3.0, tilt_deg=20.0), DISTANCE, focal_px=FOCAL_PX).tracks
    published, truth = [], []
    for k, exact in enumerate(views):
        clutter = rng.uniform(220, 420, (CLUTTER, 2))
        ids = np.concatenate([np.arange(POINTS), 1000 + CLUTTER * k + np.arange(CLUTTER)])
        positions = np.concatenate([exact, clutter])
        noisy = positions + np.concatenate([rng.normal(scale=NOISE_PX, size=exact.shape), np.zeros_like(clutter)])
        order = rng.permutation(len(ids))
        stamp = START_NS + k * PERIOD_NS
        published.append({"stamp_ns": stamp, "ids": ids[order], "positions": noisy[order]})
        truth.append({"stamp_ns": stamp, "ids": ids[order].tolist(), "positions": positions[order].tolist(),
                      "object_point": [int(i) if i < POINTS else -1 for i in ids[order]]})
    return points, published, truth


def write(path: Path) -> Path:
    """Write the bag at ``path`` and its ground truth beside it."""
    points, published, truth = frames()
    with BagWriter(path) as bag:
        bag.add_topic(TOPIC, "sensor_msgs/msg/PointCloud2")
        for frame in published:
            header = Header(stamp=ns_to_stamp(frame["stamp_ns"]), frame_id=FRAME_ID)
            bag.write(TOPIC, points_to_pointcloud2(header, frame["ids"], frame["positions"]), frame["stamp_ns"])
    document = {"version": 1, "topic": TOPIC, "points": points.tolist(), "noise_px": NOISE_PX,
                "distance": DISTANCE, "focal_px": FOCAL_PX, "frames": truth}
    truth_path(path).write_text(json.dumps(document, indent=1) + "\n")
    return path


def truth_path(bag: Path) -> Path:
    return bag.with_suffix("").with_suffix(".ground_truth.json")


if __name__ == "__main__":
    sys.exit(0 if write(Path(sys.argv[1])) else 1)
