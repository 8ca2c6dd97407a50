"""The ``invariant-recognition`` command line.

Each sub-command lives in its own module of this package (found at start-up,
so adding a module adds a command) and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to a
callable taking the parsed arguments and returning an exit code.  Errors of
the package's family are printed as one line on stderr with exit code 2;
anything else is a bug and keeps its traceback.  The command runs with
numpy's OpenBLAS on one thread (:func:`~invariant_recognition.threads.limit_blas_threads`, unless
``OPENBLAS_NUM_THREADS`` is set): its work is thousands of tiny matrices;
and OpenCV on one (:func:`~invariant_recognition.threads.limit_opencv_threads`, unless
``OPENCV_FOR_THREADS_NUM`` is set).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from ..threads import limit_blas_threads, limit_opencv_threads
from ..errors import InvariantRecognitionError

__all__ = ["subcommand_modules", "build_parser", "main"]


def subcommand_modules() -> list[str]:
    """Names of the sub-command modules in this package (``_private`` ones excluded)."""
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every sub-command registered."""
    parser = argparse.ArgumentParser(
        prog="invariant-recognition",
        description="Recognise objects and recover plane pose from invariant descriptors.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in subcommand_modules():
        importlib.import_module(f"{__name__}.{name}").register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``invariant-recognition`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    limit_blas_threads()
    limit_opencv_threads()
    try:
        return int(args.func(args) or 0)
    except InvariantRecognitionError as exc:
        print(f"invariant-recognition {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
