"""Latency of LumenDetector.update() (preprocess + inference + mask + centre) for every runtime
side by side: onnxruntime FP32 / INT8, OpenVINO FP32 / bf16 / INT8 (onnxruntime's static QDQ
file and NNCF's), and PyTorch eager FP32 and bf16 autocast, timed in one interleaved loop.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/detector.py --model reference [--threads 1 2]
        [--iters 60] [--int8 FILE]                      # the shipped model (issue 29)
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/detector.py [--threads 1 2] [--iters 40]
        [--sizes 128 256] [--kinds ensemble] [--runtimes NNCF before] [--no-eager]

``--model FOLDER`` (e.g. ``reference``): that model folder's runtimes whose export check passed
(plus ``--int8 FILE``, an INT8 candidate timed only, marked as such), each on 1 and 2 threads,
with update() p50/p99, inference p50, the achieved GMAC/s (the graph's Conv MACs, counted once
from the ONNX file, over the inference p50) next to this CPU's peak (cores x FMA lanes x the
clock measured by an FMA-bound loop, benchmarks/compute_peak.py; the nominal clock beside it),
and the overhead outside inference (update() with the session replaced by one returning a
fixed probability map of the model, per post-processing path).

Every runtime runs with LumenDetector's defaults (postprocess="camera"; members="auto": with
OpenVINO and 2+ threads the two members in parallel, else the one graph); the fastest (OpenVINO
INT8, NNCF) also with postprocess="network", with members="graph", with both parallel members
and post=network, and as the code before the speed work ("legacy": benchmarks/legacy_detector.py,
one graph), so old-vs-new update() is a same-run ratio.

Randomly initialised models (speed does not depend on the weights), default filters
(16, 32, 48, 64), camera frames 640x480 (the paper's camera) of the toy lumen scene. Every
runtime's masks are compared with onnxruntime FP32's on the benchmark windows (agreement, max
|dp|); the bf16/INT8 checks that gate deployment are lumenseg-export's, on validation frames.
No busy-waiting threads (OMP_WAIT_POLICY=PASSIVE for torch, spinning off for onnxruntime,
one stream and no pinning for OpenVINO). Writes benchmarks/results/detector.json.
"""

from __future__ import annotations

import argparse
import json
import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

from benchmarks.detector_model import bench_model, model_table
from benchmarks.detector_timing import clock, stats, time_round
from benchmarks.legacy_detector import make_detector
from deploy import LumenDetector, runtime_support
from deploy.manifest import sha256_file
from deploy.plumbing.fileio import write_json_atomic
from deploy.preprocess import preprocess_window
from lumenseg.data.toy import toy_frames
from lumenseg.export.export import ProbabilityModel, export_onnx
from lumenseg.export.folder import build_manifest, onnx_opset, save_onnx, write_manifest
from lumenseg.export.quantize import quantize_int8
from lumenseg.export.runtimes import quantize_nncf
from lumenseg.models import build_model
from lumenseg.training.precision import Precision, autocast, prepare_model

RESULTS = Path(__file__).resolve().parent / "results" / "detector.json"
# (label, backend, precision, int8 file folder, LumenDetector options); every runtime with the
# defaults (postprocess="camera", members="auto"), and the fastest also with the code before the speed work
# (postprocess="legacy", members="graph") and the other variants, for same-run ratios.
FASTEST = "openvino/int8 (NNCF)"
RUNTIMES = [
    ("onnxruntime/fp32", "onnxruntime", "fp32", None, {}),
    ("onnxruntime/int8 (ort QDQ)", "onnxruntime", "int8", "int8", {}),
    ("openvino/fp32", "openvino", "fp32", None, {}),
    ("openvino/bf16", "openvino", "bf16", None, {}),
    ("openvino/int8 (ort QDQ)", "openvino", "int8", "int8", {}),
    (FASTEST, "openvino", "int8", "int8_nncf", {}),
    (FASTEST + " post=network", "openvino", "int8", "int8_nncf", {"postprocess": "network"}),
    (FASTEST + " members=graph", "openvino", "int8", "int8_nncf", {"members": "graph"}),
    (FASTEST + " members=parallel post=network", "openvino", "int8", "int8_nncf",
     {"members": "parallel", "postprocess": "network"}),
    (FASTEST + " before (legacy post, one graph)", "openvino", "int8", "int8_nncf",
     {"postprocess": "legacy", "members": "graph"}),
    ("onnxruntime/fp32 before (legacy post)", "onnxruntime", "fp32", None,
     {"postprocess": "legacy"}),
]


