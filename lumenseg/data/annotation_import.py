"""``lumenseg-data import via|labelme|coco|cvat``: an annotation tool's export (read by
``lumenseg.data.annotations``) into dataset cases: frames ordered by the number at the end of the
file name, grouped by the name before it (one group = one video), split into runs of consecutive
frames (one case per run, as the video importer does), labels cleared outside the field of view.
"""

from __future__ import annotations

import re
import shutil
import tempfile
from collections import defaultdict
from pathlib import Path

import numpy as np

from deploy.plumbing.safepath import resolve_inside
from lumenseg.data.annotations.coco import read_coco
from lumenseg.data.annotations.cvat import read_cvat
from lumenseg.data.annotations.frame import Frame, rasterise
from lumenseg.data.annotations.labelme import read_labelme
from lumenseg.data.annotations.via import read_via
from lumenseg.data.archive import extract_zip
from lumenseg.data.case_fov import clear_outside, fov_of_frames, spread
from lumenseg.data.format import DatasetError, write_case
from lumenseg.data.importers import IMAGE_EXTS, _register, consecutive_runs
from lumenseg.data.limits import read_checked_image
from lumenseg.data.staging import atomic_import

EMPTY_POLICIES = ("skip", "empty")
_NAME_INDEX = re.compile(r"^(?P<base>.*?)[_\-. ]?(?P<idx>\d+)$")


def _find_image(name: str, folders: list[Path], annotation_file: Path | str = "") -> Path:
    """The image file ``name`` (as written in the export) names: in one of ``folders``, as
    written, then by its bare name; DatasetError when the name leaves the folder (``..``, an
    absolute path, a symbolic link out of it) or no folder has it."""
    where = f"{annotation_file}: image" if annotation_file else "image"
    for d in folders:
        if not d.is_dir():
            continue
        cands = [name, Path(name).name]  # as written in the export, then the bare name
        if not Path(name).suffix:  # CVAT lists stems
            cands += [f"{name}{e}" for ext in sorted(IMAGE_EXTS) for e in (ext, ext.upper())]
        for c in cands:
            if (d / c).is_file() or (d / c).is_symlink():
                return resolve_inside(d, c, f"{where} {name!r} in {d}", DatasetError)
        resolve_inside(d, name, where, DatasetError)  # a name out of the folder: refused
    raise DatasetError(f"{where} {name!r} not found in {', '.join(map(str, folders))}")


