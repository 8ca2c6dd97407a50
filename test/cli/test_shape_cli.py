"""``invariant-recognition shape acquire|score`` on tracks files; bad input exits 2."""

from __future__ import annotations

import json

import numpy as np

from invariant_recognition.cli import main
from invariant_recognition.render.point_views import random_rotations, view_points
from invariant_recognition.shape.model_file import load_point_set_file


def _save(path, points: np.ndarray, frames: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    tracks = view_points(points, random_rotations(rng, frames), 4.0, projection="weak_perspective").tracks
    np.savez(path, tracks=tracks)


def test_acquire_then_score_prints_zero_invariants_per_frame(tmp_path, capsys) -> None:
    points = np.random.default_rng(1).uniform(0, 1, (7, 3))
    _save(tmp_path / "learn.npz", points, 12, seed=2)
    _save(tmp_path / "test.npz", points, 5, seed=3)
    model = tmp_path / "m.yaml"
    assert main(["shape", "acquire", str(tmp_path / "learn.npz"), "--out", str(model), "--basis", "0,1,2,3",
                 "--frames", ":6"]) == 0
    assert "basis [0, 1, 2, 3] (track indices), 7 points, 6 views" in capsys.readouterr().out
    spec = load_point_set_file(model)
    assert spec.label == "learn" and spec.views == 6
    assert main(["shape", "score", str(model), str(tmp_path / "test.npz")]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [line["frame"] for line in lines] == [0, 1, 2, 3, 4]
    assert all(line["f_B"] < 1e-8 and line["f_b"] < 1e-8 and line["points"] == 3 for line in lines)


def test_a_file_without_tracks_exits_2(tmp_path, capsys) -> None:
    np.savez(tmp_path / "t.npz", points=np.zeros((3, 5, 2)))
    assert main(["shape", "acquire", str(tmp_path / "t.npz"), "--out", str(tmp_path / "m.yaml")]) == 2
    assert "no array 'tracks' (it holds points)" in capsys.readouterr().err


def test_a_file_that_is_not_npz_exits_2(tmp_path, capsys) -> None:
    (tmp_path / "t.npz").write_text("hello")
    assert main(["shape", "acquire", str(tmp_path / "t.npz"), "--out", str(tmp_path / "m.yaml")]) == 2
    assert "not a readable .npz file" in capsys.readouterr().err


def test_a_bad_basis_argument_exits_2(tmp_path, capsys) -> None:
    _save(tmp_path / "t.npz", np.random.default_rng(1).uniform(0, 1, (6, 3)), 4, seed=2)
    assert main(["shape", "acquire", str(tmp_path / "t.npz"), "--out", str(tmp_path / "m.yaml"), "--basis", "0,1,x"]) == 2
    assert "--basis must be four comma-separated point indices" in capsys.readouterr().err


def test_a_bad_frames_argument_exits_2(tmp_path, capsys) -> None:
    _save(tmp_path / "t.npz", np.random.default_rng(1).uniform(0, 1, (6, 3)), 4, seed=2)
    assert main(["shape", "acquire", str(tmp_path / "t.npz"), "--out", str(tmp_path / "m.yaml"), "--frames", "3"]) == 2
    assert "--frames must be A:B" in capsys.readouterr().err


def test_scoring_with_a_bad_model_file_exits_2(tmp_path, capsys) -> None:
    (tmp_path / "m.yaml").write_text("label: x\n")
    _save(tmp_path / "t.npz", np.random.default_rng(1).uniform(0, 1, (6, 3)), 4, seed=2)
    assert main(["shape", "score", str(tmp_path / "m.yaml"), str(tmp_path / "t.npz")]) == 2
    assert "kind: must be 'point_set'" in capsys.readouterr().err