def make_folder(model: torch.nn.Module, kind: str, size: int, folder: Path,
                calib: np.ndarray | None = None) -> Path:
    """Export ``model`` (fp32, or int8 QDQ when ``calib`` is given) to a model folder whose
    manifest allows onnxruntime at that precision (as the old benchmark did)."""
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


def make_runtime_folder(model: torch.nn.Module, kind: str, size: int, folder: Path,
                        calib: np.ndarray) -> tuple[Path, dict]:
    """model.onnx + int8/ (onnxruntime static QDQ) + int8_nncf/ (NNCF), and a manifest whose
    checks mark every runtime usable (benchmark only: nothing is enforced on random weights)."""
    make_folder(model, kind, size, folder)
    m = json.loads((folder / "manifest.json").read_text())
    made = {}
    for sub, fn in (("int8", quantize_int8), ("int8_nncf", quantize_nncf)):
        try:
            proto = fn(folder / "model.onnx", calib, m["input_name"])
        except ImportError as e:
            print(f"  {sub}: skipped ({e})")
            continue
        save_onnx(proto, folder / sub / "model.onnx", dict(m, precision="int8"))
        made[sub] = sha256_file(folder / sub / "model.onnx")
    return folder, {"manifest": m, "int8": made}


def _detector(folder: Path, info: dict, backend: str, precision: str, sub: str | None,
              threads: int, options: dict) -> LumenDetector:
    m = dict(info["manifest"])
    path = f"{sub}/model.onnx" if sub else "model.onnx"
    m["checks"] = {runtime_support.key(backend, precision): {
        "passed": True, "model": path, "file_precision": "int8" if sub else "fp32",
        "sha256": info["int8"].get(sub) if sub else m["sha256"],
        "note": "benchmark: not a parity check"}}
    (folder / "manifest.json").write_text(json.dumps(m))
    return make_detector(folder, threads=threads, backend=backend, precision=precision, **options)


_FOLDERS: dict[tuple[str, int], tuple[Path, dict]] = {}


