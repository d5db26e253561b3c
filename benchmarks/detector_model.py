"""``benchmarks/detector.py --model FOLDER``: update() and inference of every runtime of a model
folder whose export check passed (plus an INT8 candidate, timing only), per thread count, all
runtimes of one thread count interleaved; the achieved GMAC/s against this CPU's peak
(benchmarks/compute_peak.py); the overhead outside inference per post-processing path."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

from benchmarks.compute_peak import conv_macs, cpu_peak, threads_peak
from benchmarks.detector_timing import FixedSession, clock, stats, time_round
from benchmarks.legacy_detector import make_detector
from deploy import LumenDetector, runtime_support
from deploy.manifest import sha256_file
from deploy.preprocess import preprocess_window
from deploy.reference import resolve_model_path
from lumenseg.export.folder import save_onnx


def _folder_detector(src: Path, tmp: Path, key_: str, threads: int, options: dict,
                     int8_file: Path | None = None) -> LumenDetector:
    """A detector of ``src`` running ``key_``; for ``int8_file`` (a candidate that has no passed
    check) a copy of the folder whose manifest marks it, for timing only."""
    b, p = key_.split("/")
    if int8_file is None:
        return make_detector(src, threads=threads, backend=b, precision=p, **options)
    folder = tmp / "candidate"
    if not folder.is_dir():
        folder.mkdir(parents=True)
        for f in ("model.onnx", "manifest.json"):
            (folder / f).write_bytes((src / f).read_bytes())
        import onnx

        m = json.loads((src / "manifest.json").read_text())
        save_onnx(onnx.load(str(int8_file)), folder / "int8" / "model.onnx",
                  dict(m, precision="int8"))
        m["checks"] = {"openvino/int8": {
            "passed": True, "model": "int8/model.onnx", "file_precision": "int8",
            "sha256": sha256_file(folder / "int8" / "model.onnx"),
            "note": "benchmark: timing only, not a parity check"}}
        (folder / "manifest.json").write_text(json.dumps(m))
    return make_detector(folder, threads=threads, backend=b, precision=p, **options)


def bench_model(model: str, frames: list[np.ndarray], threads_list: list[int], iters: int,
                int8_file: Path | None = None) -> dict:
    """update() / inference of every passed runtime of a model folder, per thread count, all
    runtimes of one thread count interleaved; GMAC/s vs this CPU's peak; the overhead."""
    src = resolve_model_path(model)
    manifest = json.loads((src / "manifest.json").read_text())
    macs = conv_macs(src / "model.onnx")
    peak = cpu_peak()
    here = runtime_support.machine_runtimes()
    keys = [k for k in ("onnxruntime/fp32", "openvino/fp32", "openvino/bf16", "openvino/int8",
                        "onnxruntime/int8")
            if (manifest.get("checks", {}).get(k) or {}).get("passed") and not here.get(k)]
    skipped = {k: here.get(k) or "no passed check in the manifest" for k in
               ("openvino/bf16", "openvino/int8") if k not in keys}
    size = (manifest["height"], manifest["width"])
    x_np = preprocess_window(frames[:manifest["T"]], size)
    rows = []
    with tempfile.TemporaryDirectory(prefix="lumenseg-bench-") as tmp:
        for threads in threads_list:
            dets = {k: _folder_detector(src, Path(tmp), k, threads, {}) for k in keys}
            if int8_file is not None and not here.get("openvino/int8"):
                dets["openvino/int8 (candidate, timing only)"] = _folder_detector(
                    src, Path(tmp), "openvino/int8", threads, {}, int8_file)
            t_upd = {k: [] for k in dets}
            t_inf = {k: [] for k in dets}
            for i in range(-3, iters):
                time_round(dets, frames, x_np, i, t_upd, t_inf)
            base = stats(t_upd["onnxruntime/fp32"])["p50_ms"]
            for k, d in dets.items():
                inf = stats(t_inf[k])
                prec = k.split("/")[1].split()[0]
                gmacs = macs / 1e9 / (inf["p50_ms"] / 1000.0)
                pk = peak["peak_gmac_s"].get(prec)
                pk_t = threads_peak(peak, prec, threads)
                rows.append({"threads": threads, "runtime": k, "label": d.runtime_label,
                             "update": stats(t_upd[k]), "inference": inf,
                             "update_speedup_vs_ort_fp32": base / stats(t_upd[k])["p50_ms"],
                             "overhead_p50_ms": stats(t_upd[k])["p50_ms"] - inf["p50_ms"],
                             "achieved_gmac_s": gmacs,
                             "peak_gmac_s_all_cores": pk,
                             "peak_gmac_s_threads": pk_t,   # the threads' cores at their clock
                             "fraction_of_peak": gmacs / pk_t if pk_t else None})
                print(f"t{threads} {k:40s} update p50 {rows[-1]['update']['p50_ms']:6.2f} ms "
                      f"inference {inf['p50_ms']:6.2f} ms {gmacs:5.1f} GMAC/s "
                      f"x{rows[-1]['update_speedup_vs_ort_fp32']:.2f}", flush=True)
            del dets
        overhead = bench_overhead(src, Path(tmp), frames, x_np, max(200, iters))
    return {"model": str(model), "model_sha256": manifest.get("sha256"), "macs_per_forward": macs,
            "gmac_per_forward": macs / 1e9, "cpu_peak": peak, "skipped_runtimes": skipped,
            "int8_candidate": str(int8_file) if int8_file else None, "rows": rows,
            "overhead": overhead}


