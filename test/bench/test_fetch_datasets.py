"""bench/fetch_datasets.py: files from a git mirror, a copy or nowhere, every checksum checked."""

from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path

import pytest

from fetch_datasets import MANIFEST, FetchError, entries, fetch_all, main

IMAGE = b"\x89PNG not really an image"
GT = b"1\n1 2 3 4 5\n"


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _mirror(root: Path) -> str:
    """A bare mirror of a one-commit repository ``owner/name`` under ``root``; returns its commit."""
    work = root / "work"
    work.mkdir()
    (work / "img").mkdir()
    (work / "img" / "a.png").write_bytes(IMAGE)
    (work / "gt_a.png.txt").write_bytes(GT)
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t", "-C", str(work)]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "."], check=True)
    subprocess.run([*git, "commit", "-q", "-m", "data"], check=True)
    subprocess.run(["git", "clone", "-q", "--bare", str(work), str(root / "mirrors" / "owner+name" / "repo")], check=True)
    return subprocess.run([*git, "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()


def _manifest(commit: str, image_sha: str = _sha(IMAGE)) -> dict:
    src = {"repo": "owner/name", "commit": commit, "licence": "no licence stated"}
    files = [{"name": "a.png", "image": {"source": "s", "path": "img/a.png", "sha256": image_sha},
              "gt": {"source": "s", "path": "gt_a.png.txt", "sha256": _sha(GT)}}]
    return {"sources": {"s": src}, "datasets": {"set": {"gt_format": "fornaciari", "files": files}}}


def test_files_come_from_the_mirror_checked(tmp_path: Path) -> None:
    commit = _mirror(tmp_path)
    data = tmp_path / "data"
    assert fetch_all(data, entries(_manifest(commit)), mirror=tmp_path / "mirrors") == []
    assert (data / "set" / "images" / "a.png").read_bytes() == IMAGE
    assert (data / "set" / "gt" / "gt_a.png.txt").read_bytes() == GT
    # A second run finds them in place (no source needed).
    assert fetch_all(data, entries(_manifest(commit))) == []


def test_aamed_results_are_fetched_where_the_manifest_lists_them(tmp_path: Path) -> None:
    commit = _mirror(tmp_path)
    manifest = _manifest(commit)
    manifest["datasets"]["set"]["files"][0]["aamed"] = {"source": "s", "path": "gt_a.png.txt", "sha256": _sha(GT)}
    files = entries(manifest)
    assert [e.target for e in files] == ["set/images/a.png", "set/gt/gt_a.png.txt", "set/aamed/a.png.fled.txt"]
    assert fetch_all(tmp_path / "data", files, mirror=tmp_path / "mirrors") == []
    assert (tmp_path / "data" / "set" / "aamed" / "a.png.fled.txt").read_bytes() == GT


def test_stored_only_entries_bring_ground_truth_and_aamed_results_without_an_image(tmp_path: Path) -> None:
    commit = _mirror(tmp_path)
    manifest = _manifest(commit)
    manifest["datasets"]["set"]["stored_only"] = [
        {"name": "b.png", "gt": {"source": "s", "path": "gt_a.png.txt", "sha256": _sha(GT)},
         "aamed": {"source": "s", "path": "gt_a.png.txt", "sha256": _sha(GT)}}]
    files = entries(manifest)
    assert [e.target for e in files][2:] == ["set/gt/gt_b.png.txt", "set/aamed/b.png.fled.txt"]
    assert fetch_all(tmp_path / "data", files, mirror=tmp_path / "mirrors") == []
    assert not (tmp_path / "data" / "set" / "images" / "b.png").exists()
    assert (tmp_path / "data" / "set" / "aamed" / "b.png.fled.txt").read_bytes() == GT


@pytest.mark.parametrize("drop", ["gt", "aamed"])
def test_a_stored_only_entry_without_its_ground_truth_or_results_is_refused(drop: str) -> None:
    manifest = _manifest("f" * 40)
    entry = {"name": "b.png", "gt": {"source": "s", "path": "g", "sha256": "0" * 64},
             "aamed": {"source": "s", "path": "r", "sha256": "0" * 64}}
    del entry[drop]
    manifest["datasets"]["set"]["stored_only"] = [entry]
    with pytest.raises(FetchError, match="set/b.png: a stored_only entry has ground truth and AAMED's results"):
        entries(manifest)


def test_a_stored_only_entry_with_an_image_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    manifest = _manifest("f" * 40)
    image = manifest["datasets"]["set"]["files"][0]["image"]
    gt = manifest["datasets"]["set"]["files"][0]["gt"]
    manifest["datasets"]["set"]["stored_only"] = [{"name": "b.png", "image": image, "gt": gt, "aamed": gt}]
    path = tmp_path / "m.json"
    path.write_text(json.dumps(manifest))
    assert main(["--data", str(tmp_path / "data"), "--manifest", str(path)]) == 1
    assert "and no image" in capsys.readouterr().err


def test_files_come_from_an_earlier_copy(tmp_path: Path) -> None:
    commit = _mirror(tmp_path)
    fetch_all(tmp_path / "first", entries(_manifest(commit)), mirror=tmp_path / "mirrors")
    assert fetch_all(tmp_path / "second", entries(_manifest(commit)), copies=tmp_path / "first") == []
    assert (tmp_path / "second" / "set" / "images" / "a.png").read_bytes() == IMAGE


def test_a_checksum_mismatch_is_an_error(tmp_path: Path) -> None:
    commit = _mirror(tmp_path)
    problems = fetch_all(tmp_path / "data", entries(_manifest(commit, image_sha="0" * 64)), mirror=tmp_path / "mirrors")
    assert len(problems) == 1 and problems[0].startswith("checksum mismatch: set/images/a.png")
    assert not (tmp_path / "data" / "set" / "images" / "a.png").exists()


def test_a_file_found_nowhere_is_an_error(tmp_path: Path) -> None:
    problems = fetch_all(tmp_path / "data", entries(_manifest("f" * 40)), mirror=tmp_path / "none")
    assert [p.split(" (")[0] for p in problems] == ["missing: set/images/a.png", "missing: set/gt/gt_a.png.txt"]


def test_main_exits_nonzero_and_lists_what_is_missing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    manifest = tmp_path / "m.json"
    manifest.write_text(json.dumps(_manifest("f" * 40)))
    assert main(["--data", str(tmp_path / "data"), "--manifest", str(manifest)]) == 1
    assert "2 of 2 files not in place" in capsys.readouterr().err


def test_the_shipped_manifest_names_a_licence_commit_and_checksum_for_everything() -> None:
    manifest = json.loads(MANIFEST.read_text())
    for src in manifest["sources"].values():
        assert src["licence"] and len(src["commit"]) == 40
    files = entries(manifest)
    assert files and all(len(e.sha256) == 64 for e in files)
    assert len({e.target for e in files}) == len(files)
    for ds in manifest["datasets"].values():
        assert all("image" in f and "gt" in f for f in ds["files"])
        assert all("image" not in f and "gt" in f and "aamed" in f for f in ds.get("stored_only", []))
