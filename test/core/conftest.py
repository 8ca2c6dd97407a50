"""Fixtures shared by the core tests."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from invariant_recognition.modelbase import ModelBase
from invariant_recognition.render.catalogue import OBJECT_NAMES, model_specs, object_spec


@pytest.fixture(scope="module")
def object_models(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ModelBase]:
    """A model base of the wedge's two face labels and every catalogue 3-D object: the seven wedges share
    their faces, so only the angle between them tells them apart."""
    path = Path(tmp_path_factory.mktemp("objects")) / "models.sqlite"
    with ModelBase.open(path, writable=True) as models:
        models.add_many(model_specs("wedge_60"))
        for name in OBJECT_NAMES:
            models.add_object(object_spec(name))
        yield models