def bench_one(kind: str, size: int, frames: list[np.ndarray], tmp: Path, threads: int,
              iters: int, eager_every: int = 2, only: list[str] | None = None,
              eager_on: bool = True) -> list[dict]:
    """All runtimes + torch eager FP32/bf16 for one model and input size, interleaved."""
    torch.manual_seed(0)
    model = build_model(kind).eval()
    calib = np.concatenate([preprocess_window(frames[i:i + 3], size) for i in range(0, 24, 3)])
    if (kind, size) not in _FOLDERS:  # exported (and NNCF-quantised) once per model and size
        _FOLDERS[kind, size] = make_runtime_folder(model, kind, size, tmp / f"{kind}{size}", calib)
    folder, info = _FOLDERS[kind, size]
    here = runtime_support.machine_runtimes()
    dets = {}
    for label, b, p, sub, opts in RUNTIMES:
        if only and label != "onnxruntime/fp32" and not any(o in label for o in only):
            continue
        if here[runtime_support.key(b, p)] or (sub and sub not in info["int8"]):
            print(f"  {label}: not available here ({here[runtime_support.key(b, p)] or 'no file'})")
            continue
        if threads < 2 and opts.get("members") in ("graph", "parallel") \
                and opts.get("postprocess") != "legacy":
            continue  # one thread: the graph is the default, two members of 0 threads make no sense
        dets[label] = _detector(folder, info, b, p, sub, threads, opts)
    wrapped = ProbabilityModel(model).eval()
    bf16_model = prepare_model(ProbabilityModel(build_model(kind)).eval(),
                               Precision("cpu", True, True, "benchmark"))
    bf16_model.load_state_dict(wrapped.state_dict())
    x_np = preprocess_window(frames[:3], size)
    x_t = torch.from_numpy(x_np)

    def run_bf16():
        with autocast(torch.device("cpu"), True):
            return bf16_model(x_t)

    eager = {"torch-eager/fp32": lambda: wrapped(x_t), "torch-eager/bf16": run_bf16} if eager_on \
        else {}
    t_upd = {k: [] for k in dets}
    t_inf = {k: [] for k in dets}
    t_eag = {k: [] for k in eager}
    with torch.inference_mode():
        for i in range(-3, iters):  # 3 warm-up rounds
            time_round(dets, frames, x_np, i, t_upd, t_inf)
            if i < 0 or i % eager_every == 0:  # eager is slow: every other round
                for k, fn in eager.items():
                    e = clock(fn)
                    if i >= 0:
                        t_eag[k].append(e)
        # masks against onnxruntime FP32 on every benchmark window
        wins = np.concatenate([preprocess_window(frames[j:j + 3], size)
                               for j in range(0, len(frames) - 3, 3)])
        ref = dets["onnxruntime/fp32"].predict(wins)
        outs = {k: d.predict(wins) for k, d in dets.items()}
        if eager:
            outs["torch-eager/fp32"] = wrapped(torch.from_numpy(wins)).numpy()
            with autocast(torch.device("cpu"), True):
                outs["torch-eager/bf16"] = bf16_model(torch.from_numpy(wins)).float().numpy()
    base = stats(t_inf["onnxruntime/fp32"])["p50_ms"]
    base_u = stats(t_upd["onnxruntime/fp32"])["p50_ms"]
    before = next((k for k in dets if k.startswith(FASTEST + " before")), None)
    base_b = stats(t_upd[before])["p50_ms"] if before else None
    rows = []
    for k in list(dets) + list(eager):
        r = {"kind": kind, "size": size, "runtime": k}
        if k in dets:
            r["label"] = dets[k].runtime_label
            r["update"], r["inference"] = stats(t_upd[k]), stats(t_inf[k])
            r["update_speedup_vs_ort_fp32"] = base_u / r["update"]["p50_ms"]
            if base_b and k.startswith(FASTEST):
                r["update_speedup_vs_fastest_before"] = base_b / r["update"]["p50_ms"]
        else:
            r["inference"] = stats(t_eag[k])
        r["inference_speedup_vs_ort_fp32"] = base / r["inference"]["p50_ms"]
        o = outs[k]
        r["mask_agreement_vs_ort_fp32"] = float(((o >= 0.5) == (ref >= 0.5)).mean())
        r["max_abs_diff_vs_ort_fp32"] = float(np.abs(o - ref).max())
        rows.append(r)
    return rows


