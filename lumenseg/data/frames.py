"""``lumenseg-data frames``: frames of a video or a frame folder for labelling, optionally
pre-labelled by a model (lumenseg/data/prelabel.py).

    lumenseg-data frames VIDEO|FOLDER|GLOB --out DIR [--every N] [--prelabel MODEL --format F]

Writes ``DIR/images/<name>_<index>.png`` (``index``: the frame number in the video, or the place
of the file in name order, so the importers' consecutive-frame runs stay true with ``--every``),
``DIR/frames.json`` (source, every frame's origin, and the pre-label's found/reason/area) and, with
``--prelabel``, the annotation files of ``--format``. ``MODEL``: a model folder, ``reference`` or a
``.onnx``, run through deploy.LumenDetector with the frames before each kept frame in its window.
Everything is checked and built in a hidden folder beside ``DIR`` and renamed at the end: bad
input (a missing model, an unreadable image, mixed sizes, a video without frames, an ``--out``
that already holds files) is a one-line error and leaves no ``DIR``.
"""

from __future__ import annotations

import os
import shutil
from collections import deque
from pathlib import Path

import cv2

from deploy.detector import LumenDetector
from deploy.plumbing.fileio import write_json_atomic
from deploy.sources import SourceError, iter_frames, kind_of, stem_of
from lumenseg.data.prelabel import FORMATS, Labelled, mask_polygons, write_prelabels

IMPORT_HINT = {
    "labelme": "lumenseg-data import labelme --src {dir}/images --out DATASET --empty empty",
    "coco": "lumenseg-data import coco --src {dir}/annotations.json --out DATASET --empty empty",
    "cvat": "lumenseg-data import cvat --src {dir} --out DATASET --empty empty",
}


def _check_out(out: Path) -> None:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise SourceError(f"--out {out}: already exists and is not an empty folder; choose a new "
                          "folder (frames are never mixed into an old extraction)")


def _detector(model: str):
    if not Path(model).exists() and model != "reference":
        raise SourceError(f"--prelabel {model}: no such model folder or .onnx file")
    return LumenDetector(model)


def extract_frames(source: str, out: str | Path, every: int = 1, prelabel: str | None = None,
                   fmt: str | None = None, epsilon_px: float = 1.0) -> dict:
    """Extract every ``every``-th frame of ``source`` into ``out`` (see the module docstring);
    return the frames.json content."""
    out = Path(out)
    if (prelabel is None) != (fmt is None):
        raise SourceError("--prelabel MODEL and --format FORMAT go together "
                          f"(got --prelabel {prelabel}, --format {fmt})")
    if fmt is not None and fmt not in FORMATS:
        raise SourceError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    if every < 1:
        raise SourceError(f"--every {every}: expected a frame step >= 1")
    _check_out(out)
    det = _detector(prelabel) if prelabel else None  # a bad model: before any frame is read
    tmp = out.parent / f".{out.name}.partial-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "images").mkdir(parents=True)
    try:
        doc = _extract(source, tmp, every, det, fmt, epsilon_px)
        doc["prelabel"] = None if det is None else {
            "model": str(prelabel), "runtime": det.runtime, "format": fmt,
            "epsilon_px": epsilon_px, "import": IMPORT_HINT[fmt].format(dir=out)}
        write_json_atomic(tmp / "frames.json", doc)
        if out.exists():
            out.rmdir()  # checked empty above
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return doc


def _extract(source: str, root: Path, every: int, det, fmt: str | None,
             epsilon_px: float) -> dict:
    stem, kind = stem_of(source), kind_of(source)
    # with a model, every frame is read so that each kept frame's window holds its own past
    step = 1 if det is not None else every
    context: deque = deque(maxlen=max(0, det.T - 1) if det is not None else 0)
    rows, labelled, size = [], [], None
    for fr in iter_frames(source, step):
        if fr.index % every:
            context.append(fr.image)
            continue
        if size is None:
            size = fr.image.shape[:2]
        elif fr.image.shape[:2] != size:
            raise SourceError(f"{fr.name}: {fr.image.shape[1]}x{fr.image.shape[0]} px, the first "
                              f"frame is {size[1]}x{size[0]}")
        name = f"{stem}_{fr.index:06d}.png"
        if not cv2.imwrite(str(root / "images" / name), fr.image):
            raise OSError(f"{root / 'images' / name}: could not write PNG")
        row = {"file": f"images/{name}", "source_index": fr.index, "source_name": fr.name}
        if det is not None:
            while context:  # the frames between the last kept one and this one
                det.update(context.popleft())
            d = det.update(fr.image)
            polys = mask_polygons(d.mask, epsilon_px) if d.found else []
            labelled.append(Labelled(name, size, polys))
            row["prelabel"] = {"found": bool(d.found), "reason": d.reason,
                               "area": float(d.area), "polygons": len(polys)}
        rows.append(row)
    if not rows:
        raise SourceError(f"{source}: no frames could be read")
    if det is not None:
        write_prelabels(root, fmt, labelled)
    return {"source": str(source), "kind": kind, "every": every,
            "size_hw": [int(size[0]), int(size[1])], "n_frames": len(rows), "frames": rows}
