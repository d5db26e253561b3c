"""Latency of LumenDetector.update() (preprocess + onnxruntime + mask + centre) for SF, MF and the
ensemble at 128 and 256 px, FP32 and INT8, against PyTorch eager on the same input.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/detector.py [--threads 1 2] [--iters 40]

Randomly initialised models (speed does not depend on the weights), default filters
(16, 32, 48, 64), camera frames 640x480 (the paper's camera) of the toy lumen scene.
Both runtimes run without busy-waiting threads (OMP_WAIT_POLICY=PASSIVE for torch, spinning off
for onnxruntime). Writes benchmarks/results/detector.json.
"""

from __future__ import annotations

import argparse
import json
import os

# No busy-waiting OpenMP workers: torch gets the same "spinning off" as the onnxruntime session,
# and a spinning torch thread cannot steal the core of the interleaved onnxruntime runs.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch

from deploy import LumenDetector
from lumenseg.data.toy import toy_frames
from lumenseg.export.export import ProbabilityModel, export_onnx
from lumenseg.export.folder import build_manifest, onnx_opset, save_onnx, write_manifest
from lumenseg.export.quantize import quantize_int8
from lumenseg.models import build_model

RESULTS = Path(__file__).resolve().parent / "results" / "detector.json"


def _stats(ts: list[tuple[float, float]]) -> dict:
    """Wall-time p50/p99/fps, and the p50 CPU time of the calling thread (with one thread, the
    compute a free core would need: a load-independent estimate)."""
    a = np.asarray([t[0] for t in ts]) * 1000.0
    c = np.asarray([t[1] for t in ts]) * 1000.0
    return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "fps": float(1000.0 / a.mean()), "thread_cpu_p50_ms": float(np.percentile(c, 50)),
            "n": len(a)}


def make_folder(model: torch.nn.Module, kind: str, size: int, folder: Path,
                calib: np.ndarray | None = None) -> Path:
    """Export ``model`` (fp32, or int8 when ``calib`` is given) to a model folder."""
    folder.mkdir(parents=True, exist_ok=True)
    proto = export_onnx(model, folder / "raw.onnx", 3, (size, size))
    m = build_manifest(T=3, height=size, width=size, model_kind=kind, opset=onnx_opset(proto),
                       source_run="benchmark (random init)", precision="fp32")
    save_onnx(proto, folder / "model.onnx", m)
    if calib is not None:
        proto = quantize_int8(folder / "model.onnx", calib, m["input_name"])
        m = dict(m, precision="int8")
        save_onnx(proto, folder / "model.onnx", m)
    (folder / "raw.onnx").unlink()
    write_manifest(folder, m)
    return folder


def _clock(fn) -> tuple[float, float]:
    """(wall s, calling-thread CPU s) of one call."""
    c0, t0 = time.thread_time(), time.perf_counter()
    fn()
    return time.perf_counter() - t0, time.thread_time() - c0


def bench_one(kind: str, size: int, frames: list[np.ndarray], tmp: Path, threads: int,
              iters: int) -> list[dict]:
    """Time fp32/int8 update() and inference and torch eager, interleaved (fair under load)."""
    from deploy.preprocess import preprocess_window

    torch.manual_seed(0)
    model = build_model(kind).eval()
    calib = np.concatenate([preprocess_window(frames[i:i + 3], size) for i in range(0, 24, 3)])
    folders = {p: make_folder(model, kind, size, tmp / f"{kind}{size}{p}",
                              calib if p == "int8" else None) for p in ("fp32", "int8")}
    dets = {p: LumenDetector(f, threads=threads) for p, f in folders.items()}
    wrapped = ProbabilityModel(model).eval()
    x_np = preprocess_window(frames[:3], size)
    x_t = torch.from_numpy(x_np)
    t_upd: dict = {p: [] for p in dets}
    t_inf: dict = {p: [] for p in dets}
    t_eager: list[tuple[float, float]] = []
    with torch.inference_mode():
        for i in range(-3, iters):  # 3 warm-up rounds
            for p, d in dets.items():
                u = _clock(lambda d=d, i=i: d.update(frames[i % len(frames)]))
                f = _clock(lambda d=d: d.predict(x_np))
                if i >= 0:
                    t_upd[p].append(u)
                    t_inf[p].append(f)
            if i < 0 or i % 2 == 0:  # eager is slow: every other round
                e = _clock(lambda: wrapped(x_t))
                if i >= 0:
                    t_eager.append(e)
    rows = [{"kind": kind, "size": size, "precision": p, "runtime": "onnxruntime",
             "update": _stats(t_upd[p]), "inference": _stats(t_inf[p]),
             "model_bytes": os.path.getsize(folders[p] / "model.onnx")} for p in dets]
    eager = _stats(t_eager)
    rows.append({"kind": kind, "size": size, "precision": "fp32", "runtime": "torch-eager",
                 "inference": eager,
                 "ort_speedup_inference": eager["p50_ms"] / rows[0]["inference"]["p50_ms"],
                 "ort_speedup_update": eager["p50_ms"] / rows[0]["update"]["p50_ms"]})
    return rows


