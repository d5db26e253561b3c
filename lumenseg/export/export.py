"""Export a trained SF / MF / ensemble model to a verified ONNX model folder.

    out/model.onnx      single file, input [N, T, 3, H, W] float32 (static T, H, W; dynamic N),
                        output the lumen probability [N, 1, H, W] (the sigmoid is in the graph)
    out/manifest.json   written last, only when onnx.checker and the PyTorch parity check passed
    out/export.json     the checks' report (parity, runtimes, reduced-precision variants)
    out/int8/, out/int8_nncf/  INT8 files (onnxruntime static QDQ, NNCF) for the int8 runtimes
    out/int8/, out/fp16/  optional reduced-precision model folders (their own manifest each)

The manifest's ``checks`` record every runtime's parity check (lumenseg.export.runtimes);
deploy.LumenDetector uses only runtimes whose check passed.
"""

from __future__ import annotations

import io
import logging
import tempfile
from collections.abc import Mapping, Sequence
from contextlib import redirect_stdout
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnx
import torch
from torch import nn

from deploy.manifest import MANIFEST_NAME, MODEL_NAME, PRECISIONS
from deploy.plumbing.fileio import write_json_atomic
from deploy.preprocess import image_hw
from lumenseg.export.folder import (
    INPUT_NAME,
    OUTPUT_NAME,
    build_manifest,
    onnx_opset,
    save_onnx,
    write_manifest,
)
from lumenseg.export.options import check_export_options, export_threshold
from lumenseg.export.options import option as _select
from lumenseg.export.parity import (
    ParityError,
    choose_items,
    find_dataset,
    load_windows,
    median_dsc,
    onnx_probs,
    parity,
    torch_probs,
)
from lumenseg.export.quantize import convert_fp16, quantize_int8, session_latency
from lumenseg.export.runtimes import INT8_FOLDERS, check_runtimes, summary_lines
from lumenseg.models import Ensemble
from lumenseg.paths import repo_commit
from lumenseg.training.checkpoint import CheckpointError, checkpoint_path, load_model


class ExportError(RuntimeError):
    """The export could not be made or did not pass its checks."""


