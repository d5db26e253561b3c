"""COCO instances JSON: polygons and RLE masks (checked before pycocotools decodes them)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from lumenseg.data.annotations.frame import Frame
from lumenseg.data.format import DatasetError
from lumenseg.data.limits import check_size, load_json


def _rle(seg: dict, h: int, w: int, where: str) -> dict:
    """A COCO RLE checked before decoding: ``size`` [h, w] of its image, ``counts`` a list of
    non-negative integers summing to h * w, or a compressed string."""
    size = seg.get("size", [h, w])
    if not isinstance(size, list) or size != [h, w]:
        raise DatasetError(f"{where}: RLE size {str(size)[:40]} but image {h}x{w}")
    counts = seg["counts"]
    if isinstance(counts, list):
        if not all(isinstance(c, int) and not isinstance(c, bool) and c >= 0 for c in counts):
            bad = next(c for c in counts if not (isinstance(c, int) and not isinstance(c, bool)
                                                 and c >= 0))
            raise DatasetError(f"{where}: RLE counts hold {str(bad)[:40]!r}; expected "
                               "non-negative integers")
        if sum(counts) != h * w:
            raise DatasetError(f"{where}: RLE counts sum to {sum(counts)}, the image has "
                               f"{h}x{w} = {h * w} px")
        return {"counts": counts, "size": [h, w]}
    if isinstance(counts, str):
        return {"counts": counts.encode(), "size": [h, w]}
    raise DatasetError(f"{where}: RLE counts must be a list of integers or a string")


def read_coco(path: Path, label: str | None = None) -> dict[str, Frame]:
    """A COCO instances JSON: polygons (lists of x, y) and RLE (``counts`` list or string, via
    pycocotools); every image listed is a frame, those without annotations are unannotated."""
    from pycocotools import mask as cocomask  # the reference RLE codec (kept by the COCO team)

    obj = load_json(path, "COCO JSON")
    if not isinstance(obj, dict) or not isinstance(obj.get("images"), list):
        raise DatasetError(f"{path}: not a COCO JSON with an 'images' list")
    images, anns = obj["images"], obj.get("annotations", [])
    if not isinstance(anns, list) or not isinstance(obj.get("categories", []), list):
        raise DatasetError(f"{path}: keys 'annotations' and 'categories' must be lists")
    cats = {c.get("id"): c.get("name") for c in obj.get("categories", []) if isinstance(c, dict)}
    if label is not None and label not in cats.values():
        raise DatasetError(f"{path}: no category named {label!r} (have {sorted(map(str, cats.values()))})")
    by_id: dict[int, Frame] = {}
    for k, im in enumerate(images):
        where = f"{path} images[{k}]"
        if not isinstance(im, dict) or not isinstance(im.get("file_name"), str) \
                or "id" not in im:
            raise DatasetError(f"{where}: expected an object with 'id', 'file_name' (a string), "
                               "'height', 'width'")
        size = check_size(im.get("height"), im.get("width"), f"{where} height/width")
        by_id[im["id"]] = Frame(im["file_name"], size)
    for a in anns:
        if not isinstance(a, dict) or "image_id" not in a:
            raise DatasetError(f"{path}: an annotation must be an object with an 'image_id'")
        where = f"{path} annotation {str(a.get('id'))[:20]}"
        fr = by_id.get(a["image_id"]) if isinstance(a["image_id"], (int, str)) else None
        if fr is None:
            raise DatasetError(f"{where}: image_id {str(a['image_id'])[:20]} not in 'images'")
        if label is not None and cats.get(a.get("category_id")) != label:
            continue
        seg = a.get("segmentation")
        h, w = fr.size
        if isinstance(seg, list):
            for j, s in enumerate(seg):
                if not isinstance(s, list) or len(s) % 2:
                    raise DatasetError(f"{where} polygon {j}: expected a flat list x1, y1, x2, "
                                       "y2, ...")
                if len(s) >= 6:
                    fr.add_polygon([s[i:i + 2] for i in range(0, len(s), 2)],
                                   f"{where} polygon {j}")
        elif isinstance(seg, dict) and "counts" in seg:
            rle = _rle(seg, h, w, where)
            if isinstance(rle["counts"], list):
                rle = cocomask.frPyObjects(rle, h, w)
            with warnings.catch_warnings():  # pycocotools 2.0.x vs numpy 2 copy-keyword notice
                warnings.simplefilter("ignore", DeprecationWarning)
                try:
                    fr.masks.append(cocomask.decode(rle).astype(np.uint8))
                except (ValueError, TypeError, OverflowError) as e:
                    raise DatasetError(f"{where}: undecodable RLE ({e})") from None
        else:
            raise DatasetError(f"{where}: segmentation must be a polygon list or an RLE dict")
    return {f.file: f for f in by_id.values()}
