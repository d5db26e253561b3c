"""One annotated frame (file, size, polygons, masks), the checks of its vertices, the rasteriser
(``cv2.fillPoly`` with sub-pixel vertices, the union of the regions) and the shapes the tools
write as parameters (ellipse, rectangle), shared by the readers of this package."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from lumenseg.data.format import DatasetError

log = logging.getLogger("lumenseg.data")

_SHIFT = 4  # fixed-point bits for cv2.fillPoly: vertices at 1/16 px


@dataclass
class Frame:
    """One annotated image: its file name, size (h, w) if the export says, and its regions.

    ``polygons``: arrays (N, 2) of (x, y) px; ``masks``: full-size {0,1} masks (RLE, mask PNGs);
    ``where``: for each polygon, the file and region it came from (for error messages).
    """

    file: str
    size: tuple[int, int] | None = None
    polygons: list[np.ndarray] = field(default_factory=list)
    masks: list[np.ndarray] = field(default_factory=list)
    image: np.ndarray | None = None  # an image embedded in the export (labelme imageData)
    where: list[str] = field(default_factory=list)

    def add_polygon(self, pts: object, where: str) -> None:
        """Append a polygon (N x 2 numbers, x y px) after checking every vertex is finite."""
        self.polygons.append(polygon(pts, where))
        self.where.append(where)

    @property
    def n_regions(self) -> int:
        return len(self.polygons) + len(self.masks)


def polygon(pts: object, where: str) -> np.ndarray:
    """``pts`` as a float64 (N, 2) array of (x, y) px; DatasetError naming ``where`` unless it is
    a list of numeric pairs with every coordinate finite."""
    try:
        a = np.asarray(pts, np.float64)
    except (TypeError, ValueError, OverflowError):
        raise DatasetError(f"{where}: vertices must be numbers (x, y) px, got "
                           f"{str(pts)[:80]}") from None
    if a.size == 0:
        return a.reshape(0, 2)
    if a.ndim != 2 or a.shape[1] != 2:
        raise DatasetError(f"{where}: vertices must be (x, y) pairs, got shape {list(a.shape)}")
    if not np.isfinite(a).all():
        k = int(np.flatnonzero(~np.isfinite(a).all(axis=1))[0])
        raise DatasetError(f"{where}: vertex {k} is {a[k].tolist()}: coordinates must be finite")
    return a


def check_inside(pts: np.ndarray, shape: tuple[int, int], where: str) -> None:
    """The clipping rule: vertices inside the image are drawn as they are; a vertex outside it
    but within one image size of its border is a warning (the rasteriser cuts the region at the
    border); one farther out is a DatasetError naming ``where``."""
    if len(pts) == 0:
        return
    h, w = shape
    x, y = pts[:, 0], pts[:, 1]
    far = (x < -w) | (x > 2 * w) | (y < -h) | (y > 2 * h)
    if far.any():
        k = int(np.flatnonzero(far)[0])
        raise DatasetError(f"{where}: vertex {k} at {pts[k].tolist()} px is far outside the "
                           f"{w}x{h} image (more than one image size beyond its border)")
    out = (x < 0) | (x > w) | (y < 0) | (y > h)
    if out.any():
        log.warning("warning: %s: %d vertex(es) outside the %dx%d image; the region is cut at "
                    "the image border", where, int(out.sum()), w, h)


def rasterise(frame: Frame, shape: tuple[int, int]) -> np.ndarray:
    """The union of a frame's regions as a uint8 {0,1} mask of ``shape`` (h, w); vertices are
    checked with ``check_inside`` first."""
    out = np.zeros(shape, np.uint8)
    for k, p in enumerate(frame.polygons):
        where = frame.where[k] if k < len(frame.where) else f"{frame.file} region {k}"
        check_inside(polygon(p, where), shape, where)
    polys = [np.round(np.asarray(p, np.float64) * (1 << _SHIFT)).astype(np.int32)
             for p in frame.polygons if len(p) >= 3]
    if polys:
        cv2.fillPoly(out, polys, 1, lineType=cv2.LINE_8, shift=_SHIFT)
    for m in frame.masks:
        if m.shape != shape:
            raise DatasetError(f"{frame.file}: region mask {m.shape} but image {shape}")
        out |= (m > 0).astype(np.uint8)
    return out


# --- shapes and region fields ----------------------------------------------------------------

def ellipse(cx: float, cy: float, rx: float, ry: float, theta_rad: float = 0.0) -> np.ndarray:
    """An ellipse of centre (cx, cy) px, semi-axes rx, ry px, turned by theta_rad, as 72 vertices."""
    t = np.linspace(0.0, 2.0 * np.pi, 72, endpoint=False)
    x, y = rx * np.cos(t), ry * np.sin(t)
    c, s = np.cos(theta_rad), np.sin(theta_rad)
    return np.stack([cx + c * x - s * y, cy + s * x + c * y], axis=1)


def rect(x: float, y: float, w: float, h: float) -> np.ndarray:
    """The rectangle of top-left corner (x, y) px and size w x h px as 4 vertices."""
    return np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]], np.float64)


def number(obj: dict, key: str, where: str, min_value: float | None = None) -> float:
    """``obj[key]`` as a finite float (>= ``min_value`` if given); DatasetError naming the key."""
    if key not in obj:
        raise DatasetError(f"{where}: region without key {key!r}")
    v = obj[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise DatasetError(f"{where}: {key} = {str(v)[:40]!r}, expected a finite number")
    if min_value is not None and v < min_value:
        raise DatasetError(f"{where}: {key} = {v!r}, expected >= {min_value:g}")
    return float(v)


def label_matches(attrs: object, label: str | None) -> bool:
    """Whether a region's attributes carry ``label`` (as a key or a value); any region when None."""
    if label is None:
        return True
    if not isinstance(attrs, dict):
        return False
    return label in {str(v) for v in attrs.values()} or label in attrs
