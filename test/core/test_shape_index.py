"""Indexing point-set models by the affine invariant with the rigid check (Weinshall §5.2), and recognition."""

from __future__ import annotations

import numpy as np
import pytest

from invariant_recognition.errors import InputError
from invariant_recognition.render.point_views import random_rotations, view_points
from invariant_recognition.shape.acquire import acquire_point_set
from invariant_recognition.shape.index import PointSetIndex, _cell_keys, table_directions
from invariant_recognition.shape.recognition import MAX_CHANCE, MAX_POINTS, recognise_points


def _model(seed: int, points: int = 7, label: str | None = None):
    rng = np.random.default_rng(seed)
    shape = rng.uniform(0, 1, (points, 3))
    tracks = view_points(shape, random_rotations(rng, 10), 4.0, projection="weak_perspective").tracks
    return shape, acquire_point_set(tracks, label or f"m{seed}", basis=[0, 1, 2, 3])


def _view(shape: np.ndarray, seed: int, noise_px: float = 0.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return view_points(shape, random_rotations(rng, 1), 4.0, projection="weak_perspective", noise_px=noise_px, rng=rng).tracks[0]


def _fives(view: np.ndarray, basis: list[int], fifth: list[int]):
    rel = view - view[basis[0]]
    x = np.repeat(rel[basis[1:], 0][None], len(fifth), axis=0)
    y = np.repeat(rel[basis[1:], 1][None], len(fifth), axis=0)
    return x, y, rel[fifth]


def test_every_view_of_a_model_point_lies_on_its_circle_in_both_tables() -> None:
    shape, spec = _model(1)
    b = spec.b[4:]
    for seed in range(5):
        x, y, p = _fives(_view(shape, seed), [0, 1, 2, 3], [4, 5, 6])
        w_a, w_b = table_directions(x, y, p)
        np.testing.assert_allclose(np.einsum("ij,ij->i", w_a, np.stack([b[:, 1], b[:, 2], -np.ones(3)], 1)), 0, atol=1e-9)
        np.testing.assert_allclose(np.einsum("ij,ij->i", w_b, np.stack([b[:, 0], b[:, 2], -np.ones(3)], 1)), 0, atol=1e-9)


def test_lookup_finds_the_model_point_of_each_five_tuple() -> None:
    index = PointSetIndex()
    shapes = {}
    for seed in range(1, 30):
        shapes[seed], spec = _model(seed)
        index.add(seed, spec)
    x, y, p = _fives(_view(shapes[7], 99, noise_px=0.3), [0, 1, 2, 3], [4, 5, 6])
    hits = index.lookup(x, y, p, noise_px=0.3)
    mine = hits.model_id == 7
    assert set(zip(hits.query[mine].tolist(), hits.point[mine].tolist())) == {(0, 4), (1, 5), (2, 6)}
    assert (hits.f_B[mine] < 0.05).all() and (hits.f_b[mine] < 0.05).all()


def test_a_lookup_reads_one_cell_of_the_table_its_index_is_steadiest_in() -> None:
    index = PointSetIndex()
    for seed in range(1, 30):
        index.add(seed, _model(seed)[1])
    shape, _ = _model(40)
    for seed in range(5):
        x, y, p = _fives(_view(shape, seed), [0, 1, 2, 3], [4])
        (x1, x2, x3), (y1, y2, y3), (xl, yl) = x[0], y[0], p[0]
        w_a = np.array([x1 * y2 - y1 * x2, x1 * y3 - y1 * x3, x1 * yl - y1 * xl])  # c(1, 2), c(1, 3), c(1, l)
        w_b = np.array([x2 * y1 - y2 * x1, x2 * y3 - y2 * x3, x2 * yl - y2 * xl])  # c(2, 1), c(2, 3), c(2, l)
        use_a = np.hypot(x1, y1) / np.linalg.norm(w_a) <= np.hypot(x2, y2) / np.linalg.norm(w_b)
        layout = index._laid_out()
        unit_a, unit_b = table_directions(x, y, p)
        key_a, key_b = (int(_cell_keys(u, index.cells)[0]) for u in (unit_a, unit_b))
        size = int(np.diff(layout.start_a)[key_a]) if use_a else int(np.diff(layout.start_b)[key_b])
        assert index.cell_entries(x, y, p) == size


def test_the_noise_sets_the_acceptance_of_a_noisy_view() -> None:
    index = PointSetIndex()
    shape, spec = _model(12)
    index.add(12, spec)
    accepted = {0.1: 0, 2.0: 0}
    for seed in range(40):
        x, y, p = _fives(_view(shape, 200 + seed, noise_px=2.0), [0, 1, 2, 3], [4, 5, 6])
        for noise in accepted:
            accepted[noise] += len(index.lookup(x, y, p, noise_px=noise))
    assert accepted[2.0] >= 0.95 * 120  # views with 2 px of noise pass the checks made for 2 px (99.9 % each)
    assert accepted[0.1] <= 0.05 * 120  # and fail those made for 0.1 px


def test_discarded_models_are_not_found() -> None:
    index = PointSetIndex()
    shape, spec = _model(3)
    index.add(3, spec)
    x, y, p = _fives(_view(shape, 5), [0, 1, 2, 3], [4])
    assert index.lookup(x, y, p).model_id.tolist() == [3]
    index.discard(3)
    assert len(index.lookup(x, y, p)) == 0 and len(index) == 0


def test_recognition_finds_the_model_and_its_correspondences_among_clutter() -> None:
    index = PointSetIndex()
    shapes = {}
    for seed in range(1, 6):
        shapes[seed], spec = _model(seed)
        index.add(seed, spec)
    rng = np.random.default_rng(4)
    view = _view(shapes[2], 8, noise_px=0.3)
    points = np.concatenate([view, rng.uniform(100, 540, (4, 2))])
    order = rng.permutation(len(points))
    where = np.argsort(order)  # image index of each original point
    detections = recognise_points(index, points[order])
    best = detections[0]
    assert (best.label, best.model_id) == ("m2", 2)
    assert best.basis == tuple(int(where[p]) for p in range(4))
    assert set(best.matches) == {(p, int(where[p])) for p in range(4, 7)}


def test_a_frame_of_unrelated_points_recognises_nothing_with_three_points_required() -> None:
    index = PointSetIndex()
    for seed in range(1, 6):
        index.add(seed, _model(seed)[1])
    points = np.random.default_rng(11).uniform(100, 540, (10, 2))
    assert recognise_points(index, points) == []


def _well_conditioned_model(seed: int, points: int = 7):
    rng = np.random.default_rng(seed)
    shape = rng.uniform(0, 1, (points, 3))
    tracks = view_points(shape, random_rotations(rng, 10), 4.0, projection="weak_perspective").tracks
    return shape, acquire_point_set(tracks, f"m{seed}")


def test_recognition_at_one_pixel_of_noise_finds_every_model_with_its_correspondences_and_nothing_else() -> None:
    index = PointSetIndex()
    shapes, specs = {}, {}
    for seed in range(1, 21):
        shapes[seed], specs[seed] = _well_conditioned_model(seed)
        index.add(seed, specs[seed])
    rng = np.random.default_rng(21)
    found = 0
    for frame in range(12):
        seed = 1 + frame % 20
        view = _view(shapes[seed], 300 + frame, noise_px=1.0)
        points = np.concatenate([view, rng.uniform(100, 540, (4, 2))])
        order = rng.permutation(len(points))
        where = np.argsort(order)
        detections = recognise_points(index, points[order], noise_px=1.0)
        assert {d.model_id for d in detections} <= {seed}  # no other model
        track = specs[seed].track_points  # model point -> point of the view
        for d in detections:
            assert d.basis == tuple(int(where[track[p]]) for p in specs[seed].basis)
            assert set(d.matches) == {(p, int(where[track[p]])) for p in range(7) if p not in specs[seed].basis}
        found += bool(detections)
    assert found >= 11


def _flat_model(label: str):
    """A model whose basis is nearly coplanar (tetrahedron height 0.002 of its size): large ``b``, weak checks."""
    shape = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.002], [0.3, 0.6, 0.5], [0.7, 0.2, 0.9], [0.5, 0.5, 0.3]])
    rng = np.random.default_rng(9)
    tracks = view_points(shape, random_rotations(rng, 10), 4.0, projection="weak_perspective").tracks
    return acquire_point_set(tracks, label, basis=[0, 1, 2, 3])


