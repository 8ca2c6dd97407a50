"""Benchmark: write and read back a 300-frame 640x480 mono8 bag, against plain-file CDR I/O.

For each compression (zstd, none) it times

- write: ``BagWriter.write`` of every Image (CDR serialisation included) and ``close``
  (summary, rosbag2 metadata, fsync);
- read: ``BagReader.messages()`` and ``deserialize()`` of every message;

and, as the baseline measured in the same run, the same CDR bytes written
length-prefixed to a plain file (serialisation included, fsync) and read back
and deserialised.  Ratios are bag time / baseline time (1.0 = no overhead).
The frames are a smooth synthetic scene with sensor noise, compressible the
way camera images are (not random bytes).  Run:
``.venv/bin/python bench/bench_bag_io.py [--frames N] [--repeat R]``.
"""

from __future__ import annotations

import argparse
import os
import struct
import sys
import tempfile
from pathlib import Path

from _common import HEIGHT, WIDTH, JsonReport, add_json_option, best_seconds

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

from msg_adapters.bag import BagReader, BagWriter  # noqa: E402

TOPIC = "/camera/image_raw"


def make_frames(n: int, seed: int = 0) -> list[Image]:
    """``n`` mono8 frames: a moving bright ellipse on a gradient, with Gaussian noise (sigma 2)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float32)
    frames = []
    for i in range(n):
        cx, cy = 320 + 150 * np.cos(i / 20), 240 + 100 * np.sin(i / 20)
        scene = 60 + 0.15 * x + 0.1 * y + 120 * (((x - cx) / 90) ** 2 + ((y - cy) / 50) ** 2 < 1)
        pixels = np.clip(scene + rng.normal(0, 2, scene.shape), 0, 255).astype(np.uint8)
        msg = Image(height=HEIGHT, width=WIDTH, encoding="mono8", is_bigendian=0, step=WIDTH, data=pixels.tobytes())
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(1_700_000_000_000_000_000 + i * 33_333_333, 10**9)
        msg.header.frame_id = "camera_optical_frame"
        frames.append(msg)
    return frames


def _stamp(i: int) -> int:
    return 1_700_000_000_000_000_000 + i * 33_333_333


def baseline_write(path: Path, frames: list[Image]) -> None:
    with open(path, "wb") as stream:
        for i, msg in enumerate(frames):
            data = serialize_message(msg)
            stream.write(struct.pack("<QI", _stamp(i), len(data)))
            stream.write(data)
        stream.flush()
        os.fsync(stream.fileno())


def baseline_read(path: Path) -> int:
    count = 0
    with open(path, "rb") as stream:
        while head := stream.read(12):
            _, size = struct.unpack("<QI", head)
            deserialize_message(stream.read(size), Image)
            count += 1
    return count


def bag_write(path: Path, frames: list[Image], compression: str) -> None:
    with BagWriter(path, compression=compression) as bag:
        for i, msg in enumerate(frames):
            bag.write(TOPIC, msg, _stamp(i))


def bag_read(path: Path) -> int:
    count = 0
    for record in BagReader(path).messages():
        record.deserialize()
        count += 1
    return count


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--repeat", type=int, default=3, help="runs per measurement; the best is kept")
    add_json_option(parser)
    args = parser.parse_args(argv)
    report = JsonReport.start(__file__, args)
    frames = make_frames(args.frames)
    raw_mb = args.frames * WIDTH * HEIGHT / 1e6
    with tempfile.TemporaryDirectory(prefix="bench_bag_io_") as tmp:
        tmp_dir = Path(tmp)
        plain = tmp_dir / "frames.cdr"
        base_w = best_seconds(lambda: baseline_write(plain, frames), args.repeat)
        base_r = best_seconds(lambda: baseline_read(plain), args.repeat)
        print(f"{args.frames} frames {WIDTH}x{HEIGHT} mono8 ({raw_mb:.1f} MB of pixels), best of {args.repeat}")
        print(f"{'method':<22}{'write s':>9}{'read s':>9}{'size MB':>9}{'write x':>9}{'read x':>9}")
        plain_mb = plain.stat().st_size / 1e6
        results: dict = {"frames": args.frames, "repeat": args.repeat, "pixels_mb": raw_mb,
                         "baseline": {"write_s": base_w, "read_s": base_r, "size_mb": plain_mb}}
        print(f"{'baseline plain CDR':<22}{base_w:>9.3f}{base_r:>9.3f}{plain_mb:>9.1f}"
              f"{1.0:>9.2f}{1.0:>9.2f}")
        for compression in ("none", "zstd"):
            path = tmp_dir / f"bag_{compression}.mcap"
            write_s = best_seconds(lambda: bag_write(path, frames, compression), args.repeat)
            assert bag_read(path) == args.frames
            read_s = best_seconds(lambda: bag_read(path), args.repeat)
            size_mb = path.stat().st_size / 1e6
            results[f"bag_{compression}"] = {"write_s": write_s, "read_s": read_s, "size_mb": size_mb,
                                             "write_ratio": write_s / base_w, "read_ratio": read_s / base_r}
            print(f"{'bag ' + compression:<22}{write_s:>9.3f}{read_s:>9.3f}{size_mb:>9.1f}"
                  f"{write_s / base_w:>9.2f}{read_s / base_r:>9.2f}")
    report.write(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
