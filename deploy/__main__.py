"""Show a model's lumen detection on a video or a camera as an annotated video.

    python -m deploy MODEL_FOLDER VIDEO_OR_CAMERA_INDEX [--out annotated.mp4] [--max-frames N]

Green overlay: the mask; small red dot: this frame's centre; green cross: the filtered centre
(moving average of 4); white cross: the image centre. A rejected mask ("no lumen": too large,
low confidence; deploy/decision.py) is drawn in red with the reason. ``MODEL_FOLDER`` may be
``reference`` (models/reference/). Torch-free.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import cv2
import numpy as np

from deploy.detector import Detection, LumenDetector
from deploy.plumbing.commands import ArgumentParser, argparse_command


def annotate(frame_bgr: np.ndarray, det: Detection) -> np.ndarray:
    """Draw a detection on a copy of the frame."""
    out = frame_bgr.copy()
    h, w = out.shape[:2]
    if det.mask is not None and det.mask.any():
        colour = np.zeros_like(out)
        colour[..., 1 if det.found else 2] = 255  # green: the lumen; red: a rejected mask
        sel = det.mask.astype(bool)
        out[sel] = (0.6 * out[sel] + 0.4 * colour[sel]).astype(np.uint8)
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


def open_source(source: str) -> cv2.VideoCapture:
    """A video file path or a camera index ("0", "1", ...)."""
    cap = cv2.VideoCapture(int(source)) if source.isdigit() else cv2.VideoCapture(source)
    if not cap.isOpened():
        what = "camera index" if source.isdigit() else "video file"
        raise ValueError(f"cannot open {what} {source!r}")  # bad input: exit 2
    return cap


def run(model: str, source: str, out: Path, threads: int | None = None,
        max_frames: int | None = None, backend: str = "auto", precision: str = "auto",
        tta: str = "none") -> dict:
    """Annotate every frame of ``source`` into ``out`` (mp4, written atomically); return stats."""
    det = LumenDetector(model, threads=threads, backend=backend, precision=precision, tta=tta)
    cap = open_source(source)
    fps = cap.get(cv2.CAP_PROP_FPS)
    fps = fps if fps and np.isfinite(fps) and fps > 0 else 10.0
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.stem}.tmp{out.suffix or '.mp4'}"
    writer = None
    n = found = 0
    lat: list[float] = []
    reasons: dict[str, int] = {}
    try:
        while max_frames is None or n < max_frames:
            ok, frame = cap.read()
            if not ok:
                break
            d = det.update(frame)
            if writer is None:
                h, w = frame.shape[:2]
                writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
                if not writer.isOpened():
                    raise SystemExit(f"error: cannot write video {tmp}")
            writer.write(annotate(frame, d))
            n += 1
            found += d.found
            reasons[d.reason] = reasons.get(d.reason, 0) + 1
            lat.append(d.latency_s)
    finally:
        cap.release()
        if writer is not None:
            writer.release()
    if n == 0:
        tmp.unlink(missing_ok=True)
        raise ValueError(f"no frames could be read from {source!r}")
    os.replace(tmp, out)
    return {"frames": n, "found_fraction": found / n, "latency_p50_ms": 1000 * float(np.median(lat)),
            "reasons": reasons, "out": str(out), "runtime": det.runtime}


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog="python -m deploy", description=__doc__.split("\n\n")[0])
    p.add_argument("model", help="exported model folder (model.onnx + manifest.json) or .onnx")
    p.add_argument("source", help="video file or camera index (0, 1, ...)")
    p.add_argument("--out", type=Path, default=None,
                   help="annotated video (default: <video>_annotated.mp4, or camera<i>_annotated.mp4)")
    p.add_argument("--threads", type=int, default=None, help="inference threads (default 1)")
    p.add_argument("--max-frames", type=int, default=None, help="stop after N frames")
    p.add_argument("--backend", default="auto", help="auto | onnxruntime | openvino")
    p.add_argument("--precision", default="auto", help="auto | fp32 | bf16 | int8")
    p.add_argument("--tta", default="none",
                   help="none | hflip | hvflip: flip test-time augmentation (2x / 4x the inference)")
    return p


def _run(a: argparse.Namespace) -> None:
    out = a.out or (Path(f"camera{a.source}_annotated.mp4") if a.source.isdigit()
                    else Path(a.source).with_name(Path(a.source).stem + "_annotated.mp4"))
    stats = run(a.model, a.source, out, a.threads, a.max_frames, a.backend, a.precision,
                a.tta)
    print(f"{stats['frames']} frames, lumen found in {100 * stats['found_fraction']:.0f}%, "
          f"p50 {stats['latency_p50_ms']:.1f} ms/frame ({stats['runtime']}) -> {stats['out']}")
    misses = {k: v for k, v in stats["reasons"].items() if k != "ok"}
    if misses:
        print("no lumen: " + ", ".join(f"{k} {v}" for k, v in sorted(misses.items())))


def main(argv: list[str] | None = None) -> int:
    """Exit codes (deploy/plumbing/commands.py): 2 a bad model folder, manifest, option or video source
    (one that cannot be opened or has no frames)."""
    return argparse_command(_parser(), _run, argv)


if __name__ == "__main__":
    sys.exit(main())
