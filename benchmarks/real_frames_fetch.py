"""Rebuild the real-frame evaluation set (benchmarks/data/real_frames/) from its public sources.

The images are not in this repository; ``sources.json`` names, per source, the GitHub repository,
the commit, the folder and, per frame, the git blob id (and, for a frame of an animated GIF, its
index and crop). This script reads each frame from a git
directory of that repository at that commit, checks the blob id (a frame may be a crop of a still,
``crop`` x, y, w, h px: a thumbnail in a screenshot), writes the frames under their
evaluation names (``<source>-<file stem>_0.<ext>``, one frame = one case for the importer) into
``OUT/images/<split>/`` and, with ``--import``, imports each split with our labelme labels
(``lumenseg-data import labelme ... --empty empty --no-fov``: our labels as drawn, not cut by
the detected field of view) into ``OUT/<split>/``:

    python benchmarks/real_frames_fetch.py --mirror /work/.mirror --out data/real_frames --import
    python benchmarks/real_frames_fetch.py --git etis=/path/to/repo.git ... --out DIR
    python benchmarks/real_frames_fetch.py --clone ~/.cache/lumenseg_real --out data/real_frames --import

``--mirror ROOT``: git directories at ``ROOT/<owner>+<name>/repo`` (what the session ``fetch``
tool writes) or ``ROOT/<owner>+<name>.git``; ``--git NAME=GITDIR`` for one source; ``--clone
CACHE``: ``git clone --bare`` the repository URL into CACHE (network) where no git directory is
given. ``--split tuning`` rebuilds only the tuning part. A wrong commit, a missing file or a
blob that differs: one-line error, exit 2, nothing written (the output is built in a temporary
folder and renamed into place).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from lumenseg.data.annotation_import import import_annotations

ROOT = Path(__file__).resolve().parents[1]

LABELS = ROOT / "benchmarks" / "data" / "real_frames"
SPLITS = ("tuning", "heldout")


class FetchError(ValueError):
    """Bad input or a source that does not match sources.json: one line, exit 2."""


def load_sources(labels: Path = LABELS) -> dict:
    """``sources.json`` beside the labels (see its README.md)."""
    p = labels / "sources.json"
    try:
        doc = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise FetchError(f"{p}: unreadable sources file ({e})") from None
    for name, s in doc.get("sources", {}).items():
        for key in ("repository", "commit", "path", "split", "frames"):
            if key not in s:
                raise FetchError(f"{p}: source {name!r} has no {key!r}")
        if s["split"] not in SPLITS:
            raise FetchError(f"{p}: source {name!r} split {s['split']!r}, expected one of {SPLITS}")
    return doc


def _git(gitdir: Path, *args: str) -> bytes:
    r = subprocess.run(["git", "--git-dir", str(gitdir), *args], capture_output=True)
    if r.returncode != 0:
        last = (r.stderr.decode(errors="replace").strip().splitlines() or ["failed"])[-1]
        raise FetchError(f"git {' '.join(args)} in {gitdir}: {last}")
    return r.stdout


def find_gitdir(name: str, src: dict, explicit: dict[str, str], mirror: str | None,
                clone: str | None) -> Path:
    """The git directory of source ``name``: --git, then --mirror, then --clone."""
    if name in explicit:
        g = Path(explicit[name])
        if not g.exists():
            raise FetchError(f"--git {name}={g}: no such git directory")
        return g
    flat = src["repository"].replace("/", "+")
    if mirror:
        for g in (Path(mirror) / flat / "repo", Path(mirror) / f"{flat}.git", Path(mirror) / flat):
            if (g / "HEAD").is_file() or (g / ".git").exists():
                return g / ".git" if (g / ".git").exists() else g
    if clone:
        g = Path(clone) / f"{flat}.git"
        if not g.exists():
            g.parent.mkdir(parents=True, exist_ok=True)
            r = subprocess.run(["git", "clone", "--bare", "--quiet", src.get("url") or
                                f"https://github.com/{src['repository']}", str(g)],
                               capture_output=True)
            if r.returncode != 0:
                shutil.rmtree(g, ignore_errors=True)
                raise FetchError(f"git clone {src['repository']}: "
                                 f"{r.stderr.decode(errors='replace').strip()[:200]}")
        return g
    raise FetchError(f"source {name!r} ({src['repository']}): no git directory (give --mirror "
                     "ROOT, --git NAME=GITDIR or --clone CACHE)")


def read_frames(name: str, src: dict, gitdir: Path) -> dict[str, bytes]:
    """Every frame of one source, checked against its commit and blob ids."""
    commit = src["commit"]
    if subprocess.run(["git", "--git-dir", str(gitdir), "cat-file", "-e", f"{commit}^{{commit}}"],
                      capture_output=True).returncode != 0:
        raise FetchError(f"{gitdir}: commit {commit} of {src['repository']} ({name}) not found")
    out = {}
    for out_name, fr in src["frames"].items():
        spec = f"{commit}:{src['path']}{fr['file']}"
        r = subprocess.run(["git", "--git-dir", str(gitdir), "rev-parse", "--verify", "-q", spec],
                           capture_output=True)
        if r.returncode != 0:
            raise FetchError(f"{gitdir}: {src['path']}{fr['file']} missing at commit {commit} ({name})")
        blob = r.stdout.decode().strip()
        if fr.get("blob") and blob != fr["blob"]:
            raise FetchError(f"{gitdir}: {src['path']}{fr['file']} is blob {blob}, sources.json "
                             f"says {fr['blob']} ({name})")
        data = _git(gitdir, "cat-file", "blob", blob)
        if "gif_frame" in fr:
            out[out_name] = gif_frame(data, fr, f"{name} {spec}")
        elif "crop" in fr:
            out[out_name] = still_crop(data, fr, f"{name} {spec}")
        else:
            out[out_name] = data
    return out


def still_crop(data: bytes, fr: dict, where: str) -> bytes:
    """The part ``fr["crop"]`` (x, y, w, h px) of a still image (a thumbnail in a screenshot), as
    PNG bytes; it must lie inside the image and be the declared width x height."""
    import cv2
    import numpy as np

    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise FetchError(f"{where}: not a readable image")
    x, y, w, h = (int(v) for v in fr["crop"])
    if x < 0 or y < 0 or x + w > img.shape[1] or y + h > img.shape[0]:
        raise FetchError(f"{where}: crop {fr['crop']} outside the {img.shape[1]}x{img.shape[0]} "
                         "px image")
    if (w, h) != (fr["width"], fr["height"]):
        raise FetchError(f"{where}: crop {w}x{h} px, sources.json says {fr['width']}x{fr['height']}")
    return cv2.imencode(".png", img[y:y + h, x:x + w])[1].tobytes()


def gif_frame(data: bytes, fr: dict, where: str) -> bytes:
    """Frame ``fr["gif_frame"]`` of an animated GIF, cropped to ``fr["crop"]`` (x, y, w, h px),
    as PNG bytes; its size must be the declared width x height."""
    import cv2

    with tempfile.NamedTemporaryFile(suffix=".gif") as t:
        t.write(data)
        t.flush()
        cap = cv2.VideoCapture(t.name)
        img = None
        for _ in range(int(fr["gif_frame"]) + 1):
            ok, img = cap.read()
            if not ok:
                raise FetchError(f"{where}: has no frame {fr['gif_frame']}")
        cap.release()
    x, y, w, h = fr.get("crop") or (0, 0, img.shape[1], img.shape[0])
    img = img[y:y + h, x:x + w]
    if (img.shape[1], img.shape[0]) != (fr["width"], fr["height"]):
        raise FetchError(f"{where} frame {fr['gif_frame']}: {img.shape[1]}x{img.shape[0]} px, "
                         f"sources.json says {fr['width']}x{fr['height']}")
    return cv2.imencode(".png", img)[1].tobytes()


def rebuild(out: Path, gitdirs: dict[str, Path], doc: dict, splits=SPLITS, do_import=False,
            labels: Path = LABELS) -> dict[str, int]:
    """Write ``out/images/<split>/`` (and, with do_import, ``out/<split>/``); returns frame counts."""
    frames: dict[str, dict[str, bytes]] = {s: {} for s in splits}
    for name, src in doc["sources"].items():
        if src["split"] in splits:
            frames[src["split"]].update(read_frames(name, src, gitdirs[name]))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}_", dir=out.parent))
    try:
        for split, fs in frames.items():
            d = tmp / "images" / split
            d.mkdir(parents=True)
            for n, b in fs.items():
                (d / n).write_bytes(b)
            if do_import:
                import_annotations("labelme", labels / split, tmp / split, "empty", images=d,
                                   fov=None)  # our labels as drawn (see README.md)
        for split in splits:  # replace only the rebuilt splits
            for part in (out / "images" / split, out / split):
                if part.exists():
                    shutil.rmtree(part)
            (out / "images").mkdir(parents=True, exist_ok=True)
            (tmp / "images" / split).rename(out / "images" / split)
            if do_import:
                (tmp / split).rename(out / split)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {s: len(f) for s, f in frames.items()}


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", required=True, help="output folder (images/<split>/, <split>/)")
    ap.add_argument("--mirror", help="folder of fetched git directories (<owner>+<name>/repo)")
    ap.add_argument("--git", action="append", default=[], help="NAME=GITDIR for one source")
    ap.add_argument("--clone", help="cache folder: git clone --bare the sources not found")
    ap.add_argument("--split", choices=SPLITS, action="append", help="only this split (repeatable)")
    ap.add_argument("--import", dest="do_import", action="store_true",
                    help="also import each split with the labelme labels into OUT/<split>/")
    ap.add_argument("--labels", default=str(LABELS), help="labels folder with sources.json")
    return ap


def main(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(argv)
    try:
        explicit = {}
        for s in a.git:
            if "=" not in s:
                raise FetchError(f"--git {s}: expected NAME=GITDIR")
            k, v = s.split("=", 1)
            explicit[k] = v
        labels = Path(a.labels)
        doc = load_sources(labels)
        unknown = set(explicit) - set(doc["sources"])
        if unknown:
            raise FetchError(f"--git {sorted(unknown)[0]}: no such source in sources.json "
                             f"(expected one of {sorted(doc['sources'])})")
        present = {s["split"] for s in doc["sources"].values()}
        if a.split and set(a.split) - present:
            raise FetchError(f"--split {sorted(set(a.split) - present)[0]}: no source of "
                             f"{labels / 'sources.json'} is in it")
        splits = tuple(sp for sp in (a.split or SPLITS) if sp in present)
        gitdirs = {n: find_gitdir(n, s, explicit, a.mirror, a.clone)
                   for n, s in doc["sources"].items() if s["split"] in splits}
        counts = rebuild(Path(a.out), gitdirs, doc, splits, a.do_import, labels)
    except (FetchError, OSError, ValueError) as e:
        print(f"real_frames_fetch: error: {e}", file=sys.stderr)
        return 2
    for s, n in counts.items():
        print(f"{s}: {n} frames -> {Path(a.out) / 'images' / s}"
              + (f", dataset {Path(a.out) / s}" if a.do_import else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
