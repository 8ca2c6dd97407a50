"""Assemble the real-photograph data folder of ``bench_photos.py`` and check every file's sha256.

The files, their source repositories (at pinned commits), licences and
checksums are listed in ``bench/datasets/ellipse_datasets.json``.  Each file
lands at ``<data>/<dataset>/images/<name>`` (image) or
``<data>/<dataset>/gt/gt_<name>.txt`` (ground truth) or, where the manifest
has them, ``<data>/<dataset>/aamed/<name>.fled.txt`` (AAMED's own detections
on that image, as its authors' evaluation stored them).  A dataset's
``stored_only`` list names images of the same set whose photograph is not
listed (not reachable where the manifest was made) but whose ground truth and
AAMED results are: only those two files are assembled for them.  Each file
is taken from the first place that has it, in this order:

- ``--from-mirror DIR``: git mirrors of the source repositories under
  ``DIR`` (``DIR/<owner>+<name>/repo`` or ``DIR/<owner>+<name>``, bare git
  directories), read with ``git show <commit>:<path>`` (the pinned commit,
  else the mirror's HEAD when the mirror lacks that commit);
- ``--from-files DIR``: a data folder assembled before, same layout as the
  output;
- ``--download``: ``https://raw.githubusercontent.com/<repo>/<commit>/<path>``.

A file found nowhere or whose sha256 differs from the manifest is an error
(exit status 1, every such file listed); files already in place with the
right checksum are kept.

Run: ``.venv/bin/python bench/fetch_datasets.py [--data bench/data] [--from-mirror DIR] [--from-files DIR] [--download]``
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import urllib.parse
import urllib.request
from dataclasses import dataclass
from pathlib import Path

from _common import BENCH_DIR, JsonReport, add_json_option

__all__ = ["MANIFEST", "Entry", "FetchError", "entries", "fetch_all", "main"]

MANIFEST = BENCH_DIR / "datasets" / "ellipse_datasets.json"
RAW_HOST = "https://raw.githubusercontent.com"


class FetchError(RuntimeError):
    """Files missing or with the wrong checksum."""


@dataclass(frozen=True)
class Entry:
    """One file of the manifest: where it comes from and where it goes (relative to the data folder)."""

    dataset: str
    target: str
    repo: str
    commit: str
    path: str
    sha256: str


def entries(manifest: dict) -> list[Entry]:
    """Every file of ``manifest`` (the parsed JSON): images, ground truth and AAMED's results.

    Raises :class:`FetchError` for a ``stored_only`` entry that lists an
    image or lacks its ground truth or AAMED's results.
    """
    sources = manifest["sources"]
    out = []
    for name, ds in manifest["datasets"].items():
        stored_only = ds.get("stored_only", [])
        for f in stored_only:
            if "image" in f or "gt" not in f or "aamed" not in f:
                raise FetchError(f"{name}/{f['name']}: a stored_only entry has ground truth and AAMED's results, "
                                 "and no image")
        for f in [*ds["files"], *stored_only]:
            for role, target in (("image", f"{name}/images/{f['name']}"), ("gt", f"{name}/gt/gt_{f['name']}.txt"),
                                 ("aamed", f"{name}/aamed/{f['name']}.fled.txt")):
                if role not in f:  # AAMED's own results are optional, and stored_only entries have no image
                    continue
                spec = f[role]
                src = sources[spec["source"]]
                out.append(Entry(name, target, src["repo"], src["commit"], spec["path"], spec["sha256"]))
    return out


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _from_mirror(root: Path, e: Entry) -> bytes | None:
    stem = e.repo.replace("/", "+")
    for git_dir in (root / stem / "repo", root / stem):
        if not (git_dir / "HEAD").exists():
            continue
        for rev in (e.commit, "HEAD"):
            proc = subprocess.run(["git", f"--git-dir={git_dir}", "show", f"{rev}:{e.path}"], capture_output=True)
            if proc.returncode == 0:
                return proc.stdout
    return None


def _from_files(root: Path, e: Entry) -> bytes | None:
    p = root / e.target
    return p.read_bytes() if p.is_file() else None


def _download(e: Entry) -> bytes | None:
    url = f"{RAW_HOST}/{e.repo}/{e.commit}/{urllib.parse.quote(e.path)}"
    try:
        with urllib.request.urlopen(url, timeout=60) as r:
            return r.read()
    except OSError:
        return None


def fetch_all(data: Path, files: list[Entry], mirror: Path | None = None, copies: Path | None = None,
              download: bool = False) -> list[str]:
    """Put every entry of ``files`` under ``data``, checked; return the problems (empty: all in place)."""
    problems = []
    for e in files:
        out = data / e.target
        if out.is_file() and _sha256(out.read_bytes()) == e.sha256:
            continue
        blob = None
        for get in ((lambda: _from_mirror(mirror, e)) if mirror else None,
                    (lambda: _from_files(copies, e)) if copies else None,
                    (lambda: _download(e)) if download else None):
            if get is not None and (blob := get()) is not None:
                break
        if blob is None:
            problems.append(f"missing: {e.target} ({e.repo}@{e.commit[:10]}:{e.path})")
            continue
        got = _sha256(blob)
        if got != e.sha256:
            problems.append(f"checksum mismatch: {e.target}: sha256 {got}, manifest says {e.sha256}")
            continue
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(blob)
    return problems


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=BENCH_DIR / "data", help="data folder to fill (default bench/data)")
    ap.add_argument("--manifest", type=Path, default=MANIFEST)
    ap.add_argument("--from-mirror", type=Path, help="folder of git mirrors of the source repositories")
    ap.add_argument("--from-files", type=Path, help="a data folder assembled before (same layout)")
    ap.add_argument("--download", action="store_true", help="download what is still missing from the source host")
    add_json_option(ap)
    args = ap.parse_args(argv)
    report = JsonReport.start(__file__, args)
    try:
        files = entries(json.loads(args.manifest.read_text()))
    except FetchError as exc:
        print(f"{args.manifest}: {exc}", file=sys.stderr)
        return 1
    problems = fetch_all(args.data, files, args.from_mirror, args.from_files, args.download)
    report.write({"data": args.data, "files": len(files), "in_place": len(files) - len(problems), "problems": problems})
    if problems:
        print(f"{len(problems)} of {len(files)} files not in place:", *problems, sep="\n  ", file=sys.stderr)
        return 1
    print(f"{len(files)} files in {args.data}, all checksums match {args.manifest.name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