def bench_overhead(src: Path, tmp: Path, frames: list[np.ndarray], x_np: np.ndarray,
                   iters: int) -> list[dict]:
    """update() without inference (the session returns the model's probability map of one real
    window), per post-processing path, interleaved; one OpenCV thread, the calling thread's CPU
    time and the wall time."""
    import cv2

    prob = LumenDetector(src, backend="onnxruntime", precision="fp32").predict(x_np).copy()
    n_cv = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        dets = {p: make_detector(src, backend="onnxruntime", precision="fp32", postprocess=p)
                for p in ("legacy", "camera", "network")}
        for d in dets.values():
            d.session = FixedSession(prob)
        ts: dict[str, list] = {p: [] for p in dets}
        for i in range(-20, iters):  # the FOV tracker settles over the first frames
            for p, d in dets.items():
                t = clock(lambda d=d, i=i: d.update(frames[i % len(frames)]))
                if i >= 0:
                    ts[p].append(t)
    finally:
        cv2.setNumThreads(n_cv)
    out = []
    for p, t in ts.items():
        st = stats(t)
        out.append({"postprocess": p, "wall_p50_ms": st["p50_ms"], "wall_p99_ms": st["p99_ms"],
                    "thread_cpu_p50_ms": st["thread_cpu_p50_ms"], "n": st["n"]})
        print(f"overhead post={p:8s} wall p50 {st['p50_ms']:.2f} ms, thread CPU p50 "
              f"{st['thread_cpu_p50_ms']:.2f} ms", flush=True)
    return out


def model_table(result: dict) -> str:
    """The --model benchmark as Markdown: update() p50/p99, inference, GMAC/s vs peak."""
    pk = result["cpu_peak"]
    lines = [f"{result['model']}: {result['gmac_per_forward']:.3f} GMAC per forward; CPU "
             f"{pk['cpu']}, {pk['cores']} cores at {pk['clock_ghz']:.2f} GHz (measured; nominal "
             f"{pk.get('clock_ghz_nominal', pk['clock_ghz']):.2f}), peak "
             + ", ".join(f"{k} {v:.0f}" for k, v in pk["peak_gmac_s"].items() if v)
             + " GMAC/s (all cores)", "",
             "| threads | runtime | update p50 / p99 (ms) | inference p50 (ms) | overhead p50 (ms) "
             "| x vs ORT FP32 (update) | GMAC/s | of peak (threads' cores) |",
             "|---|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        fr = r["fraction_of_peak"]
        lines.append(f"| {r['threads']} | {r['runtime']} | {r['update']['p50_ms']:.1f} / "
                     f"{r['update']['p99_ms']:.1f} | {r['inference']['p50_ms']:.1f} | "
                     f"{r['overhead_p50_ms']:.1f} | x{r['update_speedup_vs_ort_fp32']:.2f} | "
                     f"{r['achieved_gmac_s']:.1f} | "
                     + (f"{100 * fr:.0f} %" if fr is not None else "-") + " |")
    lines += ["", "| postprocess | update() without inference, wall p50 / p99 (ms) | thread CPU "
              "p50 (ms) |", "|---|---|---|"]
    lines += [f"| {o['postprocess']} | {o['wall_p50_ms']:.2f} / {o['wall_p99_ms']:.2f} | "
              f"{o['thread_cpu_p50_ms']:.2f} |" for o in result["overhead"]]
    return "\n".join(lines)
