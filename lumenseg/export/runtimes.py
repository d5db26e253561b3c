"""Parity checks of every runtime (backend/precision, see deploy.backends) against PyTorch, and
the INT8 files they need; the results become the manifest's ``checks``.

Rules (configs/export.yaml):
- fp32 runtimes (onnxruntime/fp32, openvino/fp32): the strict export rule, max |p_torch - p| <=
  parity.max_abs (1e-4) and thresholded masks agreeing on >= parity.min_agreement (99.9 %).
- bf16 and int8: masks agreeing on >= reduced.min_agreement (99.9 %) of pixels and a median DSC
  (validation frames) at most quantize.max_dsc_drop (0.02) below PyTorch FP32's; outputs finite.
- INT8 files: ``int8/`` onnxruntime static QDQ (per-channel weights, MinMax calibration) and
  ``int8_nncf/`` NNCF post-training quantisation of the ONNX graph (QDQ too, so both backends
  read it; first and last convolutions in FP32, no bias correction); per INT8 runtime the
  fastest passing file is kept.
Latencies are medians of single-window runs with one thread, all runtimes interleaved in the
same loop (so auto's "fastest" is a same-run comparison).
"""

from __future__ import annotations

import contextlib
import io
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnx

from deploy import backends, runtime_support, sessions
from deploy.manifest import MODEL_NAME, sha256_file
from lumenseg.export.folder import save_onnx
from lumenseg.export.options import INT8_METHODS, wanted_runtimes
from lumenseg.export.parity import Windows, median_dsc
from lumenseg.export.quantize import quantize_int8

INT8_FOLDERS = {"onnxruntime": "int8", "nncf": "int8_nncf"}


def fp32_layers(model: onnx.ModelProto) -> list[str]:
    """Conv nodes kept in FP32 by the NNCF quantisation: those reading RGB (3 input channels:
    SF's first conv, MF's Conv3d stem) and the 1-channel logit heads. Quantising them cost the
    trained 128 px ensemble 0.07 % of mask pixels (99.863 % -> 99.927 % agreement with them in
    FP32, at the same speed)."""
    inits = {i.name: i for i in model.graph.initializer}
    return [n.name for n in model.graph.node if n.op_type == "Conv" and len(n.input) > 1
            and n.input[1] in inits and len(inits[n.input[1]].dims) >= 2
            and (inits[n.input[1]].dims[1] == 3 or inits[n.input[1]].dims[0] == 1)]


def bypass_quantizers(model: onnx.ModelProto, after_ops: Sequence[str]) -> int:
    """Remove (in place) the QuantizeLinear -> DequantizeLinear pairs on the outputs of nodes
    of type ``after_ops``, so those tensors stay FP32; returns how many were removed."""
    g = model.graph
    producer = {o: n for n in g.node for o in n.output}
    consumers: dict[str, list] = {}
    for n in g.node:
        for i in n.input:
            consumers.setdefault(i, []).append(n)
    drop: set[int] = set()
    for q in g.node:
        src = producer.get(q.input[0]) if q.op_type == "QuantizeLinear" else None
        if src is None or src.op_type not in after_ops:
            continue
        dqs = [d for d in consumers.get(q.output[0], []) if d.op_type == "DequantizeLinear"]
        for d in dqs:
            for u in consumers.get(d.output[0], []):
                for k, i in enumerate(u.input):
                    if i == d.output[0]:
                        u.input[k] = q.input[0]
            drop.add(id(d))
        drop.add(id(q))
    keep = [n for n in g.node if id(n) not in drop]
    del g.node[:]
    g.node.extend(keep)
    return sum(1 for _ in drop)


# Tensors kept FP32 in the NNCF file: the residual sums. Measured on the reference ensemble (160
# px, 2026-12-21, AMD EPYC with AVX2 and no VNNI, OpenVINO 2026.5): quantising them cost
# OpenVINO INT8 0.5 % of mask pixels (99.38 % -> 99.92 % agreement with FP32 when only these 16
# of its 79 activation quantisers are removed); every other group of quantisers tried (each
# branch's encoder, decoder, the logits) moved it by <= 0.3 %. docs/results/speed.md
FP32_AFTER = ("Add",)


