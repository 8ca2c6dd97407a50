"""``invariant-recognition models``: add, list, show, export, remove; bad input exits 2, base unchanged."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

from invariant_recognition.cli import main
from invariant_recognition.invariants.projective import conic_pair_invariants
from invariant_recognition.model_file import load_model_file
from invariant_recognition.modelbase import DEFAULT_RELATIVE_TOLERANCE, ModelBase
from invariant_recognition.render.point_views import random_rotations, view_points
from invariant_recognition.shape.acquire import acquire_point_set
from invariant_recognition.shape.model_file import dump_point_set_file, load_point_set_file

TAPE = {"version": 1, "label": "tape", "units": "mm", "conics": [
    {"ellipse": {"cx": 0.0, "cy": 0.0, "a": 40.0, "b": 25.0, "theta_deg": 10.0}},
    {"ellipse": {"cx": 5.0, "cy": 0.0, "a": 12.0, "b": 12.0, "theta_deg": 0.0}}]}
GASKET = {"label": "gasket", "units": "cm", "conics": [
    {"ellipse": {"cx": 0.0, "cy": 0.0, "a": 3.0, "b": 3.0, "theta_deg": 0.0}},
    {"matrix": [[1.0, 0.0, -4.5], [0.0, 1.0, 0.0], [-4.5, 0.0, 4.5**2 - 1.0]]},
    {"ellipse": {"cx": -4.0, "cy": 2.0, "a": 0.8, "b": 0.5, "theta_deg": 30.0}}]}


@pytest.fixture
def files(tmp_path):
    out = {}
    for mapping in (TAPE, GASKET):
        path = tmp_path / f"{mapping['label']}.yaml"
        path.write_text(yaml.safe_dump(mapping))
        out[mapping["label"]] = path
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(dict(TAPE, label="bad", units="furlong")))
    out["bad"] = bad
    return out


def _run(capsys, *argv):
    code = main(["models", *map(str, argv)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_add_list_show_export_remove(tmp_path, files, capsys):
    db = tmp_path / "models.sqlite"
    code, out, _ = _run(capsys, "add", "--db", db, files["tape"], files["gasket"])
    assert code == 0
    assert out.splitlines() == [f"added 1 tape (2 conics, 1 pairs) from {files['tape']}",
                                f"added 2 gasket (3 conics, 3 pairs) from {files['gasket']}"]

    code, out, _ = _run(capsys, "list", "--db", db)
    lines = out.splitlines()
    assert code == 0 and lines[0].split()[:9] == ["ID", "LABEL", "KIND", "UNITS", "FRAME", "CONICS", "PAIRS", "POINTS",
                                                  "FACES"]
    assert lines[1].split()[:10] == ["1", "tape", "conics", "mm", "plane", "2", "1", "0", "0",
                                     f"relative:{DEFAULT_RELATIVE_TOLERANCE:g}"]
    assert lines[2].split()[:8] == ["2", "gasket", "conics", "cm", "plane", "3", "3", "0"] and lines[-1] == "2 model(s)"

    spec = load_model_file(files["gasket"])
    code, out, _ = _run(capsys, "show", "--db", db, "gasket")
    assert code == 0 and out.startswith("model 2: gasket\n")
    rows = [line.split() for line in out.splitlines() if line[:4] in ("0  1", "0  2", "1  2")]
    assert len(rows) == 3
    for row in rows:
        i, j = int(row[0]), int(row[1])
        i1, i2 = conic_pair_invariants(spec.conics[i], spec.conics[j])
        assert float(row[2]) == pytest.approx(i1, rel=1e-7) and float(row[4]) == pytest.approx(i2, rel=1e-7)
        assert float(row[6]) == pytest.approx(i1 + i2, rel=1e-7)
    lines = out.splitlines()
    start = lines.index(next(line for line in lines if line.startswith("#  CX")))
    conic_rows = [line.split() for line in lines[start + 1: start + 4]]
    # The matrix conic of gasket.yaml is the circle of radius 1 about (4.5, 0).
    assert [float(v) for v in conic_rows[1][1:5]] == pytest.approx([4.5, 0.0, 1.0, 1.0], abs=1e-5)
    assert [float(v) for v in conic_rows[2][1:6]] == pytest.approx([-4.0, 2.0, 0.8, 0.5, 30.0], abs=1e-5)

    out_file = tmp_path / "exported.yaml"
    code, out, _ = _run(capsys, "export", "--db", db, "2", "--out", out_file, "--form", "matrix")
    assert code == 0 and out.strip() == f"exported 2 gasket to {out_file}"
    back = load_model_file(out_file)
    assert back.label == "gasket" and back.units == "cm"
    assert all(np.abs(a - b).max() < 1e-14 for a, b in zip(back.conics, spec.conics))

    code, out, _ = _run(capsys, "remove", "--db", db, "tape", "2")
    assert code == 0 and out.splitlines() == ["removed 1 tape", "removed 2 gasket"]
    with ModelBase.open(db) as base:
        assert len(base) == 0


def test_show_json_carries_the_invariants(tmp_path, files, capsys):
    db = tmp_path / "models.sqlite"
    _run(capsys, "add", "--db", db, files["tape"], "--tolerance", "0.02")
    code, out, _ = _run(capsys, "show", "--db", db, "tape", "--json")
    shown = json.loads(out)
    spec = load_model_file(files["tape"])
    i1, i2 = conic_pair_invariants(*spec.conics)
    (pair,) = shown["pairs"]
    assert code == 0 and (pair["I1"], pair["I2"]) == pytest.approx((i1, i2), rel=1e-12)
    assert shown["provenance"]["tolerance"] == "relative:0.02"
    code, out, _ = _run(capsys, "list", "--db", db, "--json")
    assert json.loads(out)["label"] == "tape"


def test_export_to_stdout_round_trips(tmp_path, files, capsys):
    db = tmp_path / "models.sqlite"
    _run(capsys, "add", "--db", db, files["tape"])
    code, out, _ = _run(capsys, "export", "--db", db, "tape", "--out", "-")
    mapping = yaml.safe_load(out)
    assert code == 0 and mapping["version"] == 1 and mapping["label"] == "tape"
    for got, want in zip(mapping["conics"], TAPE["conics"]):
        assert got["ellipse"] == pytest.approx(want["ellipse"], abs=1e-9)


def test_bad_file_exits_2_and_leaves_the_base_unchanged(tmp_path, files, capsys):
    db = tmp_path / "models.sqlite"
    _run(capsys, "add", "--db", db, files["tape"])
    digest = _digest(db)
    code, out, err = _run(capsys, "add", "--db", db, files["gasket"], files["bad"])
    assert code == 2 and out == ""
    assert err.strip() == (f"invariant-recognition models: error: {files['bad']}: units: must be one of mm, cm, m, in"
                           " for frame plane, got 'furlong'")
    assert _digest(db) == digest
    with ModelBase.open(db) as base:
        assert [s.label for s in base.summaries()] == ["tape"]


@pytest.mark.parametrize("text, reason", [
    ("semi_axis", "beyond the largest length of 1e+06 units"),
    ("digits", "a YAML value cannot be read: Exceeds the limit (4300 digits)"),
    pytest.param("nested", "YAML nested too deeply to read", marks=pytest.mark.slow),
], ids=["semi_axis_1e300", "5000_digits", "nested"])
def test_hostile_numbers_and_nesting_exit_2_with_the_reason(tmp_path, capsys, text, reason):
    path = tmp_path / "hostile.yaml"
    good = yaml.safe_dump(TAPE)
    path.write_text({"semi_axis": good.replace("40.0", "1.0e+300", 1), "digits": good.replace("40.0", "9" * 5000, 1),
                     "nested": "label: " + "[" * 50_000 + "]" * 50_000}[text])
    code, out, err = _run(capsys, "add", "--db", tmp_path / "models.sqlite", path)
    assert code == 2 and out == "" and "Traceback" not in err
    assert err.startswith(f"invariant-recognition models: error: {path}") and reason in err


def test_bad_file_does_not_create_a_new_base(tmp_path, files, capsys):
    db = tmp_path / "new.sqlite"
    code, _, err = _run(capsys, "add", "--db", db, files["bad"])
    assert code == 2 and "units" in err and not db.exists()


def test_duplicate_label_exits_2_unless_replace(tmp_path, files, capsys):
    db = tmp_path / "models.sqlite"
    _run(capsys, "add", "--db", db, files["tape"], files["gasket"])
    code, _, err = _run(capsys, "add", "--db", db, files["gasket"])
    assert code == 2 and "a model labelled 'gasket' exists (id 2); remove it or replace it" in err
    code, out, _ = _run(capsys, "add", "--db", db, files["gasket"], "--replace")
    assert code == 0 and out.startswith("added 3 gasket")


def test_same_label_in_two_files_exits_2(tmp_path, files, capsys):
    db = tmp_path / "models.sqlite"
    copy = tmp_path / "copy.yaml"
    copy.write_text(files["tape"].read_text())
    code, _, err = _run(capsys, "add", "--db", db, files["tape"], copy)
    assert code == 2 and f"label 'tape' is given by more than one file: {files['tape']}, {copy}" in err
    assert not db.exists()


def test_unknown_model_exits_2_and_remove_is_all_or_none(tmp_path, files, capsys):
    db = tmp_path / "models.sqlite"
    _run(capsys, "add", "--db", db, files["tape"])
    code, _, err = _run(capsys, "show", "--db", db, "7")
    assert code == 2 and "no model with id 7" in err
    code, _, err = _run(capsys, "remove", "--db", db, "tape", "nope")
    assert code == 2 and "no model with label 'nope'" in err
    with ModelBase.open(db) as base:
        assert len(base) == 1


def test_missing_base_exits_2(tmp_path, capsys):
    code, _, err = _run(capsys, "list", "--db", tmp_path / "none.sqlite")
    assert code == 2 and "model base does not exist" in err


def test_garbage_base_exits_2_and_is_left_alone(tmp_path, files, capsys):
    db = tmp_path / "garbage.sqlite"
    db.write_bytes(b"\x00garbage" * 64)
    digest = _digest(db)
    code, _, err = _run(capsys, "add", "--db", db, files["tape"])
    assert code == 2 and "not a model base (not an SQLite database file)" in err and _digest(db) == digest


def test_by_label_names_a_label_made_of_digits(tmp_path, capsys):
    path = tmp_path / "n.yaml"
    path.write_text(yaml.safe_dump(dict(TAPE, label="1234")))
    db = tmp_path / "models.sqlite"
    _run(capsys, "add", "--db", db, path)
    code, _, err = _run(capsys, "show", "--db", db, "1234")
    assert code == 2 and "no model with id 1234" in err
    code, out, _ = _run(capsys, "show", "--db", db, "1234", "--by-label")
    assert code == 0 and out.startswith("model 1: 1234")


@pytest.mark.slow
def test_console_entry_point_runs_the_command(tmp_path, files):
    db = tmp_path / "models.sqlite"
    result = subprocess.run([sys.executable, "-m", "invariant_recognition", "models", "add", "--db", str(db), str(files["bad"])],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "units: must be one of" in result.stderr and not db.exists()


# --- acquisition from images (models add --label NAME --image ...) -------------------

_K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
_SETTINGS = dict(blur_sigma_px=1.0, noise_sigma=2.0)


def _label_png(tmp_path, name, beside_ring=False):
    """A rendered 640x480 view of the catalogue label pair_03 (beside the ring_01 card when asked), as PNG."""
    import cv2

    from invariant_recognition.camera import Intrinsics
    from invariant_recognition.render import Placement, Pose, RenderSettings, catalogue_item, pose_from_plane_angles, render_frame

    plane = pose_from_plane_angles(30, 40, 15, np.array([0.0, 0.0, 0.5]))
    placements = [Placement(catalogue_item("pair_03"), plane.compose(Pose(np.eye(3), np.array([-0.045, 0.0, 0.0]))))]
    if beside_ring:
        placements.append(Placement(catalogue_item("ring_01"), plane.compose(Pose(np.eye(3), np.array([0.075, 0.0, 0.0])))))
    image = render_frame(Intrinsics(640, 480, _K), placements, RenderSettings(**_SETTINGS), seed=2).image
    path = tmp_path / name
    cv2.imwrite(str(path), image)
    return path


def _camera_yaml(tmp_path):
    path = tmp_path / "calib.yaml"
    path.write_text(yaml.safe_dump({
        "image_width": 640, "image_height": 480, "camera_name": "sim",
        "camera_matrix": {"rows": 3, "cols": 3, "data": _K.ravel().tolist()},
        "distortion_model": "plumb_bob", "distortion_coefficients": {"rows": 1, "cols": 5, "data": [0.0] * 5},
    }))
    return path


@pytest.fixture(scope="module")
def pngs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("png")
    return {"alone": _label_png(tmp, "alone.png"), "ring": _label_png(tmp, "ring.png", beside_ring=True),
            "calib": _camera_yaml(tmp)}


def _catalogue_invariants():
    from invariant_recognition.render import model_specs

    return sorted(conic_pair_invariants(*model_specs("pair_03")[0].conics))


def test_add_from_an_image_alone_gives_an_image_frame_model(tmp_path, pngs, capsys):
    db = tmp_path / "models.sqlite"
    code, out, _ = _run(capsys, "add", "--db", db, "--label", "label3", "--image", pngs["alone"])
    assert code == 0 and out.strip() == f"added 1 label3 (2 conics, 1 pairs, frame image) from {pngs['alone']}"
    with ModelBase.open(db) as base:
        model = base.get("label3")
    assert (model.frame, model.units) == ("image", "px")
    (pair,) = model.pairs
    assert sorted((pair.i1, pair.i2)) == pytest.approx(_catalogue_invariants(), rel=0.03)  # 3 x the 1 % floor


@pytest.mark.parametrize("camera", ["yaml", "fx"])
def test_add_beside_a_calibration_circle_gives_metric_conics(tmp_path, pngs, capsys, camera):
    from invariant_recognition.conic import matrix_to_ellipse

    db = tmp_path / "models.sqlite"
    cam = (["--camera-info", pngs["calib"]] if camera == "yaml"
           else ["--fx", "600", "--fy", "600", "--cx", "320", "--cy", "240"])
    code, out, _ = _run(capsys, "add", "--db", db, "--label", "label3", "--image", pngs["ring"], *cam,
                        "--calibration-circle", "30")
    assert code == 0 and "frame plane" in out
    with ModelBase.open(db) as base:
        model = base.get("label3")
    assert (model.frame, model.units) == ("plane", "mm")
    axes = sorted((round(e.a, 1), round(e.b, 1)) for e in map(matrix_to_ellipse, model.conics))
    # pair_03's ellipses: 24 x 17 mm and 24 x 23 mm, within 1 %.
    assert [a for pair in axes for a in pair] == pytest.approx([24.0, 17.0, 24.0, 23.0], rel=0.01)


def test_add_with_a_calibration_model_and_a_region(tmp_path, pngs, capsys):
    db = tmp_path / "models.sqlite"
    target = tmp_path / "ring.yaml"
    target.write_text(yaml.safe_dump({"label": "ring_01", "units": "mm", "conics": [
        {"ellipse": {"cx": 0.0, "cy": 0.0, "a": 30.0, "b": 30.0, "theta_deg": 0.0}},
        {"ellipse": {"cx": 0.0, "cy": 0.0, "a": 12.0, "b": 12.0, "theta_deg": 0.0}}]}))
    code, out, _ = _run(capsys, "add", "--db", db, "--label", "label3", "--image", pngs["ring"],
                        "--camera-info", pngs["calib"], "--calibration-model", target, "--region", "0,0,350,480")
    assert code == 0 and "(2 conics, 1 pairs, frame plane)" in out


def test_add_from_several_images_uses_their_spread(tmp_path, pngs, capsys):
    db = tmp_path / "models.sqlite"
    code, out, _ = _run(capsys, "add", "--db", db, "--label", "label3", "--image", pngs["alone"],
                        "--image", pngs["ring"], "--region", "0,0,350,480")
    assert code == 0
    with ModelBase.open(db) as base:
        assert base.get("label3").provenance.tolerance == "views:2"


@pytest.mark.parametrize("argv, message", [
    (["--image", "{alone}"], "--image needs --label NAME"),
    (["--label", "x"], "--label needs --image"),
    ([], "give model files or --label NAME --image IMAGE"),
    (["--label", "x", "--image", "{missing}"], "no such image file"),
    (["--label", "x", "--image", "{calib}"], "not an image OpenCV can read"),
    (["--label", "x", "--image", "{alone}", "--fx", "600"], "--fx, --fy, --cx and --cy go together; missing --fy, --cx, --cy"),
    (["--label", "x", "--image", "{alone}", "--camera-info", "{calib}", "--fx", "600"], "either --camera-info or --fx"),
    (["--label", "x", "--image", "{alone}", "--camera-info", "{alone}"], "not YAML"),
    (["--label", "x", "--image", "{alone}", "--calibration-circle", "30"], "a calibration target needs the camera intrinsics"),
    (["--label", "x", "--image", "{alone}", "--camera-info", "{calib}", "--calibration-circle", "30"],
     "calibration circle not found"),
    (["--label", "x", "--image", "{alone}", "--region", "1,2,3"], "--region must be X0,Y0,X1,Y1 in pixels, got '1,2,3'"),
])
def test_bad_acquisition_exits_2_and_creates_no_base(tmp_path, pngs, capsys, argv, message):
    db = tmp_path / "models.sqlite"
    names = {"alone": pngs["alone"], "calib": pngs["calib"], "missing": tmp_path / "none.png"}
    code, out, err = _run(capsys, "add", "--db", db, *[a.format(**names) for a in argv])
    assert code == 2 and out == "" and message in err and not db.exists()


def test_bad_camera_yaml_exits_2(tmp_path, pngs, capsys):
    calib = tmp_path / "bad.yaml"
    calib.write_text(yaml.safe_dump({"image_width": 640, "image_height": 480}))
    code, _, err = _run(capsys, "add", "--db", tmp_path / "m.sqlite", "--label", "x", "--image", pngs["alone"],
                        "--camera-info", calib)
    assert code == 2 and "camera info lacks 'camera_matrix'" in err


# --- point-set models ----------------------------------------------------------------


def _point_set_file(tmp_path, label: str = "tetra"):
    rng = np.random.default_rng(3)
    points = rng.uniform(0, 1, (7, 3))
    tracks = view_points(points, random_rotations(rng, 8), 4.0, projection="weak_perspective").tracks
    spec = acquire_point_set(tracks, label, basis=[0, 1, 2, 3])
    path = tmp_path / f"{label}.yaml"
    dump_point_set_file(spec, path)
    return path, spec


def test_point_set_models_are_added_listed_shown_exported_and_removed(tmp_path, capsys, files):
    path, spec = _point_set_file(tmp_path)
    db = tmp_path / "m.sqlite"
    code, out, _ = _run(capsys, "add", "--db", db, files["tape"], path)
    assert code == 0 and out.splitlines()[1] == f"added 2 tetra (point set: 7 points) from {path}"
    code, out, _ = _run(capsys, "list", "--db", db)
    assert out.splitlines()[2].split()[:8] == ["2", "tetra", "point_set", "px", "image", "0", "0", "7"]
    code, out, _ = _run(capsys, "show", "--db", db, "tetra")
    assert code == 0 and out.startswith("model 2: tetra (point set, weak_perspective)")
    code, out, _ = _run(capsys, "show", "--db", db, "tetra", "--json")
    shown = json.loads(out)
    np.testing.assert_array_equal(np.array(shown["B"]), spec.B)
    exported = tmp_path / "back.yaml"
    code, out, _ = _run(capsys, "export", "--db", db, "tetra", "--out", exported)
    assert code == 0
    back = load_point_set_file(exported)
    np.testing.assert_array_equal(back.b, spec.b)
    np.testing.assert_array_equal(back.B, spec.B)
    code, out, _ = _run(capsys, "remove", "--db", db, "tetra")
    assert code == 0 and out.strip() == "removed 2 tetra"
    with ModelBase.open(db) as base:
        assert [s.label for s in base.summaries()] == ["tape"]


def test_a_point_set_and_a_conic_model_with_one_label_are_refused_together(tmp_path, capsys, files):
    path, _ = _point_set_file(tmp_path, label="tape")
    db = tmp_path / "m.sqlite"
    code, _, err = _run(capsys, "add", "--db", db, files["tape"], path)
    assert code == 2 and "label 'tape' is given by more than one file" in err
    assert not db.exists()


def test_a_bad_point_set_file_leaves_the_base_unchanged(tmp_path, capsys, files):
    path, _ = _point_set_file(tmp_path)
    db = tmp_path / "m.sqlite"
    assert _run(capsys, "add", "--db", db, files["tape"])[0] == 0
    mapping = yaml.safe_load(path.read_text())
    mapping["B"][0][1] = 99.0  # no longer symmetric
    path.write_text(yaml.safe_dump(mapping))
    code, _, err = _run(capsys, "add", "--db", db, files["gasket"], path)
    assert code == 2 and "B: must be symmetric" in err
    with ModelBase.open(db) as base:
        assert [s.label for s in base.summaries()] == ["tape"]


# --- 3-D object models -----------------------------------------------------------------------

#: Two faces hinged on the object's Y axis at 60 degrees, carrying the tape and gasket labels, 35 mm from the hinge.
WEDGE = {"version": 1, "kind": "object", "label": "wedge", "units": "mm", "faces": [
    {"name": "left", "label": "tape", "position": [35.0, 0.0, 0.0], "rotation": {"axis": [0, 1, 0], "angle_deg": 0}},
    {"name": "right", "label": "gasket", "position": [-17.5, 0.0, 35.0 * 3 ** 0.5 / 2],
     "rotation": {"axis": [0, 1, 0], "angle_deg": 60}}]}


def _object_file(tmp_path, mapping=WEDGE):
    path = tmp_path / f"{mapping['label']}.yaml"
    path.write_text(yaml.safe_dump(mapping))
    return path


def test_object_models_are_added_listed_shown_exported_and_removed(tmp_path, capsys, files):
    from invariant_recognition.objects.model_file import load_object_file

    path, db = _object_file(tmp_path), tmp_path / "m.sqlite"
    code, out, err = _run(capsys, "add", "--db", db, files["tape"], path)
    assert code == 0 and out.splitlines()[1] == f"added 2 wedge (object: 2 faces, 1 pairs) from {path}"
    assert err.strip() == ("warning: object 'wedge': no conic model of the base has its face label(s) 'gasket' "
                           "(add them to recognise it)")
    code, out, err = _run(capsys, "list", "--db", db)
    assert out.splitlines()[2].split()[:10] == ["2", "wedge", "object", "mm", "plane", "0", "1", "0", "2",
                                                "angle_deg:2,radius_ratio:0.03"]
    assert "face label(s) 'gasket'" in err
    assert _run(capsys, "add", "--db", db, files["gasket"])[0] == 0
    code, out, err = _run(capsys, "list", "--db", db)
    assert code == 0 and err == ""
    code, out, _ = _run(capsys, "show", "--db", db, "wedge")
    lines = out.splitlines()
    assert code == 0 and lines[0] == "model 2: wedge (object, 2 faces)"
    header = next(line for line in lines if line.startswith("I  J"))
    row = lines[lines.index(header) + 1].split()
    # The hinge geometry: 60 degrees between the faces; their origins 35 mm from the hinge along arms 120 degrees
    # apart, so d_c = 2 * 35 sin(60 deg) = 35 sqrt(3) mm.
    assert row[:2] == ["0", "1"] and float(row[2]) == pytest.approx(60.0, abs=1e-4)
    assert float(row[3]) == pytest.approx(35.0 * 3 ** 0.5, abs=1e-4)
    code, out, _ = _run(capsys, "show", "--db", db, "wedge", "--json")
    shown = json.loads(out)
    assert shown["pair_invariants"][0]["values"]["angle_deg"] == pytest.approx(60.0, abs=1e-9)
    assert shown["pair_invariants"][0]["values"]["theta_u_deg"] == pytest.approx(90.0, abs=1e-9)
    exported = tmp_path / "back.yaml"
    assert _run(capsys, "export", "--db", db, "wedge", "--out", exported)[0] == 0
    back = load_object_file(exported)
    assert [f.label for f in back.faces] == ["tape", "gasket"]
    np.testing.assert_allclose(back.faces[1].position, WEDGE["faces"][1]["position"], atol=1e-12)
    code, out, _ = _run(capsys, "remove", "--db", db, "wedge")
    assert code == 0 and out.strip() == "removed 2 wedge"


def test_a_bad_object_file_exits_2_and_leaves_the_base_unchanged(tmp_path, capsys, files):
    db = tmp_path / "m.sqlite"
    assert _run(capsys, "add", "--db", db, files["tape"])[0] == 0
    before = _digest(db)
    faces = [WEDGE["faces"][0], dict(WEDGE["faces"][1], circle={"radius": 5.0})]
    path = _object_file(tmp_path, dict(WEDGE, faces=faces))
    code, _, err = _run(capsys, "add", "--db", db, files["gasket"], path)
    assert code == 2 and "faces[1]: a face carries exactly one of label or circle, got both" in err
    assert _digest(db) == before
