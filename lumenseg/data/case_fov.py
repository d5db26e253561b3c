"""The field of view (FOV) of imported cases: detected per video or given, applied to the labels,
recorded in ``case.json``, and re-applied to every label the training reads.

Pixels outside the endoscope's FOV (its black circular or octagonal border) are never lumen. Every
importer (video, flat, CVC, the annotation tools) takes ``fov``:

- ``"auto"`` (default): detected per video with ``deploy.fov.detect.detect_fov`` (the per-pixel maximum
  over up to 16 frames spread over the video; stills: over up to 16 images of the same size);
- a spec (camera config): ``{"kind": "circle"|"octagon", "cx", "cy", "r"}`` px,
  ``{"kind": "polygon", "points", "height", "width"}``, or ``{"kind": "none"}``;
- ``None``: labels kept as drawn, nothing recorded.

``case.json["fov"]`` records the FOV as a spec (a detected one as the polygon of its outline, see
``deploy.fov.shapes.fov_to_spec``) plus ``"source"`` (``detected`` + ``detected_from`` frames, or
``given``); ``case_fov_mask`` reads it back (or a synthetic case's ``camera.border``) so
``SequenceDataset`` clears labels outside it even in a mask edited after the import.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from deploy.fov.detect import detect_fov
from deploy.fov.shapes import fov_from_spec, fov_to_spec, scope_border
from lumenseg.data.format import DatasetError

FOV_SAMPLE = 16  # frames per video the detection looks at, spread evenly over the video


def parse_fov_option(value: str | dict | None) -> str | dict | None:
    """The importers' ``--fov`` value: ``auto``, ``none``, a JSON spec, or a JSON/YAML file
    holding one (a camera config: the spec itself or under a ``fov`` key)."""
    if value is None or isinstance(value, dict):
        return value
    v = str(value).strip()
    if v == "auto":
        return "auto"
    if v in ("none", "off", ""):
        return None
    if v.startswith("{"):
        try:
            spec = json.loads(v)
        except json.JSONDecodeError as e:
            raise DatasetError(f"--fov {v!r}: not valid JSON ({e})") from None
    else:
        p = Path(v)
        if not p.is_file():
            raise DatasetError(f"--fov {v!r}: expected auto, none, a JSON spec or a camera config "
                               "file (.json/.yaml)")
        try:
            if p.suffix.lower() in (".yaml", ".yml"):
                from omegaconf import OmegaConf

                spec = OmegaConf.to_container(OmegaConf.load(p), resolve=True)
            else:
                spec = json.loads(p.read_text())
        except Exception as e:  # any parse failure is a bad file
            raise DatasetError(f"{p}: unreadable camera config ({e})") from None
        if isinstance(spec, dict) and isinstance(spec.get("fov"), dict):
            spec = spec["fov"]
    if not isinstance(spec, dict) or "kind" not in spec:
        raise DatasetError(f"--fov {v!r}: expected a mapping with 'kind' (circle, octagon, "
                           "polygon or none)")
    check_spec(spec, f"--fov {v!r}")
    return spec


def check_spec(spec: dict, where: str) -> None:
    try:
        fov_from_spec(spec, (int(spec.get("height", 8)), int(spec.get("width", 8))))
    except (ValueError, TypeError, KeyError) as e:
        raise DatasetError(f"{where}: bad field-of-view spec ({e})") from None


def spread(items: Sequence, n: int = FOV_SAMPLE) -> list:
    """Up to ``n`` items spread evenly over ``items`` (first and last included)."""
    if len(items) <= n:
        return list(items)
    idx = np.unique(np.round(np.linspace(0, len(items) - 1, n)).astype(int))
    return [items[i] for i in idx]


def fov_of_frames(frames_bgr: Sequence[np.ndarray], fov: str | dict | None
                  ) -> tuple[np.ndarray | None, dict | None]:
    """(FOV mask uint8 {0,1} or None, the case.json record or None) for one video's frames."""
    if fov is None or not frames_bgr:
        return None, None
    shape = frames_bgr[0].shape[:2]
    if isinstance(fov, dict):
        check_spec(fov, "fov")
        mask = fov_from_spec(fov, shape)
        return mask, {**fov, "source": "given", "fraction": round(float(mask.mean()), 4)}
    if fov != "auto":
        raise DatasetError(f"fov={fov!r}: expected 'auto', None or a spec with 'kind'")
    sample = spread([f for f in frames_bgr if f.shape[:2] == shape])
    mask = detect_fov(sample)
    if not mask.any():  # nothing lit in any sampled frame: no border known, labels kept
        mask = np.ones(shape, np.uint8)
    return mask, {**fov_to_spec(mask), "source": "detected", "detected_from": len(sample)}


def clear_outside(masks: Sequence[np.ndarray], fov: np.ndarray | None) -> list[np.ndarray]:
    """Masks with every pixel outside ``fov`` set to 0 (unchanged when fov is None)."""
    if fov is None:
        return list(masks)
    return [((np.asarray(m) > 0) & (fov > 0)).astype(np.uint8) for m in masks]


def case_fov_mask(meta: dict, shape: tuple[int, int]) -> np.ndarray | None:
    """The FOV of a case (uint8 {0,1} at ``shape``) from its case.json, or None (no border
    known): ``fov`` (the importers' record) or, for synthetic cases, ``camera.border``."""
    spec = meta.get("fov")
    if isinstance(spec, dict) and spec.get("kind") not in (None, "none"):
        return fov_from_spec(spec, shape)
    cam = meta.get("camera")
    if isinstance(cam, dict) and cam.get("border") not in (None, "none"):
        return (~scope_border(shape, str(cam["border"]), float(cam.get("border_radius", 0.8))
                              )).astype(np.uint8)
    return None
