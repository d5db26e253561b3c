"""Show a model's lumen detection on a video, a camera, a folder of frames or a glob as an
annotated video, with a per-frame CSV and JSON beside it.

    python -m deploy MODEL SOURCE [--out annotated.mp4] [--max-frames N]

SOURCE: a video file, a camera index (0, 1, ...), a folder of frames or a quoted glob
("clip/*.png"; frames in natural name order, all of one size; deploy/sources.py). Writes
``<out>.mp4`` (every frame at its own size, never cropped), ``<out>.csv`` and ``<out>.json``
(per frame: frame, name, found, reason, centre px, raw centre px, area, latency ms). Green
contour: the lumen's outline over the frame (the tissue stays visible); small red dot: this
frame's centre; green cross: the filtered centre (moving average of 4); white cross: the image
centre. A rejected mask ("no lumen": too large, low confidence; deploy/decision.py) is outlined in
red with the reason. ``MODEL`` may be ``reference`` (models/reference/). Torch-free.
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import sys
from pathlib import Path

import cv2
import numpy as np

from deploy.detector import Detection, LumenDetector
from deploy.plumbing.commands import ArgumentParser, argparse_command
from deploy.plumbing.fileio import write_json_atomic, write_text_atomic
from deploy.sources import fps_of, iter_frames, kind_of, stem_of

COLUMNS = ("frame", "name", "found", "reason", "center_x_px", "center_y_px", "raw_center_x_px",
           "raw_center_y_px", "area", "latency_ms")


def annotate(frame_bgr: np.ndarray, det: Detection) -> np.ndarray:
    """Draw a detection on a copy of the frame (same size): the mask's contour, not a fill."""
    out = frame_bgr.copy()
    h, w = out.shape[:2]
    th = max(2, w // 320)  # px: visible on small frames, thin on HD
    if det.mask is not None and det.mask.any():
        colour = (0, 255, 0) if det.found else (0, 0, 255)  # green: the lumen; red: rejected
        contours, _ = cv2.findContours(det.mask.astype(np.uint8), cv2.RETR_LIST,
                                       cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(out, contours, -1, colour, th, cv2.LINE_AA)
    s = max(4, w // 40)
    cv2.drawMarker(out, (w // 2, h // 2), (255, 255, 255), cv2.MARKER_CROSS, s, 1)
    if det.center is not None:
        cv2.drawMarker(out, tuple(int(round(v)) for v in det.center), (0, 255, 0),
                       cv2.MARKER_CROSS, 2 * s, 2)
    if det.raw_center is not None:
        cv2.circle(out, tuple(int(round(v)) for v in det.raw_center), max(2, s // 4),
                   (0, 0, 255), -1)
    reason = getattr(det, "reason", "")
    text = (f"area {100 * det.area:.1f}%  {1000 * det.latency_s:.1f} ms" if det.found
            else f"no lumen: {reason or '?'} (area {100 * det.area:.1f}%)  "
                 f"{1000 * det.latency_s:.1f} ms")
    cv2.putText(out, text, (5, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1,
                cv2.LINE_AA)
    return out


def frame_row(index: int, name: str, det: Detection) -> dict:
    """One row of the per-frame table (centres in camera px, None when not found)."""
    c, r = det.center, det.raw_center
    return {"frame": index, "name": name, "found": bool(det.found), "reason": det.reason,
            "center_x_px": None if c is None else round(float(c[0]), 2),
            "center_y_px": None if c is None else round(float(c[1]), 2),
            "raw_center_x_px": None if r is None else round(float(r[0]), 2),
            "raw_center_y_px": None if r is None else round(float(r[1]), 2),
            "area": round(float(det.area), 6), "latency_ms": round(1000 * det.latency_s, 3)}


def table_paths(out: Path) -> tuple[Path, Path]:
    """The CSV and JSON written beside the annotated video ``out``."""
    return out.with_suffix(".csv"), out.with_suffix(".json")


def default_out(source: str) -> Path:
    """<video>_annotated.mp4 beside a video, <folder>_annotated.mp4 beside a folder (or a glob's
    folder), camera<i>_annotated.mp4 here for a camera."""
    kind = kind_of(source)
    if kind == "camera":
        return Path(f"camera{source}_annotated.mp4")
    base = Path(source).parent if kind == "glob" else Path(source)
    if kind == "folder":
        base = base.resolve()
    return base.with_name(stem_of(source) + "_annotated.mp4")


def run(model: str, source: str, out: Path, threads: int | None = None,
        max_frames: int | None = None, backend: str = "auto", precision: str = "auto",
        tta: str = "none") -> dict:
    """Annotate every frame of ``source`` into ``out`` (mp4) and write the per-frame CSV/JSON
    beside it (all written atomically, nothing left on bad input); return stats."""
    det = LumenDetector(model, threads=threads, backend=backend, precision=precision, tta=tta)
    fps = fps_of(source)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.stem}.tmp{out.suffix or '.mp4'}"
    writer = None
    rows: list[dict] = []
    reasons: dict[str, int] = {}
    try:
        for fr in iter_frames(source, max_frames=max_frames):
            d = det.update(fr.image)
            if writer is None:
                h, w = fr.image.shape[:2]
                writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
                if not writer.isOpened():
                    raise OSError(f"{tmp}: cannot write video")
            writer.write(annotate(fr.image, d))
            rows.append(frame_row(fr.index, fr.name, d))
            reasons[d.reason] = reasons.get(d.reason, 0) + 1
        if writer is not None:
            writer.release()
            writer = None
        if not rows:
            raise ValueError(f"no frames could be read from {source!r}")
        csv_path, json_path = table_paths(out)
        buf = io.StringIO()
        wr = csv.DictWriter(buf, COLUMNS, lineterminator="\n")
        wr.writeheader()
        wr.writerows({k: "" if v is None else v for k, v in r.items()} for r in rows)
        stats = {"frames": len(rows), "found_fraction": sum(r["found"] for r in rows) / len(rows),
                 "latency_p50_ms": float(np.median([r["latency_ms"] for r in rows])),
                 "reasons": reasons, "out": str(out), "runtime": det.runtime,
                 "csv": str(csv_path), "json": str(json_path)}
        write_text_atomic(csv_path, buf.getvalue())
        write_json_atomic(json_path, {"model": str(model), "source": str(source), "fps": fps,
                                      "columns": list(COLUMNS), **stats, "rows": rows},
                          sort_keys=False)
        os.replace(tmp, out)
    finally:
        if writer is not None:
            writer.release()
        tmp.unlink(missing_ok=True)
    return stats


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog="python -m deploy", description=__doc__.split("\n\n")[0])
    p.add_argument("model", help="exported model folder (model.onnx + manifest.json), .onnx, "
                   "or reference")
    p.add_argument("source", help="video file, camera index (0, 1, ...), folder of frames or a "
                   "quoted glob")
    p.add_argument("--out", type=Path, default=None,
                   help="annotated video (default: <video|folder>_annotated.mp4, or "
                        "camera<i>_annotated.mp4); the .csv and .json go beside it")
    p.add_argument("--threads", type=int, default=None, help="inference threads (default 1)")
    p.add_argument("--max-frames", type=int, default=None, help="stop after N frames")
    p.add_argument("--backend", default="auto", help="auto | onnxruntime | openvino")
    p.add_argument("--precision", default="auto", help="auto | fp32 | bf16 | int8")
    p.add_argument("--tta", default="none",
                   help="none | hflip | hvflip: flip test-time augmentation (2x / 4x the inference)")
    return p


def _run(a: argparse.Namespace) -> None:
    out = a.out or default_out(a.source)
    stats = run(a.model, a.source, out, a.threads, a.max_frames, a.backend, a.precision,
                a.tta)
    print(f"{stats['frames']} frames, lumen found in {100 * stats['found_fraction']:.0f}%, "
          f"p50 {stats['latency_p50_ms']:.1f} ms/frame ({stats['runtime']}) -> {stats['out']}, "
          f"per frame: {stats['csv']}, {stats['json']}")
    misses = {k: v for k, v in stats["reasons"].items() if k != "ok"}
    if misses:
        print("no lumen: " + ", ".join(f"{k} {v}" for k, v in sorted(misses.items())))


def main(argv: list[str] | None = None) -> int:
    """Exit codes (deploy/plumbing/commands.py): 2 a bad model folder, manifest, option or source
    (a video or camera that cannot be opened or has no frames, a folder with an unreadable image
    or frames of different sizes)."""
    return argparse_command(_parser(), _run, argv)


if __name__ == "__main__":
    sys.exit(main())