class ProbabilityModel(nn.Module):
    """Wraps a logit model so that the exported graph outputs sigmoid(logits) [N, 1, H, W]."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.model(x))


@dataclass
class Source:
    model: nn.Module
    meta: dict
    run_dir: Path | None
    members: dict | None
    source_run: str


def _ckpt(path: Path, which: str) -> Path:
    return checkpoint_path(path, which) if path.is_dir() else path


def _ensemble_of(sf_path: Path, mf_path: Path, which: str) -> Source:
    (a, ma), (b, mb) = (load_model(_ckpt(Path(p), which)) for p in (sf_path, mf_path))
    by_kind = {ma["kind"]: (a, ma, sf_path), mb["kind"]: (b, mb, mf_path)}
    if set(by_kind) != {"sf", "mf"}:
        raise ExportError(f"an ensemble needs one SF and one MF checkpoint, got kinds "
                          f"{ma['kind']!r} ({sf_path}) and {mb['kind']!r} ({mf_path})")
    (sf, msf, psf), (mf, mmf, pmf) = by_kind["sf"], by_kind["mf"]
    for k in ("image_size", "n_frames"):
        if list(np.atleast_1d(msf[k])) != list(np.atleast_1d(mmf[k])):
            raise ExportError(f"ensemble members disagree on {k}: SF {msf[k]} ({psf}) vs "
                              f"MF {mmf[k]} ({pmf})")
    members = {"sf": str(psf), "mf": str(pmf)}
    meta = {**mmf, "kind": "ensemble", "members": members,
            "threshold": float(mmf.get("threshold", 0.5))}
    run_dir = Path(pmf) if Path(pmf).is_dir() else Path(pmf).parent  # for its splits.json
    return Source(Ensemble(sf, mf).eval(), meta, run_dir, members, f"{psf} + {pmf}")


def load_source(run_or_checkpoints: str | Path | Sequence, kind: str | None = None,
                split: str = "final", which: str = "final") -> Source:
    """Model + meta from a run folder, a checkpoint file, two checkpoints (-> ensemble), or an
    experiment folder runs/<name> with ``kind`` (its <kind>/<split> run, or for an ensemble
    without one, sf/<split> + mf/<split>)."""
    if isinstance(run_or_checkpoints, Sequence) and not isinstance(run_or_checkpoints, str):
        paths = [Path(p) for p in run_or_checkpoints]
        if len(paths) == 1:
            return load_source(paths[0], kind, split, which)
        if len(paths) != 2:
            raise ExportError(f"expected one run folder or two checkpoints (SF, MF), got {paths}")
        return _ensemble_of(paths[0], paths[1], which)
    p = Path(run_or_checkpoints)
    if p.is_dir() and not _ckpt(p, which).is_file() and kind:
        if (p / kind / split).is_dir():
            p = p / kind / split
        elif kind == "ensemble" and (p / "sf" / split).is_dir() and (p / "mf" / split).is_dir():
            return _ensemble_of(p / "sf" / split, p / "mf" / split, which)
    model, meta = load_model(_ckpt(p, which))
    if kind and meta["kind"] != kind:
        raise ExportError(f"{p}: checkpoint holds a {meta['kind']!r} model, kind={kind!r} asked")
    run_dir = p if p.is_dir() else p.parent
    return Source(model, meta, run_dir, meta.get("members") or None, str(p))


def export_onnx(model: nn.Module, path: str | Path, T: int, size: tuple[int, int],
                opset: int | None = None) -> onnx.ModelProto:
    """torch.onnx.export (dynamo) of ProbabilityModel(model), dynamic batch; returns the proto."""
    wrapped = ProbabilityModel(model).eval()
    x = torch.rand(2, T, 3, *size)
    kw = {} if opset is None else {"opset_version": int(opset)}
    for name in ("onnx_ir", "onnxscript", "torch.onnx"):
        logging.getLogger(name).setLevel(logging.WARNING)
    with redirect_stdout(io.StringIO()):
        torch.onnx.export(wrapped, (x,), str(path), dynamo=True, external_data=False,
                          input_names=[INPUT_NAME], output_names=[OUTPUT_NAME],
                          dynamic_shapes={"x": {0: torch.export.Dim("batch", min=1, max=1024)}},
                          verbose=False, **kw)
    return onnx.load(str(path))


def _variant(kind: str, fp32: Path, out: Path, manifest: dict, w, calib_x: np.ndarray,
             base_dsc: float, base_s: float, max_drop: float) -> dict:
    folder = out / kind
    (folder / MANIFEST_NAME).unlink(missing_ok=True)
    m = dict(manifest, precision=kind)
    if kind != "int8" or not (folder / MODEL_NAME).is_file():  # else made by the runtime checks
        proto = (quantize_int8(fp32, calib_x, manifest["input_name"]) if kind == "int8"
                 else convert_fp16(fp32))
        save_onnx(proto, folder / MODEL_NAME, m)
    onnx.checker.check_model(str(folder / MODEL_NAME), full_check=True)
    probs = onnx_probs(folder / MODEL_NAME, w.x)
    dsc = median_dsc(probs, w.masks, m["threshold"])
    sec = session_latency(folder / MODEL_NAME, w.x[:1])
    rep = {"folder": str(folder), "median_dsc": dsc, "dsc_change": dsc - base_dsc,
           "latency_s": sec, "speedup": base_s / sec if sec > 0 else float("nan"),
           "finite": bool(np.isfinite(probs).all()), "max_dsc_drop": max_drop}
    rep["passed"] = rep["finite"] and base_dsc - dsc <= max_drop
    if rep["passed"]:
        write_manifest(folder, m)
    print(f"  {kind}: median DSC {dsc:.4f} ({rep['dsc_change']:+.4f} vs fp32), "
          f"{1000 * sec:.1f} ms vs {1000 * base_s:.1f} ms (x{rep['speedup']:.2f})"
          + ("" if rep["passed"] else "  REJECTED: no manifest written"))
    return rep


def _int8_manifests(out: Path, manifest: dict, attempts: list[dict]) -> None:
    """A manifest in each INT8 sub-folder whose file passed a check (checks of that file only),
    so the sub-folder is a model folder of its own, as the ``precisions`` variants are."""
    for folder in INT8_FOLDERS.values():
        mine = {e["runtime"]: dict(e, model=MODEL_NAME) for e in attempts
                if e.get("passed") and Path(e["model"]).parent.name == folder}
        if mine:
            for e in mine.values():
                e.pop("runtime", None)
            write_manifest(out / folder, dict(manifest, precision="int8", checks=mine))


def _clear_stale(out: Path) -> None:
    """Remove the manifests (and reduced-precision files) a failed export must never leave."""
    for stale in [out] + [out / p for p in PRECISIONS if p != "fp32"] + \
            [out / f for f in INT8_FOLDERS.values()]:
        (stale / MANIFEST_NAME).unlink(missing_ok=True)
        if stale != out:
            (stale / MODEL_NAME).unlink(missing_ok=True)


def _write_fp32(src: Source, out: Path, T: int, size: tuple[int, int], threshold: float,
                cfg: Mapping | None) -> tuple[Path, dict]:
    """Export the fp32 graph to ``out/model.onnx`` and run onnx.checker; (path, manifest)."""
    meta = src.meta
    with tempfile.TemporaryDirectory(prefix="lumenseg-export-") as tmp:
        proto = export_onnx(src.model, Path(tmp) / "raw.onnx", T, size, _select(cfg, "opset"))
    manifest = build_manifest(
        T=T, height=size[0], width=size[1], model_kind=meta["kind"], opset=onnx_opset(proto),
        members=src.members, threshold=threshold, source_run=src.source_run,
        commit=str(meta.get("commit") or repo_commit()), precision="fp32")
    onnx_path = out / MODEL_NAME
    save_onnx(proto, onnx_path, manifest)
    try:
        onnx.checker.check_model(str(onnx_path), full_check=True)
    except onnx.checker.ValidationError as e:
        raise ExportError(f"{onnx_path}: onnx.checker rejected the graph: {e}") from e
    return onnx_path, manifest


def _check_parity(src: Source, onnx_path: Path, w, where: str, threshold: float,
                  cfg: Mapping | None, report: dict) -> None:
    """PyTorch vs the ONNX file on the parity frames; ParityError (export.json written) if not."""
    rep = parity(ProbabilityModel(src.model).eval(), onnx_path, w, threshold,
                 float(_select(cfg, "parity.max_abs", 1e-4)),
                 float(_select(cfg, "parity.min_agreement", 0.999)))
    report["parity"] = rep
    print(f"  parity on {rep['frames']} frames ({where}): max |dp| {rep['max_abs_diff']:.2e} "
          f"(<= {rep['max_abs_tolerance']:.0e}), mask agreement {100 * rep['mask_agreement']:.3f}%"
          f" (>= {100 * rep['min_agreement']:.1f}%)")
    if not rep["passed"]:
        write_json_atomic(Path(report["out"]) / "export.json", report)
        raise ParityError(f"{onnx_path}: parity with PyTorch failed (max |dp| "
                          f"{rep['max_abs_diff']:.3g}, agreement {rep['mask_agreement']:.5f}); "
                          "no manifest.json written")


def _check_all_runtimes(src: Source, out: Path, onnx_path: Path, manifest: dict, w, where: str,
                        calib, cfg: Mapping | None, report: dict) -> None:
    """Every wanted runtime against PyTorch; the manifests record the checks."""
    pt = torch_probs(ProbabilityModel(src.model).eval(), w.x)
    checks, attempts = check_runtimes(out, onnx_path, manifest, w, pt, calib,
                                      lambda k, d=None: _select(cfg, k, d))
    report["runtimes"] = {"checks": checks, **attempts}
    print(f"  runtimes checked against PyTorch on {len(w.x)} frames ({where}):")
    print("\n".join(summary_lines(checks)))
    _int8_manifests(out, manifest, attempts["attempts"])
    report["manifest"] = write_manifest(out, dict(manifest, checks=checks))


def _precision_variants(precisions: list[str], out: Path, onnx_path: Path, manifest: dict, w,
                        calib, threshold: float, cfg: Mapping | None, report: dict) -> None:
    """The reduced-precision folders; ExportError (after export.json) when one loses DSC."""
    drop = float(_select(cfg, "quantize.max_dsc_drop", 0.02))
    if precisions:
        base_dsc = median_dsc(onnx_probs(onnx_path, w.x), w.masks, threshold)
        base_s = session_latency(onnx_path, w.x[:1])
        report["fp32"] = {"median_dsc": base_dsc, "latency_s": base_s}
        for p in precisions:
            report["variants"][p] = _variant(p, onnx_path, out, manifest, w, calib, base_dsc,
                                             base_s, drop)
    write_json_atomic(out / "export.json", report)
    failed = [p for p, r in report["variants"].items() if not r["passed"]]
    if failed:
        raise ExportError(f"reduced-precision variants {failed} lost more than {drop} median "
                          f"DSC; their folders have no manifest (the fp32 model in {out} is fine)")


def export_model(run_or_checkpoints: str | Path | Sequence, out: str | Path,
                 cfg: Mapping | None = None) -> dict:
    """Export, check and write a model folder (see the module docstring); return the report.

    cfg keys (all optional): kind, split, checkpoint (final|best|latest), opset, data.root,
    parity.{frames,max_abs,min_agreement}, precisions ([int8, fp16]), runtimes (default here
    fp32; the CLI's yaml says auto), int8_methods, reduced.{min_agreement,latency_repeats},
    quantize.{calibration_frames, max_dsc_drop}, seed. Raises ExportError / ParityError.
    """
    precisions, wanted = check_export_options(cfg)  # bad input before anything is touched
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _clear_stale(out)
    src = load_source(run_or_checkpoints, _select(cfg, "kind"), str(_select(cfg, "split", "final")),
                      str(_select(cfg, "checkpoint", "final")))
    meta = src.meta
    T = int(meta.get("n_frames", 3))
    size = image_hw(meta["image_size"], "checkpoint meta image_size")
    override = export_threshold(cfg)
    threshold = float(meta.get("threshold", 0.5)) if override is None else override
    ds = find_dataset(_select(cfg, "data.root"), meta)  # before the slow part: fail early
    print(f"export {meta['kind']} {size[0]}x{size[1]} T={T} from {src.source_run} -> {out}")
    onnx_path, manifest = _write_fp32(src, out, T, size, threshold, cfg)

    seed = int(_select(cfg, "seed", 0))
    items, where = choose_items(ds, meta, src.run_dir, int(_select(cfg, "parity.frames", 16)), seed)
    w = load_windows(ds, items, T, size, where)
    report = {"out": str(out), "model_kind": meta["kind"], "source_run": src.source_run,
              "parity": None, "variants": {}}
    _check_parity(src, onnx_path, w, where, threshold, cfg, report)
    report["manifest"] = write_manifest(out, manifest)
    calib = None
    if precisions or any(k.endswith("/int8") for k in wanted):
        citems, _ = choose_items(ds, {}, None, int(_select(cfg, "quantize.calibration_frames", 32)),
                                 seed + 1)
        calib = load_windows(ds, citems, T, size).x
    _check_all_runtimes(src, out, onnx_path, manifest, w, where, calib, cfg, report)
    _precision_variants(precisions, out, onnx_path, manifest, w, calib, threshold, cfg, report)
    return report


__all__ = ["CheckpointError", "ExportError", "ParityError", "export_model", "export_onnx",
           "load_source"]