def markdown_table(result: dict) -> str:
    """The README table: update() wall p50/p99 and fps for FP32 and INT8, the thread CPU time
    (1 thread only), and the ratio of torch eager to onnxruntime inference."""
    lines = ["| threads | model | input | FP32 update p50 / p99 (ms) | FP32 fps | INT8 update p50 / "
             "p99 (ms) | INT8 fps | update CPU p50 FP32 / INT8 (ms) | torch eager p50 (ms) | "
             "eager / ORT |", "|---|---|---|---|---|---|---|---|---|---|"]
    rows = result["rows"]
    for r in rows:
        if r["runtime"] != "torch-eager":
            continue
        key = (r["threads"], r["kind"], r["size"])
        by = {q["precision"]: q for q in rows if q["runtime"] == "onnxruntime"
              and (q["threads"], q["kind"], q["size"]) == key}
        f, i = by["fp32"]["update"], by["int8"]["update"]
        cpu = (f"{f['thread_cpu_p50_ms']:.1f} / {i['thread_cpu_p50_ms']:.1f}" if key[0] == 1
               else "n/a")
        lines.append(f"| {key[0]} | {key[1]} | {key[2]}x{key[2]} | {f['p50_ms']:.1f} / "
                     f"{f['p99_ms']:.1f} | {f['fps']:.0f} | {i['p50_ms']:.1f} / {i['p99_ms']:.1f} | "
                     f"{i['fps']:.0f} | {cpu} | {r['inference']['p50_ms']:.1f} | "
                     f"x{r['ort_speedup_inference']:.1f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2],
                   help="onnxruntime and torch intra-op threads (one pass each)")
    p.add_argument("--iters", type=int, default=40)
    p.add_argument("--sizes", type=int, nargs="+", default=[128, 256])
    p.add_argument("--kinds", nargs="+", default=["sf", "mf", "ensemble"])
    p.add_argument("--camera", default="640x480", help="camera frame WxH px")
    p.add_argument("--note", default="", help="free text stored in the JSON (e.g. machine load)")
    p.add_argument("--out", type=Path, default=RESULTS)
    p.add_argument("--table", type=Path, default=None,
                   help="only print the Markdown table of an existing result JSON")
    a = p.parse_args(argv)
    if a.table is not None:
        print(markdown_table(json.loads(a.table.read_text())))
        return 0
    cw, ch = (int(v) for v in a.camera.lower().split("x"))
    frames, _ = toy_frames(48, (ch, cw), np.random.default_rng(0))
    load0 = os.getloadavg()
    rows = []
    with tempfile.TemporaryDirectory(prefix="lumenseg-bench-") as tmp:
        for threads in a.threads:
            torch.set_num_threads(threads)
            for size in a.sizes:
                for kind in a.kinds:
                    for r in bench_one(kind, size, frames, Path(tmp), threads, a.iters):
                        rows.append({"threads": threads, **r})
                        u = r.get("update")
                        print(f"t{threads} {kind:8s} {size:3d} {r['precision']} {r['runtime']:11s} "
                              + (f"update p50 {u['p50_ms']:6.2f} ms p99 {u['p99_ms']:6.2f} ms "
                                 f"{u['fps']:6.1f} fps | " if u else "")
                              + f"inference p50 {r['inference']['p50_ms']:6.2f} ms", flush=True)
    result = {"benchmark": "deploy.LumenDetector.update", "camera": [cw, ch],
              "threads": a.threads, "iters": a.iters, "onnxruntime": ort.__version__,
              "torch": torch.__version__, "onnx": onnx.__version__,
              "cpu": platform.processor() or platform.machine(), "cpu_count": os.cpu_count(),
              "loadavg_start": load0, "loadavg_end": os.getloadavg(), "note": a.note,
              "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
              "rows": rows}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    tmp_out = a.out.with_suffix(".json.tmp")
    tmp_out.write_text(json.dumps(result, indent=2) + "\n")
    os.replace(tmp_out, a.out)
    print(markdown_table(result))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