def write_frames(frames: dict[str, Frame], out: Path, tool: str, annotation_file: Path,
                 image_dirs: list[Path], empty: str, case: str | None = None,
                 fps: float | None = None, fov: str | dict | bool | None = "auto") -> list[str]:
    """Order, split into consecutive cases and write ``frames`` (see the module docstring);
    ``fov``: "auto" (detected per video from up to 16 of its annotated frames), a spec, or
    None / False (labels as drawn)."""
    fov = "auto" if fov is True else (None if fov is False else fov)
    if empty not in EMPTY_POLICIES:
        raise DatasetError(f"--empty {empty!r}: expected one of {EMPTY_POLICIES}")
    groups: dict[str, dict[int, Frame]] = defaultdict(dict)
    for name, fr in frames.items():
        m = _NAME_INDEX.match(Path(name).stem)
        if not m:
            raise DatasetError(f"{annotation_file}: image {name!r} has no frame number at the end "
                               "of its name (needed to order frames into videos)")
        base = re.sub(r"[^A-Za-z0-9_\-]", "_", m.group("base")) or "case"
        idx = int(m.group("idx"))
        if idx in groups[base]:
            raise DatasetError(f"{annotation_file}: {name!r} and {groups[base][idx].file!r} "
                               "have the same frame number")
        groups[base][idx] = fr
    written: list[str] = []
    def load(fr: Frame) -> np.ndarray:
        img = fr.image if fr.image is not None else read_checked_image(
            _find_image(fr.file, image_dirs, annotation_file))
        if fr.size is not None and tuple(fr.size) != img.shape[:2]:
            raise DatasetError(f"{fr.file}: annotation says {fr.size[0]}x{fr.size[1]}, "
                               f"image is {img.shape[0]}x{img.shape[1]}")
        return img

    for by_idx in groups.values():  # every image there before anything is written
        for fr in by_idx.values():
            if fr.image is None and (fr.n_regions > 0 or empty == "empty"):
                try:
                    _find_image(fr.file, image_dirs)
                except DatasetError as e:
                    raise DatasetError(f"{annotation_file}: {e}") from None
    for base, by_idx in sorted(groups.items()):
        keep = {i: f for i, f in by_idx.items() if f.n_regions > 0 or empty == "empty"}
        runs = consecutive_runs(keep)
        fmask, frec = fov_of_frames([load(keep[i]) for i in spread(sorted(keep))], fov)
        cname = case if case and len(groups) == 1 else (f"{case}_{base}" if case else base)
        for k, run in enumerate(runs):
            imgs, masks, files, counts = [], [], [], []
            for i in run:
                fr = keep[i]
                img = load(fr)
                if fmask is not None and fmask.shape != img.shape[:2]:
                    raise DatasetError(f"{fr.file}: {img.shape[1]}x{img.shape[0]} px, other "
                                       f"frames of video {base!r} are {fmask.shape[1]}x"
                                       f"{fmask.shape[0]}")
                imgs.append(img)
                masks.append(rasterise(fr, img.shape[:2]))
                files.append(fr.file)
                counts.append(fr.n_regions)
            masks = clear_outside(masks, fmask)
            fov_frac = None if frec is None else frec["fraction"]
            cid = cname if len(runs) == 1 else f"{cname}_part{k}"
            meta = {"source": tool, "subject": base, "hue": None, "fps": fps,
                    "still": len(run) == 1,  # one labelled frame: the MF window repeats it
                    "annotation_file": str(annotation_file), "source_frames": [run[0], run[-1]],
                    "source_files": files, "region_counts": counts, "empty_frames": empty,
                    "fov_fraction": fov_frac, "fov": frec}
            write_case(out, cid, imgs, masks, meta)
            written.append(cid)
    if not written:
        raise DatasetError(f"{annotation_file}: no annotated frames (use --empty empty to import "
                           "frames without regions as empty masks)")
    _register(out, written, out.name, tool)
    return written


@atomic_import
def import_annotations(tool: str, src: str | Path, out: str | Path, empty: str,
                       images: str | Path | None = None, case: str | None = None,
                       label: str | None = None, fps: float | None = None,
                       fov: str | dict | bool | None = "auto") -> list[str]:
    """Import one tool's export (``tool`` in via|labelme|coco|cvat) into dataset ``out``.

    src: the VIA CSV/JSON, the labelme folder, the COCO JSON, or the CVAT export (folder or .zip);
    images: where the images are (default: next to ``src``; CVAT: ``JPEGImages/`` in the export).
    """
    src, out = Path(src), Path(out)
    if not src.exists():
        raise DatasetError(f"{src}: does not exist")
    tmp = None
    try:
        if tool == "cvat" and src.suffix.lower() == ".zip":
            out.mkdir(parents=True, exist_ok=True)  # the import's own temporary folder
            tmp = extract_zip(src, Path(tempfile.mkdtemp(prefix=".cvat_", dir=out)))
            root = tmp
        else:
            root = src
        readers = {"via": read_via, "labelme": read_labelme, "coco": read_coco, "cvat": read_cvat}
        if tool not in readers:
            raise DatasetError(f"import {tool!r}: expected one of {sorted(readers)}")
        try:
            frames = readers[tool](root, label)
        except DatasetError:
            raise
        except (KeyError, TypeError, ValueError, IndexError, AttributeError, OverflowError,
                RecursionError) as e:  # a shape the reader's own checks did not foresee
            raise DatasetError(f"{src}: not a valid {tool} export ({type(e).__name__}: {e})") from None
        base_dir = root if root.is_dir() else root.parent
        dirs = [Path(images)] if images else []
        dirs += [base_dir / "JPEGImages", base_dir / "images", base_dir]
        return write_frames(frames, out, tool, src, dirs, empty, case, fps, fov)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
