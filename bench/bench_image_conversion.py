"""Per-frame cost of the Image adapters on 640x480 frames, against plain numpy.

Times :func:`msg_adapters.image.image_to_array` on mono8, bgr8, bgr8 with
padded rows and big-endian mono16 messages, and
:func:`msg_adapters.image.array_to_image` on mono8 and bgr8 arrays.  Each is
compared with ``np.frombuffer(msg.data, np.uint8).reshape(...)`` on the same
message, measured in the same run (the cost of a bare view: the floor for a
zero-copy conversion).  ``array_to_image`` must copy the pixels, so it is
also shown against ``ndarray.tobytes()`` of the same array (one memcpy).

Prints one line per case: µs/frame (best of ``--repeat`` runs of
``--number`` calls) and the ratio to the baseline.  Run:
``.venv/bin/python bench/bench_image_conversion.py``.
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable

from _common import HEIGHT, WIDTH, JsonReport, add_json_option, best_seconds

import numpy as np
from msg_adapters.image import array_to_image, image_to_array

__all__ = ["main"]


def _best_us(call: Callable[[], object], number: int, repeat: int) -> float:
    """Best time of one call in microseconds."""
    return best_seconds(call, repeat, number) * 1e6


def _messages() -> dict[str, tuple[object, tuple[int, ...]]]:
    """The benchmark messages and the shape the baseline reshapes their bytes to."""
    rng = np.random.default_rng(0)
    mono8 = rng.integers(0, 256, (HEIGHT, WIDTH), dtype=np.uint8)
    bgr8 = rng.integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)
    mono16 = rng.integers(0, 65536, (HEIGHT, WIDTH), dtype=np.uint16)
    padded = array_to_image(np.zeros((HEIGHT, WIDTH + 16, 3), np.uint8), "bgr8")
    padded.width = WIDTH  # same bytes, now 48 bytes of padding per row
    big = array_to_image(mono16.astype(">u2").view(np.uint16), "mono16")
    big.is_bigendian = 1
    return {
        "mono8": (array_to_image(mono8, "mono8"), (HEIGHT, WIDTH)),
        "bgr8": (array_to_image(bgr8, "bgr8"), (HEIGHT, WIDTH, 3)),
        "bgr8 padded rows": (padded, (HEIGHT, padded.step)),
        "mono16 big-endian": (big, (HEIGHT, 2 * WIDTH)),
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its table; returns 0."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--number", type=int, default=200, help="calls per timing run")
    parser.add_argument("--repeat", type=int, default=7, help="timing runs; the best is reported")
    add_json_option(parser)
    args = parser.parse_args(argv)
    report = JsonReport.start(__file__, args)
    results: dict = {"number": args.number, "repeat": args.repeat, "cases": {}}
    n, r = args.number, args.repeat

    print(f"{HEIGHT}x{WIDTH} frames, best of {r} x {n} calls, µs/frame")
    print(f"{'case':<34}{'µs':>10}{'baseline µs':>14}{'ratio':>9}")
    for name, (msg, shape) in _messages().items():
        baseline = _best_us(lambda: np.frombuffer(msg.data, np.uint8).reshape(shape), n, r)
        cost = _best_us(lambda: image_to_array(msg), n, r)
        results["cases"][f"image_to_array {name}"] = {"us": cost, "baseline_us": baseline, "ratio": cost / baseline}
        print(f"{'image_to_array ' + name:<34}{cost:>10.2f}{baseline:>14.2f}{cost / baseline:>9.2f}")

    rng = np.random.default_rng(1)
    for encoding, shape in (("mono8", (HEIGHT, WIDTH)), ("bgr8", (HEIGHT, WIDTH, 3))):
        pixels = rng.integers(0, 256, shape, dtype=np.uint8)
        msg = array_to_image(pixels, encoding)
        view = _best_us(lambda: np.frombuffer(msg.data, np.uint8).reshape(shape), n, r)
        memcpy = _best_us(pixels.tobytes, n, r)
        cost = _best_us(lambda: array_to_image(pixels, encoding), n, r)
        label = f"array_to_image {encoding}"
        results["cases"][label] = {"us": cost, "baseline_us": view, "ratio": cost / view,
                                   "tobytes_us": memcpy, "tobytes_ratio": cost / memcpy}
        print(f"{label:<34}{cost:>10.2f}{view:>14.2f}{cost / view:>9.2f}")
        print(f"{'  (vs tobytes memcpy)':<34}{cost:>10.2f}{memcpy:>14.2f}{cost / memcpy:>9.2f}")
    report.write(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