def test_a_model_with_a_nearly_coplanar_basis_is_too_weak_to_be_reported_even_in_its_own_views() -> None:
    index = PointSetIndex()
    flat = _flat_model("flat")
    assert np.abs(flat.b).max() > 50  # the fifth points' residual disks are huge
    index.add(99, flat)
    shapes, specs = {}, {}
    for seed in range(1, 6):
        shapes[seed], specs[seed] = _well_conditioned_model(seed)
        index.add(seed, specs[seed])
    rng = np.random.default_rng(30)
    flat_shape = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.002], [0.3, 0.6, 0.5], [0.7, 0.2, 0.9],
                           [0.5, 0.5, 0.3]])
    for frame in range(5):
        seed = 1 + frame
        points = np.concatenate([_view(shapes[seed], 400 + frame, noise_px=1.0), rng.uniform(100, 540, (4, 2))])
        detections = recognise_points(index, points[rng.permutation(len(points))], noise_px=1.0)
        assert [d.model_id for d in detections] == [seed]
        assert 0 < detections[0].chance <= MAX_CHANCE
        own = recognise_points(index, _view(flat_shape, 500 + frame, noise_px=1.0), noise_px=1.0)
        assert 99 not in {d.model_id for d in own}  # it matches, but a chance match would be as good


def test_a_bad_noise_is_refused() -> None:
    with pytest.raises(InputError, match="noise_px must be finite and > 0"):
        PointSetIndex().lookup(np.ones((1, 3)), np.ones((1, 3)), np.ones((1, 2)), noise_px=0.0)
    with pytest.raises(InputError, match="noise_px must be finite and > 0"):
        recognise_points(PointSetIndex(), np.zeros((6, 2)), noise_px=-1.0)


def test_too_many_points_are_refused() -> None:
    with pytest.raises(InputError, match=f"a search takes at most {MAX_POINTS}"):
        recognise_points(PointSetIndex(), np.zeros((MAX_POINTS + 1, 2)))


def test_non_finite_points_are_refused() -> None:
    with pytest.raises(InputError, match="finite"):
        recognise_points(PointSetIndex(), np.full((6, 2), np.nan))


def test_lookup_of_mismatched_shapes_is_refused() -> None:
    with pytest.raises(InputError, match=r"x, y must be \(n, 3\)"):
        PointSetIndex().lookup(np.zeros((2, 3)), np.zeros((3, 3)), np.zeros((2, 2)))


def test_a_bad_tolerance_is_refused() -> None:
    with pytest.raises(InputError, match="tolerance must be in"):
        PointSetIndex(tolerance=0.0)
