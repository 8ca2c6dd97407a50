"""The package's one error family.

Every error this package raises on purpose derives from
:class:`InvariantRecognitionError`, so callers (nodes, the CLI) can catch bad
input in one place, log the reason and carry on.  Each subclass names the kind
of input that was wrong; the message names the offending value.
"""

__all__ = [
    "InvariantRecognitionError",
    "MessageFormatError",
    "CalibrationError",
    "BagError",
    "BagCorruptError",
    "ModelFileError",
    "ModelBaseError",
    "GeometryError",
    "InputError",
]


class InvariantRecognitionError(Exception):
    """Base class of every error raised deliberately by this package."""


class InputError(InvariantRecognitionError, ValueError):
    """An argument is of the wrong shape, type or range (e.g. NaN pixels)."""


class MessageFormatError(InvariantRecognitionError, ValueError):
    """A ROS message is malformed: wrong sizes, unknown encoding, short data."""


class CalibrationError(InvariantRecognitionError, ValueError):
    """Camera calibration is missing, uncalibrated (K all zero) or unusable."""


class BagError(InvariantRecognitionError):
    """A bag cannot be opened, read or written."""


class BagCorruptError(BagError):
    """A bag is truncated or damaged; the message says where."""


class ModelFileError(InvariantRecognitionError, ValueError):
    """A model file is malformed; the message names the file and the field."""


class ModelBaseError(InvariantRecognitionError):
    """The model base refused an operation (corrupt, newer schema, read-only)."""


class GeometryError(InvariantRecognitionError, ValueError):
    """A geometric construction is degenerate (singular conic, collinear points)."""