def quantize_conv_inputs(model: onnx.ModelProto, fp32_path: Path, calib_x: np.ndarray,
                         input_name: str, after_ops: Sequence[str]) -> int:
    """Put a QuantizeLinear -> DequantizeLinear pair (uint8, per tensor, min/max of the FP32
    graph on ``calib_x``) on every FP32 Conv input produced by a node of type ``after_ops``
    (in place), so those convolutions run in INT8 again; returns how many tensors."""
    import onnxruntime as ort
    from onnx import TensorProto, helper, numpy_helper

    prod = {o: n for n in model.graph.node for o in n.output}
    targets = sorted({n.input[0] for n in model.graph.node if n.op_type == "Conv"
                      and n.input[0] in prod and prod[n.input[0]].op_type in after_ops})
    if not targets:
        return 0
    fp = onnx.load(str(fp32_path))
    fp.graph.output.extend(helper.make_tensor_value_info(t, TensorProto.FLOAT, None)
                           for t in targets)
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    sess = ort.InferenceSession(fp.SerializeToString(), so, providers=["CPUExecutionProvider"])
    lo, hi = dict.fromkeys(targets, 0.0), dict.fromkeys(targets, 0.0)
    for i in range(0, len(calib_x), 8):
        for t, o in zip(targets, sess.run(targets, {input_name: calib_x[i:i + 8]}), strict=True):
            lo[t], hi[t] = min(lo[t], float(o.min())), max(hi[t], float(o.max()))
    after: dict[str, list] = {}
    for t in targets:
        scale = max(hi[t] - lo[t], 1e-8) / 255.0
        zp = int(np.clip(round(-lo[t] / scale), 0, 255))
        s, z, q, d = (f"{t}_cq_scale", f"{t}_cq_zero", f"{t}_cq", f"{t}_cq_dq")
        model.graph.initializer.extend([numpy_helper.from_array(np.array(scale, np.float32), s),
                                        numpy_helper.from_array(np.array(zp, np.uint8), z)])
        after[t] = [helper.make_node("QuantizeLinear", [t, s, z], [q], name=f"{t}_cq_Q"),
                    helper.make_node("DequantizeLinear", [q, s, z], [d], name=f"{t}_cq_DQ")]
        for n in model.graph.node:
            if n.op_type == "Conv" and n.input[0] == t:
                n.input[0] = d
    ordered = []
    for n in list(model.graph.node):
        ordered.append(n)
        for o in n.output:
            ordered += after.get(o, [])
    del model.graph.node[:]
    model.graph.node.extend(ordered)
    return len(targets)


# Conv inputs re-quantised after the bypass: the concatenations of the decoders (8 tensors). On
# the reference ensemble (2026-12-21, 96 tuning windows) OpenVINO INT8 agreed on 99.913 % with
# them (99.918 % without) and ran x1.53 vs x1.18 onnxruntime FP32 in one loop; the MaxPool
# outputs as well cost more agreement (99.853 % on 128 check windows) for x1.68.
QUANTIZE_CONV_INPUTS_AFTER = ("Concat",)


def quantize_nncf(fp32_path: Path, calib_x: np.ndarray, input_name: str,
                  bias_correction: bool = False,
                  fp32_after: Sequence[str] = FP32_AFTER,
                  requantize_after: Sequence[str] = QUANTIZE_CONV_INPUTS_AFTER) -> onnx.ModelProto:
    """NNCF post-training INT8 quantisation of the ONNX graph (QDQ, default preset), the
    first (RGB) and last (logit) convolutions left in FP32 (see :func:`fp32_layers`).

    ``bias_correction`` (NNCF's default, off here): NNCF's fast bias correction rewrites every
    quantised convolution's bias from the calibration windows. On the reference ensemble (160
    px, 2026-12-21, 96 synthetic windows not used for calibration) it cost mask agreement with
    FP32: 99.80 % with it, 99.91 % without (onnxruntime INT8 kernels); the INT8 weights alone,
    with the FP32 biases, agree on 99.99 % (docs/results/speed.md). ``fp32_after``: the outputs
    of these node types keep no quantiser (:data:`FP32_AFTER`, :func:`bypass_quantizers`);
    ``requantize_after``: FP32 conv inputs made by these node types get their own quantiser
    (:data:`QUANTIZE_CONV_INPUTS_AFTER`, :func:`quantize_conv_inputs`)."""
    import nncf
    from nncf.quantization.advanced_parameters import AdvancedQuantizationParameters

    logging.getLogger("nncf").setLevel(logging.ERROR)
    model = onnx.load(str(fp32_path))
    data = nncf.Dataset([{input_name: calib_x[i:i + 1]} for i in range(len(calib_x))])
    scope = nncf.IgnoredScope(names=fp32_layers(model), validate=False)
    adv = AdvancedQuantizationParameters(disable_bias_correction=not bias_correction)
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        q = nncf.quantize(model, data, subset_size=len(calib_x), ignored_scope=scope,
                          advanced_parameters=adv)
    bypass_quantizers(q, fp32_after)
    quantize_conv_inputs(q, fp32_path, calib_x, input_name, requantize_after)
    return q


