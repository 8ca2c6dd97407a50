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
    "DegenerateConfiguration",
    "InputError",
    "shown",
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


class DegenerateConfiguration(GeometryError):
    """A view or configuration an invariant is not defined for (a circle seen edge-on, coincident
    centres); the message says which."""


def shown(value: object, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters, for a message about a bad value of any size.

    An integer too long for ``repr`` (Python limits conversions to 4300
    digits) is described by its number of digits instead.
    """
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 1000:
        return f"an integer of about {int(value.bit_length() * 0.30103)} digits"
    try:
        text = repr(value)
    except ValueError:  # a container holding such an integer
        return f"a {type(value).__name__} too large to show"
    return text if len(text) <= limit else text[: limit - 3] + "..."
