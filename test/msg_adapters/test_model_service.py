"""The model-base protocol's object lookups: requests and answers round trip; malformed answers are refused."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from invariant_recognition.errors import MessageFormatError
from invariant_recognition.objects.model_file import FaceSpec, ObjectSpec, checked_object
from msg_adapters import model_service as proto


def _discs(label: str, fold_deg: float) -> ObjectSpec:
    c, s = math.cos(math.radians(fold_deg)), math.sin(math.radians(fold_deg))
    rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return checked_object(ObjectSpec(label, "mm", (
        FaceSpec("a", np.eye(3), np.array([35.0, 0.0, 0.0]), circle_radius=20.0),
        FaceSpec("b", rot, -35.0 * rot[:, 0], circle_radius=20.0)), {"angle_deg": 1.0}))


def test_requests_parse_back_to_what_was_asked() -> None:
    faces = proto.parse_lookup_request(proto.faces_request(["left", "right"]))
    assert isinstance(faces, proto.FacesRequest) and faces.labels == ("left", "right")
    rows = np.array([[45.0, 0.31], [0.0, 0.29]])
    circles = proto.parse_lookup_request(proto.circles_request(rows))
    assert isinstance(circles, proto.CirclesRequest)
    np.testing.assert_array_equal(circles.queries, rows)
    plain = proto.parse_lookup_request(proto.lookup_request([[1.0, 2.0]]))
    assert isinstance(plain, proto.LookupRequest) and plain.kind == "I"


def test_answers_carry_the_object_models_whole() -> None:
    a, b = _discs("a", 45.0), _discs("b", 90.0)
    (back,) = proto.parse_faces_answer(proto.faces_answer([(7, a)]))
    assert back.label == "a" and dict(back.tolerances) == dict(a.tolerances)
    np.testing.assert_array_equal(back.faces[1].rotation, a.faces[1].rotation)
    assert back.pair_invariants()[(0, 1)].values == a.pair_invariants()[(0, 1)].values
    rows = proto.parse_circles_answer(proto.circles_answer([[(7, a), (9, b)], [], [(9, b)]]))
    assert [[s.label for s in row] for row in rows] == [["a", "b"], [], ["b"]]
    text = proto.circles_answer([[(9, b)], [(9, b)]])
    assert list(json.loads(text)["object_models"]) == ["9"]  # each object once


def _answer(**changes) -> str:
    obj = json.loads(proto.faces_answer([(7, _discs("a", 45.0))]))
    obj.update(changes)
    return json.dumps(obj)


@pytest.mark.parametrize(("text", "parse", "match"), [
    (_answer(objects=None), proto.parse_faces_answer, "faces answer has no 'objects' list"),
    (_answer(objects=[[7]]), proto.parse_faces_answer, r"names object \[7\], which it does not carry"),
    (_answer(objects=[8]), proto.parse_faces_answer, "names object 8, which it does not carry"),
    (_answer(objects=[True]), proto.parse_faces_answer, "names object True, which it does not carry"),
    (_answer(object_models=[]), proto.parse_faces_answer, "'object_models' must be an object keyed by model id"),
    (_answer(object_models={"7": {"model_id": 8}}), proto.parse_faces_answer,
     r"object_models\['7'\] does not carry model_id 7"),
    (_answer(object_models={"7": {"model_id": 7, "kind": "object", "label": "a"}}), proto.parse_faces_answer,
     r"object_models\[7\]: units: missing required field"),
    (_answer(objects=[7]), proto.parse_circles_answer, "circles answer has no 'objects' list of lists"),
])
def test_malformed_answers_are_refused(text: str, parse, match: str) -> None:
    with pytest.raises(MessageFormatError, match=match):
        parse(text)


def test_known_models_round_trip_and_the_answer_names_its_opening() -> None:
    known = proto.KnownModels("5e0a", frozenset({8, 3}))
    asked = proto.parse_lookup_request(proto.lookup_request([[1.0, 2.0]], known_models=known))
    assert isinstance(asked, proto.LookupRequest) and asked.known_models == known
    assert proto.parse_lookup_request(proto.lookup_request([[1.0, 2.0]])).known_models is None
    # Naming nothing held sends no known_models at all.
    text = proto.lookup_request([[1.0, 2.0]], known_models=proto.KnownModels("5e0a", frozenset()))
    assert "known_models" not in json.loads(text)
    assert proto.parse_lookup_answer(proto.lookup_answer([[]], {}, None, "5e0a")).base == "5e0a"
    assert proto.parse_lookup_answer(proto.lookup_answer([[]], {})).base is None


def _lookup_with(known: object) -> str:
    return json.dumps({"version": proto.PROTOCOL_VERSION, "queries": [[1.0, 2.0]], "known_models": known})


@pytest.mark.parametrize(("known", "match"), [
    ([3, 8], "known_models must be an object with 'base' and 'ids'"),
    ({"base": "5e0a"}, "known_models must be an object with 'base' and 'ids'"),
    ({"base": "5e0a", "ids": [3], "more": 1}, "known_models must be an object with 'base' and 'ids'"),
    ({"base": 7, "ids": [3]}, "known_models base must be a string of at most 128 characters"),
    ({"base": "x" * 129, "ids": [3]}, "known_models base must be a string of at most 128 characters"),
    ({"base": "5e0a", "ids": "3"}, "known_models ids must be a list of at most 1024 model ids"),
    ({"base": "5e0a", "ids": list(range(1025))}, "known_models ids must be a list of at most 1024 model ids"),
    ({"base": "5e0a", "ids": [3, True]}, r"known_models ids must be model ids \(integers in"),
    ({"base": "5e0a", "ids": [-1]}, r"known_models ids must be model ids \(integers in"),
    ({"base": "5e0a", "ids": [2**63]}, r"known_models ids must be model ids \(integers in"),
    ({"base": "5e0a", "ids": [3.0]}, r"known_models ids must be model ids \(integers in"),
])
def test_malformed_known_models_are_refused(known: object, match: str) -> None:
    with pytest.raises(MessageFormatError, match=match):
        proto.parse_lookup_request(_lookup_with(known))


def test_an_answer_whose_base_is_not_a_string_is_refused() -> None:
    obj = json.loads(proto.lookup_answer([[]], {}, None, "5e0a"))
    obj["base"] = 5
    with pytest.raises(MessageFormatError, match="lookup answer 'base' must be a string, got 5"):
        proto.parse_lookup_answer(json.dumps(obj))