def markdown_table(result: dict) -> str:
    """update() p50 per runtime, its ratio to onnxruntime FP32 in the same run, mask agreement."""
    lines = ["| threads | model | input | runtime | update p50 / p99 (ms) | inference p50 (ms) | "
             "x vs ORT FP32 (update) | masks agree with ORT FP32 | max abs dp |",
             "|---|---|---|---|---|---|---|---|---|"]
    sp_before = []
    for r in result["rows"]:
        u = r.get("update")
        sp = r.get("update_speedup_vs_ort_fp32", r["inference_speedup_vs_ort_fp32"])
        if "update_speedup_vs_fastest_before" in r:
            sp_before.append(f"| {r['threads']} | {r['size']} | {r['runtime']} | "
                             f"{u['p50_ms']:.1f} | x{r['update_speedup_vs_fastest_before']:.2f} |")
        lines.append(
            f"| {r['threads']} | {r['kind']} | {r['size']} | {r['runtime']} | "
            + (f"{u['p50_ms']:.1f} / {u['p99_ms']:.1f}" if u else "-") + " | "
            f"{r['inference']['p50_ms']:.1f} | x{sp:.2f}" + ("" if u else " (inference)")
            + f" | {100 * r['mask_agreement_vs_ort_fp32']:.3f} % | "
            f"{r['max_abs_diff_vs_ort_fp32']:.1e} |")
    if sp_before:
        lines += ["", f"{FASTEST}: update() p50 of each variant against the code before the speed "
                  "work (legacy post-processing, one graph), same run:", "",
                  "| threads | input | variant | update p50 (ms) | x vs before |",
                  "|---|---|---|---|---|", *sp_before]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--iters", type=int, default=40)
    p.add_argument("--sizes", type=int, nargs="+", default=[128, 256])
    p.add_argument("--kinds", nargs="+", default=["ensemble"])
    p.add_argument("--runtimes", nargs="+", default=None,
                   help="only the runtimes whose label contains one of these (onnxruntime/fp32, "
                        "the baseline, always runs), e.g. 'NNCF' 'before'")
    p.add_argument("--no-eager", action="store_true", help="skip PyTorch eager")
    p.add_argument("--camera", default="640x480", help="camera frame WxH px")
    p.add_argument("--note", default="", help="free text stored in the JSON (e.g. machine load)")
    p.add_argument("--out", type=Path, default=RESULTS)
    p.add_argument("--table", type=Path, default=None,
                   help="only print the Markdown table of an existing result JSON")
    p.add_argument("--model", default=None,
                   help="benchmark this model folder (e.g. reference) instead of random models")
    p.add_argument("--int8", type=Path, default=None,
                   help="with --model: also time this INT8 (QDQ) file in OpenVINO (timing only)")
    a = p.parse_args(argv)
    if a.table is not None:
        res = json.loads(a.table.read_text())
        print(model_table(res) if "cpu_peak" in res else markdown_table(res))
        return 0
    cw, ch = (int(v) for v in a.camera.lower().split("x"))
    frames, _ = toy_frames(48, (ch, cw), np.random.default_rng(0))
    load0 = os.getloadavg()
    if a.model is not None:
        res = bench_model(a.model, frames, a.threads, a.iters, a.int8)
        ok, ov_version = runtime_support.openvino_status()
        res = {"benchmark": "deploy.LumenDetector.update of a model folder, runtimes interleaved",
               "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
               "command": "benchmarks/detector.py " + " ".join(argv if argv is not None
                                                               else sys.argv[1:]),
               "camera": [cw, ch], "threads": a.threads, "iters": a.iters,
               "onnxruntime": ort.__version__, "openvino": ov_version if ok else None,
               "openvino_capabilities": list(runtime_support.openvino_capabilities()),
               "loadavg_start": load0, "loadavg_end": os.getloadavg(), "note": a.note, **res}
        write_json_atomic(a.out, res, sort_keys=False)
        print(model_table(res))
        print(f"wrote {a.out}")
        return 0
    rows = []
    with tempfile.TemporaryDirectory(prefix="lumenseg-bench-") as tmp:
        for threads in a.threads:
            torch.set_num_threads(threads)
            for size in a.sizes:
                for kind in a.kinds:
                    for r in bench_one(kind, size, frames, Path(tmp), threads, a.iters,
                                       only=a.runtimes, eager_on=not a.no_eager):
                        rows.append({"threads": threads, **r})
                        u = r.get("update")
                        print(f"t{threads} {kind:8s} {size:3d} {r['runtime']:28s} "
                              + (f"update p50 {u['p50_ms']:6.2f} ms | " if u else "")
                              + f"inference p50 {r['inference']['p50_ms']:6.2f} ms "
                              f"x{r['inference_speedup_vs_ort_fp32']:.2f} agree "
                              f"{100 * r['mask_agreement_vs_ort_fp32']:.3f}%", flush=True)
    ok, ov_version = runtime_support.openvino_status()
    result = {"benchmark": "deploy.LumenDetector.update, every runtime interleaved",
              "camera": [cw, ch], "threads": a.threads, "iters": a.iters,
              "onnxruntime": ort.__version__, "openvino": ov_version if ok else None,
              "openvino_capabilities": list(runtime_support.openvino_capabilities()),
              "torch": torch.__version__, "cpu": platform.processor() or platform.machine(),
              "cpu_count": os.cpu_count(), "loadavg_start": load0,
              "loadavg_end": os.getloadavg(), "note": a.note,
              "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"), "rows": rows}
    write_json_atomic(a.out, result, sort_keys=False)
    print(markdown_table(result))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