def make_int8_files(out: Path, fp32_path: Path, manifest: dict, calib_x: np.ndarray,
                    methods: Sequence[str]) -> tuple[dict[str, Path], dict[str, str]]:
    """({method: out/<folder>/model.onnx}, {method: why it was not made})."""
    files, skipped = {}, {}
    for method in methods:
        if method not in INT8_METHODS:
            raise ValueError(f"int8_methods: {method!r} unknown; expected {INT8_METHODS}")
        folder = out / INT8_FOLDERS[method]
        path = folder / MODEL_NAME
        try:
            if method == "onnxruntime":
                proto = quantize_int8(fp32_path, calib_x, manifest["input_name"])
            else:
                proto = quantize_nncf(fp32_path, calib_x, manifest["input_name"])
        except ImportError as e:
            skipped[method] = f"{method} quantiser not installed ({e})"
            continue
        except Exception as e:  # a quantiser failure only drops this variant
            skipped[method] = f"{method} quantisation failed: {type(e).__name__}: {e}"
            continue
        save_onnx(proto, path, dict(manifest, precision="int8"))
        files[method] = path
    return files, skipped


def _probs(session: sessions.Session, x: np.ndarray, batch: int = 8) -> np.ndarray:
    return np.concatenate([session.run(x[i:i + batch]).astype(np.float32)
                           for i in range(0, len(x), batch)])


def interleaved_latency(runs: Mapping[str, Callable[[], object]], repeats: int = 20) -> dict:
    """Median wall time (s) of each callable, timed round-robin (3 warm-up rounds)."""
    ts: dict[str, list[float]] = {k: [] for k in runs}
    for i in range(-3, repeats):
        for k, fn in runs.items():
            t0 = time.perf_counter()
            fn()
            if i >= 0:
                ts[k].append(time.perf_counter() - t0)
    return {k: float(np.median(v)) for k, v in ts.items()}


@dataclass(frozen=True)
class _Rules:
    """The pass rules of the runtime checks (from the export config)."""

    threshold: float
    max_abs: float
    agree_fp32: float
    agree_red: float
    max_drop: float

    @classmethod
    def from_config(cls, threshold: float, cfg_get: Callable) -> _Rules:
        return cls(threshold, float(cfg_get("parity.max_abs", 1e-4)),
                   float(cfg_get("parity.min_agreement", 0.999)),
                   float(cfg_get("reduced.min_agreement", 0.999)),
                   float(cfg_get("quantize.max_dsc_drop", 0.02)))


def _candidate_files(out: Path, onnx_path: Path, manifest: dict, wanted: list[str],
                     calib_x: np.ndarray | None, cfg_get: Callable) -> tuple[dict, dict]:
    """({"fp32": {...}, "int8": {method: path}}, why INT8 methods were skipped)."""
    files = {"fp32": {"model": onnx_path}}
    int8_skipped: dict[str, str] = {}
    if any(k.endswith("/int8") for k in wanted):
        if calib_x is None or len(calib_x) == 0:
            int8_skipped = {"all": "no calibration windows"}
        else:
            methods = [str(m) for m in cfg_get("int8_methods", list(INT8_METHODS))]
            made, int8_skipped = make_int8_files(out, onnx_path, manifest, calib_x, methods)
            files["int8"] = made
    return files, int8_skipped


def _check_file(entry: dict, path: Path, backend: str, precision: str, w: Windows,
                pt: np.ndarray, pt_dsc: float, rules: _Rules) -> sessions.Session | None:
    """Run one file on one runtime and judge it against PyTorch (fills ``entry``); the session,
    or None when the runtime cannot run the graph."""
    try:
        s = backends.open_session(path, backend, precision, 1)
        probs = _probs(s, w.x)
    except Exception as e:  # a runtime that cannot run this graph fails
        entry.update(passed=False, ran=False, reason=f"{type(e).__name__}: {e}")
        return None
    threshold = rules.threshold
    finite = bool(np.isfinite(probs).all())
    diff = float(np.abs(probs - pt).max()) if finite else float("inf")
    agree = float(((probs >= threshold) == (pt >= threshold)).mean())
    dsc = median_dsc(probs, w.masks, threshold) if finite else float("nan")
    entry.update(ran=True, frames=len(w.x), finite=finite, max_abs_diff=diff,
                 mask_agreement=agree, median_dsc=dsc, torch_median_dsc=pt_dsc,
                 dsc_change=dsc - pt_dsc)
    if precision == "fp32":
        entry.update(rule=f"max |dp| <= {rules.max_abs:g}, agreement >= {rules.agree_fp32:g}",
                     passed=finite and diff <= rules.max_abs and agree >= rules.agree_fp32)
    else:
        entry.update(rule=f"agreement >= {rules.agree_red:g}, DSC drop <= {rules.max_drop:g}",
                     passed=finite and agree >= rules.agree_red and pt_dsc - dsc <= rules.max_drop)
    return s


