"""Damaged clouds, as the recognizer and the descriptor node read them: a MessageFormatError or a clean result.

Valid ``conics``, ``descriptors`` and ``edges`` clouds of a rendered frame
are damaged in the ways a foreign or broken publisher damages them (bytes
overwritten, a field dropped, renamed, retyped, moved or given another
count, steps and widths changed, data cut, byte order flipped, extreme
values written), and each is read and used as the nodes use it: parsed,
described and recognised against a model base.  Anything raised must be
one of the package's own errors, whose message names what is wrong; a
numpy or Python error would reach the node as an internal error.
"""

from __future__ import annotations

import copy
import random
import sys
from pathlib import Path

import numpy as np
import pytest
from sensor_msgs.msg import PointCloud2

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "nodes"))
from _node_rig import INTRINSICS, frames, header, model_base_file  # noqa: E402

from invariant_recognition.detection.detector import detect_conics  # noqa: E402
from invariant_recognition.errors import InvariantRecognitionError  # noqa: E402
from invariant_recognition.frame import describe, recognize  # noqa: E402
from invariant_recognition.modelbase import ModelBase  # noqa: E402
from msg_adapters.conics import (  # noqa: E402
    conics_to_pointcloud2, edgels_to_pointcloud2, pointcloud2_to_conics, pointcloud2_to_edgel_rows,
)
from msg_adapters.descriptors import descriptors_to_pointcloud2, pointcloud2_to_descriptors  # noqa: E402

DAMAGE = ("overwrite", "drop_field", "datatype", "offset", "point_step", "width", "truncate", "byte_order", "count",
          "name", "extreme")


def _damaged(msg: PointCloud2, how: str, rng: random.Random) -> PointCloud2:
    m = copy.deepcopy(msg)
    data = bytearray(m.data)
    fields = list(m.fields)
    if how == "overwrite" and data:
        for _ in range(rng.randint(1, 20)):
            data[rng.randrange(len(data))] = rng.randrange(256)
    elif how == "drop_field":
        fields.pop(rng.randrange(len(fields)))
    elif how == "datatype":
        fields[rng.randrange(len(fields))].datatype = rng.randint(0, 9)
    elif how == "offset":
        fields[rng.randrange(len(fields))].offset = rng.randint(0, m.point_step + 8)
    elif how == "point_step":
        m.point_step = max(0, m.point_step + rng.choice([-8, -4, -1, 1, 4, 8]))
    elif how == "width":
        m.width = max(0, m.width + rng.choice([-2, -1, 1, 2, 1000]))
    elif how == "truncate" and data:
        data = data[: rng.randrange(len(data))]
    elif how == "byte_order":
        m.is_bigendian = not m.is_bigendian
    elif how == "count":
        fields[rng.randrange(len(fields))].count = rng.choice([0, 2, 3, 100])
    elif how == "name":
        fields[rng.randrange(len(fields))].name = rng.choice(["", "x", "zz", fields[0].name])
    elif how == "extreme" and len(data) >= 8:
        words = np.frombuffer(bytes(data[: len(data) // 8 * 8]), np.float64).copy()
        words[rng.randrange(len(words))] = rng.choice([np.nan, np.inf, -np.inf, 1e308, -1e308, 5e-324])
        data[: len(words) * 8] = words.tobytes()
    m.fields = fields
    m.data = bytes(data)
    return m


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    shown = frames(1, seed=11)[0]
    found = detect_conics(shown.image, INTRINSICS)
    descriptors = describe(found.conics)
    h = header(shown.stamp_ns)
    clouds = {"conics": conics_to_pointcloud2(h, found.conics), "descriptors": descriptors_to_pointcloud2(h, descriptors),
              "edges": edgels_to_pointcloud2(h, found.edges)}
    base = ModelBase.open(model_base_file(tmp_path_factory.mktemp("models") / "models.sqlite"))
    yield found, descriptors, clouds, base
    base.close()


def _use(stream: str, msg: PointCloud2, found, descriptors, base) -> None:
    if stream == "conics":
        conics = pointcloud2_to_conics(msg)
        recognize(describe(conics), conics, base, INTRINSICS, found.edges)
    elif stream == "descriptors":
        recognize(pointcloud2_to_descriptors(msg), found.conics, base, INTRINSICS, found.edges)
    else:
        edgels = pointcloud2_to_edgel_rows(msg).edgels((INTRINSICS.height, INTRINSICS.width))
        recognize(descriptors, found.conics, base, INTRINSICS, edgels)


@pytest.mark.parametrize("stream", ["conics", "descriptors", "edges"])
def test_every_damage_gives_a_reason_or_a_result(frame, stream: str) -> None:
    found, descriptors, clouds, base = frame
    rng = random.Random(stream)
    foreign = []
    with np.errstate(all="ignore"):  # extreme values overflow on the way, which is allowed
        for k in range(110):
            how = DAMAGE[k % len(DAMAGE)]
            try:
                _use(stream, _damaged(clouds[stream], how, rng), found, descriptors, base)
            except InvariantRecognitionError:
                pass
            except Exception as exc:  # noqa: BLE001 - what the test looks for
                foreign.append(f"{how}: {type(exc).__name__}: {exc}")
    assert not foreign, foreign[:5]
