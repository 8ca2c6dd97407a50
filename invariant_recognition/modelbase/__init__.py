"""The model base (Forsyth et al. §III-A "Model Matching", §III-C).

A library of planar objects, each with its conics and, for every pair of
conics, the projective pair invariants with their tolerances; stored in one
SQLite file (:mod:`.store`, :mod:`.schema`) and looked up through an
in-memory hash of quantised invariants (:mod:`.index`).  Entries are
:class:`Model` records (:mod:`.model`), built from model files or from
conics that come from anywhere, e.g. acquired from images of the object
(:mod:`.acquisition`, §III-A and §IV-C).  3-D objects made of planes (§V)
are stored beside them and indexed by their faces' labels and circle-pair
invariants (:mod:`.objects`).
"""

from .acquisition import (
    DEFAULT_MIN_RELATIVE_TOLERANCE,
    AcquiredView,
    AcquisitionParams,
    CalibrationCircle,
    CalibrationConics,
    CalibrationTarget,
    acquire_model,
    acquire_view,
)
from .base import ModelBase
from .index import DEFAULT_REACH, Hit, IndexStats, InvariantIndex, invariants_from_symmetric
from .model import (
    DEFAULT_RELATIVE_TOLERANCE,
    Model,
    PairInvariants,
    Provenance,
    model_from_conics,
    model_from_spec,
    model_from_views,
    model_to_spec,
    relative_tolerance,
    tolerance_from_conic_covariances,
    tolerance_from_views,
)
from .objects import CirclePair, ObjectIndex
from .schema import SCHEMA_VERSION
from .store import MAX_MODEL_ID, ModelStore, ModelSummary

__all__ = [
    "MAX_MODEL_ID",
    "ModelBase",
    "ModelStore",
    "ModelSummary",
    "Model",
    "PairInvariants",
    "Provenance",
    "Hit",
    "IndexStats",
    "InvariantIndex",
    "ObjectIndex",
    "CirclePair",
    "DEFAULT_REACH",
    "DEFAULT_RELATIVE_TOLERANCE",
    "SCHEMA_VERSION",
    "model_from_conics",
    "model_from_spec",
    "model_from_views",
    "model_to_spec",
    "relative_tolerance",
    "tolerance_from_views",
    "tolerance_from_conic_covariances",
    "invariants_from_symmetric",
    "AcquisitionParams",
    "AcquiredView",
    "CalibrationCircle",
    "CalibrationConics",
    "CalibrationTarget",
    "DEFAULT_MIN_RELATIVE_TOLERANCE",
    "acquire_model",
    "acquire_view",
]
