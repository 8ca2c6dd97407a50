"""bench/_photos.py: ground-truth parsers, IoU of filled ellipses, one-to-one matching."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from _photos import (
    GroundTruthError, MatchCounts, ellipse_iou, match_ellipses, parse_aamed_result, parse_ground_truth, prf,
    stored_result_counts,
)

from invariant_recognition.conic import Ellipse

# IoU is sampled on a 512 x 512 grid: its error is a few 1e-3 on these sizes.
IOU_TOL = 5e-3


def test_fornaciari_format_is_zero_based_semi_axes_in_degrees() -> None:
    got = parse_ground_truth("2\n10.5\t20\t30\t15\t90\n0 0 4 2 -45\n", "fornaciari")
    assert got[0] == Ellipse(10.5, 20.0, 30.0, 15.0, pytest.approx(math.pi / 2))
    assert got[1].theta == pytest.approx(-math.pi / 4)


def test_prasad_format_is_one_based_in_radians() -> None:
    (e,) = parse_ground_truth("1\n137.6417 65.5313 28.6039 10.9975 -0.021527\n", "prasad")
    assert (e.cx, e.cy, e.a, e.b) == pytest.approx((136.6417, 64.5313, 28.6039, 10.9975))
    assert e.theta == pytest.approx(-0.021527)


def test_zero_ellipses_and_blank_lines_are_accepted() -> None:
    assert parse_ground_truth("0\n\n", "fornaciari") == []


@pytest.mark.parametrize(
    ("text", "fmt", "match"),
    [
        ("1\n1 2 3 4 5\n", "vgg", "unknown ground-truth format"),
        ("", "fornaciari", "empty ground-truth file"),
        ("one\n1 2 3 4 5\n", "fornaciari", "first line must be the ellipse count"),
        ("2\n1 2 3 4 5\n", "fornaciari", "count line says 2 ellipses, file has 1"),
        ("1\n1 2 3 4\n", "fornaciari", "expected 'x y a b angle'"),
        ("1\n1 2 x 4 5\n", "fornaciari", "non-numeric field"),
        ("1\n1 2 0 4 5\n", "prasad", "axes must be positive"),
        ("1\n1 nan 3 4 5\n", "prasad", "axes must be positive and values finite"),
    ],
)
def test_bad_ground_truth_is_refused(text: str, fmt: str, match: str) -> None:
    with pytest.raises(GroundTruthError, match=match):
        parse_ground_truth(text, fmt)


def test_aamed_results_are_row_column_full_axes_and_degrees_the_other_way() -> None:
    # Time line, then flag row col A B angle; flag 2 is not an ellipse.
    got = parse_aamed_result("15.5\n1 237.986 256.345 102.255 120.117 -37.7128\n2 1 2 3 4 5\n1 10 20 8 4 90\n")
    assert len(got) == 2
    e = got[0]
    assert (e.cx, e.cy, e.a, e.b) == pytest.approx((256.345, 237.986, 51.1275, 60.0585))
    assert e.theta == pytest.approx(math.radians(37.7128))
    assert got[1] == Ellipse(20.0, 10.0, 4.0, 2.0, pytest.approx(-math.pi / 2))


def test_an_aamed_result_and_its_ground_truth_overlap() -> None:
    # The smartphone set's 04_00010.bmp: its annotation (fornaciari) and AAMED's stored detection.
    (truth, _) = parse_ground_truth("2\n256.965 238.15 51.2416 61.3357 218.149\n381.15 182.448 54.0896 61.7053 "
                                    "307.872\n", "fornaciari")
    (found, _) = parse_aamed_result("15.586\n1 237.986 256.345 102.255 120.117 -37.7128\n"
                                    "1 183.567 381.039 107.116 126.128 50.5874\n")
    assert ellipse_iou(found, truth) > 0.95


def test_no_detections_is_an_empty_aamed_result() -> None:
    assert parse_aamed_result("12.0\n") == []


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty AAMED result file"),
        ("fast\n1 1 2 3 4 5\n", "first line must be the detection time"),
        ("1.0\n1 1 2 3 4\n", "expected 'flag row col A B angle'"),
        ("1.0\n1 1 2 x 4 5\n", "non-numeric field"),
        ("1.0\n1 1 2 0 4 5\n", "axes must be positive"),
        ("1.0\n1 1 inf 3 4 5\n", "values finite"),
    ],
)
def test_bad_aamed_results_are_refused(text: str, match: str) -> None:
    with pytest.raises(GroundTruthError, match=match):
        parse_aamed_result(text)


def test_iou_of_an_ellipse_with_itself_and_its_half_turn_is_one() -> None:
    e = Ellipse(50.0, 40.0, 30.0, 12.0, 0.4)
    assert ellipse_iou(e, e) == pytest.approx(1.0, abs=IOU_TOL)
    assert ellipse_iou(e, Ellipse(50.0, 40.0, 30.0, 12.0, 0.4 + math.pi)) == pytest.approx(1.0, abs=IOU_TOL)


def test_iou_of_nested_homothetic_ellipses_is_the_area_ratio() -> None:
    outer = Ellipse(0.0, 0.0, 40.0, 16.0, 1.1)
    inner = Ellipse(0.0, 0.0, 36.0, 14.4, 1.1)  # scale 0.9: IoU = 0.81
    assert ellipse_iou(outer, inner) == pytest.approx(0.81, abs=IOU_TOL)


def test_iou_of_two_circles_is_the_lens_area_over_the_union() -> None:
    r, d = 10.0, 6.0
    lens = 2 * r * r * math.acos(d / (2 * r)) - d / 2 * math.sqrt(4 * r * r - d * d)
    want = lens / (2 * math.pi * r * r - lens)
    assert ellipse_iou(Ellipse(0, 0, r, r, 0.0), Ellipse(d, 0, r, r, 0.0)) == pytest.approx(want, abs=IOU_TOL)


def test_iou_of_crossed_ellipses_is_the_analytic_cross_area() -> None:
    # x^2/a^2 + y^2/b^2 <= 1 and the same turned 90 deg: intersection 4 a b atan(b / a).
    a, b = 30.0, 10.0
    inter = 4 * a * b * math.atan(b / a)
    want = inter / (2 * math.pi * a * b - inter)
    got = ellipse_iou(Ellipse(5, 5, a, b, 0.0), Ellipse(5, 5, a, b, math.pi / 2))
    assert got == pytest.approx(want, abs=IOU_TOL)


def test_disjoint_ellipses_have_zero_iou() -> None:
    assert ellipse_iou(Ellipse(0, 0, 5, 3, 0.0), Ellipse(20, 0, 5, 3, 0.0)) == 0.0


def test_matching_is_one_to_one() -> None:
    truth = [Ellipse(50, 50, 20, 10, 0.0), Ellipse(150, 50, 20, 10, 0.0)]
    duplicate = [Ellipse(50, 50, 20, 10, 0.0), Ellipse(50.3, 50, 20, 10, 0.0)]
    assert match_ellipses(duplicate, truth) == MatchCounts(1, 2, 2)
    # One detection between two overlapping annotations matches one of them only.
    close = [Ellipse(50, 50, 20, 10, 0.0), Ellipse(51, 50, 20, 10, 0.0)]
    assert match_ellipses([Ellipse(50.5, 50, 20, 10, 0.0)], close) == MatchCounts(1, 1, 2)


def test_matching_takes_the_best_pairs_first() -> None:
    # d0 fits t0 well and t1 passably; d1 fits only t1: greedy by IoU gives two matches.
    t0, t1 = Ellipse(0, 0, 20, 20, 0.0), Ellipse(1.5, 0, 20, 20, 0.0)
    d0, d1 = Ellipse(0.2, 0, 20, 20, 0.0), Ellipse(2.0, 0, 20, 20, 0.0)
    assert match_ellipses([d1, d0], [t0, t1]) == MatchCounts(2, 2, 2)


def test_matching_threshold_is_iou_0_8() -> None:
    truth = [Ellipse(0, 0, 40, 16, 0.3)]
    assert match_ellipses([Ellipse(0, 0, 37, 14.8, 0.3)], truth).matched == 1  # IoU 0.856
    assert match_ellipses([Ellipse(0, 0, 34, 13.6, 0.3)], truth).matched == 0  # IoU 0.7225


def test_bad_threshold_is_refused() -> None:
    with pytest.raises(ValueError, match="IoU threshold must be in"):
        match_ellipses([], [], threshold=0.0)


def test_scores() -> None:
    s = prf(MatchCounts(3, 4, 6))
    assert (s.precision, s.recall) == pytest.approx((0.75, 0.5))
    assert s.f == pytest.approx(0.6)
    assert prf(MatchCounts(0, 0, 0)) == (0.0, 0.0, 0.0)


def _stored(data: Path, name: str, gt: str, result: str) -> None:
    (data / "set" / "gt").mkdir(parents=True, exist_ok=True)
    (data / "set" / "aamed").mkdir(parents=True, exist_ok=True)
    (data / "set" / "gt" / f"gt_{name}.txt").write_text(gt)
    (data / "set" / "aamed" / f"{name}.fled.txt").write_text(result)


def test_stored_results_are_scored_without_the_photograph(tmp_path: Path) -> None:
    # a: two annotations, AAMED finds the first (row 20, col 10, full axes, angle -30 deg = +30 deg ours) and a
    # false one; b: one annotation, AAMED finds nothing.
    _stored(tmp_path, "a.bmp", "2\n10 20 30 15 30\n200 100 20 20 0\n", "5.0\n1 20 10 60 30 -30\n1 300 300 40 20 0\n")
    _stored(tmp_path, "b.bmp", "1\n50 50 10 5 0\n", "3.0\n")
    assert stored_result_counts(tmp_path, "set", ["a.bmp", "b.bmp"], "fornaciari") == MatchCounts(1, 2, 3)
    assert stored_result_counts(tmp_path, "set", [], "fornaciari") == MatchCounts(0, 0, 0)


def test_stored_results_name_a_missing_file(tmp_path: Path) -> None:
    _stored(tmp_path, "a.bmp", "0\n", "5.0\n")
    (tmp_path / "set" / "aamed" / "a.bmp.fled.txt").unlink()
    with pytest.raises(FileNotFoundError, match="a.bmp.fled.txt is missing: run bench/fetch_datasets.py first"):
        stored_result_counts(tmp_path, "set", ["a.bmp"], "fornaciari")


def test_a_dataset_whose_stored_results_are_not_all_assembled_is_reported_not_counted(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from bench_photos import _print_stored_only

    _stored(tmp_path, "a.bmp", "1\n50 50 10 5 0\n", "3.0\n")
    manifest = {"datasets": {"set": {"gt_format": "fornaciari", "files": [],
                                     "stored_only": [{"name": "a.bmp"}, {"name": "b.bmp"}]}}}
    got = _print_stored_only(tmp_path, manifest)
    assert list(got) == ["set"] and "gt_b.bmp.txt is missing" in got["set"]["missing"]
    assert "stored results on the 2 images of set: not measured" in capsys.readouterr().out
    _stored(tmp_path, "b.bmp", "0\n", "2.0\n")
    assert _print_stored_only(tmp_path, manifest)["set"]["images"] == 2