def _best_entry(out: Path, k: str, attempts: list[dict]) -> dict:
    """The manifest entry of runtime ``k``: its fastest passing attempt (else its first)."""
    tried = [e for e in attempts if e["runtime"] == k]
    ok = sorted((e for e in tried if e["passed"]), key=lambda e: e["latency_s"] or 1e9)
    best = ok[0] if ok else (tried[0] if tried else {"passed": False, "ran": False,
                                                     "reason": "nothing to check"})
    entry = {kk: v for kk, v in best.items() if kk != "runtime"}
    if entry.get("model"):
        entry["sha256"] = sha256_file(out / entry["model"])
    return entry


def check_runtimes(out: Path, onnx_path: Path, manifest: dict, w: Windows, pt: np.ndarray,
                   calib_x: np.ndarray | None, cfg_get: Callable) -> tuple[dict, dict]:
    """(manifest checks {runtime: entry}, report with every attempt).

    ``pt``: PyTorch FP32 probabilities on ``w``; ``calib_x``: INT8 calibration windows (None: no
    INT8); ``cfg_get(key, default)`` reads the export config.
    """
    rules = _Rules.from_config(float(manifest["threshold"]), cfg_get)
    wanted = wanted_runtimes(cfg_get("runtimes", "fp32"))
    pt_dsc = median_dsc(pt, w.masks, rules.threshold)
    here = runtime_support.machine_runtimes()
    attempts: list[dict] = []
    files, int8_skipped = _candidate_files(out, onnx_path, manifest, wanted, calib_x, cfg_get)
    checks: dict[str, dict] = {}
    sessions: dict[str, sessions.Session] = {}
    for k in wanted:
        b, p = k.split("/")
        cands = files.get("int8" if p == "int8" else "fp32", {})
        if here.get(k):
            checks[k] = {"passed": False, "ran": False, "reason": here[k]}
            continue
        if not cands:
            checks[k] = {"passed": False, "ran": False,
                         "reason": "; ".join(int8_skipped.values()) or "no INT8 file"}
            continue
        for method, path in cands.items():
            entry = {"runtime": k, "model": str(path.relative_to(out)), "method": method,
                     "file_precision": "int8" if p == "int8" else manifest["precision"]}
            s = _check_file(entry, path, b, p, w, pt, pt_dsc, rules)
            attempts.append(entry)
            if s is not None:
                sessions[f"{k}@{method}"] = s
    x1 = w.x[:1]
    lat = interleaved_latency({k: (lambda s=s: s.run(x1)) for k, s in sessions.items()},
                              int(cfg_get("reduced.latency_repeats", 20))) if sessions else {}
    for e in attempts:
        e["latency_s"] = lat.get(f"{e['runtime']}@{e['method']}")
    for k in wanted:
        if k not in checks:
            checks[k] = _best_entry(out, k, attempts)
    base = checks.get("onnxruntime/fp32", {}).get("latency_s")
    for e in list(checks.values()) + attempts:
        if base and e.get("latency_s"):
            e["speedup_vs_onnxruntime_fp32"] = base / e["latency_s"]
    return checks, {"attempts": attempts, "int8_skipped": int8_skipped}


def summary_lines(checks: Mapping[str, dict]) -> list[str]:
    """One printable line per runtime."""
    lines = []
    for k, c in checks.items():
        if not c.get("ran", True):
            lines.append(f"  {k}: not run ({c.get('reason')})")
            continue
        lat = c.get("latency_s")
        sp = c.get("speedup_vs_onnxruntime_fp32")
        lines.append(
            f"  {k} [{c.get('model')}]: agreement {100 * c['mask_agreement']:.3f}%, max |dp| "
            f"{c['max_abs_diff']:.2e}, median DSC {c['median_dsc']:.4f} "
            f"({c['dsc_change']:+.4f} vs torch)"
            + (f", {1000 * lat:.1f} ms" if lat else "") + (f" (x{sp:.2f})" if sp else "")
            + ("" if c["passed"] else "  REFUSED"))
    return lines
