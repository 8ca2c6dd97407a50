"""Every bench takes ``--json OUT``; the file holds ``{bench, date, host, load, results}`` with the printed figures."""

from __future__ import annotations

import datetime
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from _common import JsonReport, add_json_option, jsonable

ROOT = Path(__file__).resolve().parents[2]
BENCH_DIR = ROOT / "bench"
SCRIPTS = sorted(p.stem for p in BENCH_DIR.glob("*.py") if not p.name.startswith("_"))
KEYS = {"bench", "date", "host", "load", "results"}


def _load(name: str):
    """The bench script ``name`` as a module (its import-time environment settings undone afterwards)."""
    saved = dict(os.environ)
    try:
        spec = importlib.util.spec_from_file_location(f"_json_{name}", BENCH_DIR / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module  # dataclasses look their module up while the class is built
        spec.loader.exec_module(module)
        return module
    finally:
        os.environ.clear()
        os.environ.update(saved)


def _run(name: str, *args: str, out: Path) -> tuple[dict, list[str]]:
    """Run a bench with ``--json out``; its JSON document and the lines it printed."""
    proc = subprocess.run([sys.executable, str(BENCH_DIR / f"{name}.py"), *args, "--json", str(out)],
                          capture_output=True, text=True, timeout=300, cwd=out.parent)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(out.read_text()), proc.stdout.splitlines()


def _same(printed: str, value: float | None, spec: str) -> bool:
    """Whether ``printed`` is ``value`` formatted by ``spec`` (None: JSON's form of a NaN or an infinity)."""
    if value is None:
        return printed.lstrip("+-") in ("nan", "inf")
    return printed == format(value, spec)


def _check_envelope(doc: dict, name: str) -> None:
    assert set(doc) == KEYS
    assert doc["bench"] == name
    date = datetime.datetime.fromisoformat(doc["date"])
    assert date.utcoffset() == datetime.timedelta(0)
    assert abs(datetime.datetime.now(datetime.timezone.utc) - date) < datetime.timedelta(minutes=10)
    assert set(doc["host"]) == {"hostname", "cpu_count", "cpu_model", "platform", "python"}
    assert doc["host"]["cpu_count"] == os.cpu_count()
    assert doc["host"]["python"] == ".".join(map(str, sys.version_info[:3]))
    assert set(doc["load"]) == {"start", "end"}
    assert all(len(doc["load"][k]) == 3 and min(doc["load"][k]) >= 0 for k in ("start", "end"))
    assert isinstance(doc["results"], dict) and doc["results"]


@pytest.mark.parametrize("name", SCRIPTS)
def test_every_bench_script_takes_json(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    module = _load(name)
    with pytest.raises(SystemExit) as stop:
        module.main(["--help"])
    assert stop.value.code == 0
    assert "--json OUT" in capsys.readouterr().out


def test_the_bench_scripts_are_the_ones_the_readme_lists() -> None:
    readme = (BENCH_DIR / "README.md").read_text()
    assert len(SCRIPTS) >= 13
    for name in SCRIPTS:
        assert f"`{name}.py`" in readme, name


@pytest.mark.slow
def test_bag_io_json_holds_the_printed_table(tmp_path: Path) -> None:
    doc, lines = _run("bench_bag_io", "--frames", "3", "--repeat", "1", out=tmp_path / "bag.json")
    _check_envelope(doc, "bench_bag_io")
    res = doc["results"]
    assert res["frames"] == 3 and res["repeat"] == 1
    assert res["pixels_mb"] == pytest.approx(3 * 640 * 480 / 1e6)
    rows = {"baseline plain CDR": res["baseline"], "bag none": res["bag_none"], "bag zstd": res["bag_zstd"]}
    for label, row in rows.items():
        (line,) = [x for x in lines if x.startswith(label)]
        cells = line[len(label):].split()
        ratios = (1.0, 1.0) if label.startswith("baseline") else (row["write_ratio"], row["read_ratio"])
        assert cells == [f"{row['write_s']:.3f}", f"{row['read_s']:.3f}", f"{row['size_mb']:.1f}",
                         f"{ratios[0]:.2f}", f"{ratios[1]:.2f}"], label
    for compression in ("none", "zstd"):
        row = res[f"bag_{compression}"]
        assert row["write_ratio"] == pytest.approx(row["write_s"] / res["baseline"]["write_s"], rel=1e-12)
        assert row["read_ratio"] == pytest.approx(row["read_s"] / res["baseline"]["read_s"], rel=1e-12)


@pytest.mark.slow
def test_image_conversion_json_holds_every_case(tmp_path: Path) -> None:
    doc, lines = _run("bench_image_conversion", "--number", "3", "--repeat", "1", out=tmp_path / "conv.json")
    _check_envelope(doc, "bench_image_conversion")
    cases = doc["results"]["cases"]
    assert len(cases) == 6
    for label, case in cases.items():
        (line,) = [x for x in lines if x[:34].rstrip() == label]  # the case column is 34 wide
        assert line[34:].split() == [f"{case['us']:.2f}", f"{case['baseline_us']:.2f}", f"{case['ratio']:.2f}"]
        assert case["ratio"] == pytest.approx(case["us"] / case["baseline_us"], rel=1e-12)
        if label.startswith("array_to_image"):
            memcpy = lines[lines.index(line) + 1].split()
            assert memcpy[-3:] == [f"{case['us']:.2f}", f"{case['tobytes_us']:.2f}", f"{case['tobytes_ratio']:.2f}"]


@pytest.mark.slow
def test_shape_cost_json_holds_the_printed_rows(tmp_path: Path) -> None:
    doc, lines = _run("bench_shape", "--cost", out=tmp_path / "shape.json")
    _check_envelope(doc, "bench_shape")
    assert set(doc["results"]) == {"cost"}
    rows = doc["results"]["cost"]
    assert [(r["points"], r["views"]) for r in rows] == [(4, 20), (4, 200), (104, 20), (104, 200), (1004, 20),
                                                         (1004, 200)]
    head = next(i for i, x in enumerate(lines) if "update us" in x)
    for row, line in zip(rows, lines[head + 1:]):
        cells = line.split()
        assert cells[:5] == [str(row["points"]), str(row["views"]), f"{row['update_us']:.1f}",
                             f"{row['recompute_us']:.0f}", f"{row['ratio']:.0f}"]
        assert _same(cells[5], row["us_per_extra_point"], ".3f")
        assert (row["us_per_extra_point"] is None) == (row["points"] == 4)


@pytest.mark.slow
def test_detection_fits_json_holds_every_cell(tmp_path: Path) -> None:
    doc, lines = _run("bench_detection", "--fits", "--trials", "3", out=tmp_path / "det.json")
    _check_envelope(doc, "bench_detection")
    fits = doc["results"]["fits"]
    assert fits["trials"] == 3 and len(fits["cells"]) == 18  # 6 arcs x 3 noise levels
    methods = lines[next(i for i, x in enumerate(lines) if x.lstrip().startswith("arc"))].split("|")[1].split()
    table = {(int(x.split("|")[0].split()[0]), float(x.split("|")[0].split()[1])): x.split("|")[1:]
             for x in lines if x.split("|")[0].split()[:1] and x.split("|")[0].split()[0].isdigit()}
    for cell in fits["cells"]:
        printed = [c.strip() for c in table[(cell["arc_deg"], cell["noise_px"])]]
        for method, text in zip(methods, printed):
            m = cell[method]
            centre, shape, bias, fails = text.split("/")
            assert _same(centre, m["centre_px"], ".3g") and _same(shape, m["shape_px"], ".3g"), text
            assert _same(bias, m["b_bias_px"], "+.3f") and fails == f"{100 * m['non_ellipse']:.0f}%", text


@pytest.mark.slow
def test_pentagon_layout_json_holds_the_committed_score(tmp_path: Path) -> None:
    doc, lines = _run("search_pentagon_layout", out=tmp_path / "layout.json")
    _check_envelope(doc, "search_pentagon_layout")
    committed = doc["results"]["committed"]
    assert lines == [f"committed layout: largest predicted sigma/|I| {committed['sigma_rel']:.3g} (edge sigma "
                     f"{doc['results']['edge_sigma_px']} px), penalty {committed['penalty']:.3g}"]
    assert 0 < committed["sigma_rel"] < 0.1


def test_report_writes_nothing_without_json(tmp_path: Path) -> None:
    parser = add_json_option(__import__("argparse").ArgumentParser())
    report = JsonReport.start("bench_x.py", parser.parse_args([]))
    assert report.bench == "bench_x" and report.out is None
    report.write({"a": 1})
    assert list(tmp_path.iterdir()) == []


def test_jsonable_turns_numpy_and_non_finite_values_into_json_data() -> None:
    import numpy as np

    got = jsonable({1: np.float64(2.5), "nan": float("nan"), "arr": np.array([[1, 2]]), "t": (np.int64(3), None),
                    "inf": np.inf, "path": Path("a/b")})
    assert got == {"1": 2.5, "nan": None, "arr": [[1, 2]], "t": [3, None], "inf": None, "path": "a/b"}
    assert json.loads(json.dumps(got, allow_nan=False)) == got


def test_jsonable_refuses_what_has_no_json_form() -> None:
    with pytest.raises(TypeError, match="cannot write object"):
        jsonable({"x": object()})


def test_detection_cost_json_holds_the_printed_rows(tmp_path: Path) -> None:
    doc, lines = _run("bench_detection_cost", "--frames", "1", "--repeat", "1", "--data", str(tmp_path / "none"),
                      "--bag", str(tmp_path / "none.mcap"), out=tmp_path / "cost.json")
    _check_envelope(doc, "bench_detection_cost")
    rows = doc["results"]["sets"]
    assert [r["set"] for r in rows] == ["clean", "25 drawn", "50 drawn", "100 drawn"]
    assert doc["results"]["compared"] and doc["results"]["differing_images"] == 0
    for row in rows:
        line = next(x for x in lines if x.lstrip().startswith(row["set"] + " "))
        cells = line[len(row["set"]) + 2:].split()
        assert cells[:5] == [str(row["images"]), f"{row['conics']:.0f}", f"{row['ms']:.1f}",
                             f"{row['reference_ms']:.1f}", f"{row['reference_ratio']:.2f}x"]
        assert cells[6] == f"{row['ratio_to_clean']:.2f}x"
    assert rows[0]["ratio_to_clean"] == 1.0 and rows[-1]["conics"] > rows[0]["conics"]
