"""bench_objects: a smoke run of the two table views per object, its JSON and printed tables agreeing."""

from __future__ import annotations

import math
from pathlib import Path

from test_bench_json import _check_envelope, _run


def test_objects_bench_prints_tables_vi_to_ix_with_the_figures_its_json_holds(tmp_path: Path) -> None:
    doc, lines = _run("bench_objects", "--views", "0", "--seed", "2", out=tmp_path / "objects.json")
    _check_envelope(doc, "bench_objects")
    res = doc["results"]
    assert res["views_per_object"] == 2
    for title in ("[Table VI", "[Table VII", "[Table VIII", "[Table IX", "[both planes recognised"):
        assert any(line.startswith(title) for line in lines), title
    # Table VI: our view-1 row is the JSON's, and each angle is near the object's (measured, not typed in).
    (row,) = [line for line in lines if line.strip().startswith("ours view 1") and len(line.split()) == 10]
    printed = row.split()[3:]
    for cell, (name, entry) in zip(printed, res["table_vi"].items()):
        assert cell == format(entry["view_1"], ".1f")
        assert abs(entry["view_1"] - float(name[-2:])) < 2.0
    both = res["both_planes"]
    assert both["views"] == 14 and 0 <= both["both"] <= 14
    assert both["recall"] == both["both"] / both["views"]
    (total,) = [line for line in lines if line.strip().startswith("TOTAL")]
    assert f"{100 * both['recall']:.1f} %" in total
    # Table VII: four solutions; the chosen one is the object's 90 degrees.
    vii = res["table_vii"]
    assert len(vii["solutions"]) == 4 and vii["chosen"] is not None
    assert abs(vii["solutions"][vii["chosen"]]["angle_deg"] - 90.0) < 2.0
    assert set(res["table_ix"]) == {"glass_upper", "glass_lower"}
    assert res["summary"]["angle_error_max_deg"] >= res["summary"]["angle_error_median_deg"]


def test_objects_bench_rechecks_its_worst_views_and_the_exact_conics_measure_the_actual_geometry(tmp_path: Path) -> None:
    doc, lines = _run("bench_objects", "--views", "0", "--seed", "2", "--recheck", "1", out=tmp_path / "objects.json")
    rechecks = doc["results"]["rechecks"]
    assert [r["what"] for r in rechecks] == ["distance", "angle"]
    assert any(line.startswith("[bias or noise") for line in lines)
    for r in rechecks:
        # The bench's own render is the view the error table ranked worst: same error again.
        assert r["bench"] is not None and r["bench"] >= 0
        assert len(r["seeds"]) == 3
        # From the renderer's exact image conics the pipeline's geometry gives the actual invariants
        # (a refined pose or closed-form circle poses: 1e-6 relative, 1e-4 degrees).
        assert r["exact_conics"] is not None
        assert r["exact_conics"] < (1e-4 if r["what"] == "angle" else 1e-6)
        assert r["fit_error_px"] > 0 and math.isfinite(r["fit_error_px"])  # fitted conics are never exact
    row = [line for line in lines if line.strip().startswith(rechecks[0]["object"]) and "%" in line.split()[3:4]]
    assert row and format(100 * rechecks[0]["bench"], ".2f") in row[0]
