"""Exported models in ``lumenseg-evaluate``: a model folder (model.onnx + manifest.json, e.g.
``models/reference``), ``reference`` or a ``.onnx``, given as ``model_path=`` or as a value of
``evaluate.models``, scored through ``deploy.LumenDetector``: the rig's own path (its runtime,
field of view and "no lumen" rule), one detector per case fed the case's frames in video order
(reset between cases). A frame the rule rejects counts as an empty prediction (the robot is told
"no lumen"), and its row says ``found: false`` with the reason.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from deploy.detector import LumenDetector
from deploy.manifest import MANIFEST_NAME
from deploy.reference import REFERENCE_NAME, resolve_model_path
from deploy.sources import read_image


def is_model_folder(spec: object) -> bool:
    """True for ``reference``, a folder holding a manifest.json, or an ``.onnx`` file path."""
    s = str(spec)
    p = Path(s)
    return (s == REFERENCE_NAME or s.endswith(".onnx")
            or (p.is_dir() and (p / MANIFEST_NAME).is_file()))


def model_key(spec: str) -> str:
    """The report's name of a ``model_path=`` model: ``reference``, the folder's or file's stem."""
    p = Path(str(spec))
    if str(spec) == REFERENCE_NAME:
        return REFERENCE_NAME
    if p.suffix == ".onnx":
        return p.stem if p.stem != "model" else p.resolve().parent.name
    return p.resolve().name or "model"


def detector_entry(key: str, spec: str) -> dict:
    """The evaluation entry of an exported model (opened now: a bad folder fails preflight)."""
    path = resolve_model_path(spec)
    det = LumenDetector(path)
    return {"kind": "detector", "detector": det, "path": det.onnx_path, "spec": str(spec),
            "meta": {"kind": det.manifest.get("model_kind", "model"),
                     "image_size": [det.size[0], det.size[1]], "T": det.T,
                     "threshold": det.threshold, "runtime": det.runtime}}


def predict_detector(entry: dict, ds, items: Sequence[tuple[str, int]]
                     ) -> Iterator[tuple[tuple[str, int], np.ndarray, bool, str]]:
    """Yield ((case, frame), frame-size {0,1} mask (empty when not found), found, reason) in
    video order, one detector reset per case."""
    det, last = entry["detector"], None
    for c, f in sorted(items):
        if c != last:
            det.reset()
            last = c
        img = read_image(ds.case(c).image_path(f))
        d = det.update(img)
        mask = d.mask if d.found else np.zeros(img.shape[:2], np.uint8)
        yield (c, f), (mask > 0).astype(np.uint8), bool(d.found), d.reason
