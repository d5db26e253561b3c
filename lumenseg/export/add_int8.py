"""Add an INT8 runtime to a published model folder (e.g. models/reference) without re-exporting:
NNCF post-training quantisation of its model.onnx, judged by the export's rule, recorded in its
manifest's ``checks`` and its MODEL_CARD.md; model.onnx itself is not touched.

    python -m lumenseg.export.add_int8 models/reference --calib data/calib --data data/check

The reference for the rule is onnxruntime FP32 of the folder's own model.onnx (which the export
found within 1e-6 of PyTorch FP32: its ``onnxruntime/fp32`` check), so no checkpoint is needed.
Calibration windows come from ``--calib``, the checked windows from ``--data`` (a different
dataset: the rule is never judged on calibration frames). Each INT8 runtime (onnxruntime/int8,
openvino/int8) gets an entry, passed or refused; the folder's ``int8_nncf/`` is kept only when
one passed. Writes a report (every number, both rules' frames) to ``--report``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from deploy import backends, runtime_support
from deploy.manifest import MODEL_NAME, sha256_file
from deploy.plumbing.commands import ArgumentParser, argparse_command
from deploy.plumbing.config import CONFIG_DIR
from deploy.plumbing.fileio import write_json_atomic
from lumenseg.data.format import DatasetError, load_dataset, read_json
from lumenseg.export.folder import save_onnx
from lumenseg.export.model_card import update_card_runtimes
from lumenseg.export.parity import Windows, choose_items, load_windows, median_dsc
from lumenseg.export.runtimes import (
    INT8_FOLDERS,
    _check_file,
    _probs,
    _Rules,
    interleaved_latency,
    quantize_nncf,
)

INT8_RUNTIMES = ("onnxruntime/int8", "openvino/int8")


def export_rules() -> Callable[..., object]:
    """The export config's keys (configs/export.yaml) as ``cfg_get(key, default)``."""
    cfg = OmegaConf.load(CONFIG_DIR / "export.yaml")
    return (lambda key, default=None: OmegaConf.select(cfg, key, default=default))


def _windows(root: str | Path, n: int, manifest: dict, seed: int) -> Windows:
    ds = load_dataset(root)
    items, source = choose_items(ds, {}, None, n, seed)
    return load_windows(ds, items, int(manifest["T"]), (manifest["height"], manifest["width"]),
                        f"{source} of {root}")


def describe_dataset(root: str | Path) -> dict:
    """What a dataset is, without a machine's path: its dataset.json name, source, seed, size."""
    ds = read_json(Path(root) / "dataset.json", "dataset.json")
    return {k: ds.get(k) for k in ("name", "source", "seed")} | {
        "cases": len(ds.get("cases") or [])}


def _judge(path: Path, w: Windows, ref: np.ndarray, rules: _Rules) -> dict:
    """Every INT8 runtime of this machine on ``w`` against ``ref`` (entries; sessions dropped)."""
    ref_dsc = median_dsc(ref, w.masks, rules.threshold)
    out = {}
    here = runtime_support.machine_runtimes()
    for k in INT8_RUNTIMES:
        b, p = k.split("/")
        entry = {"model": f"{INT8_FOLDERS['nncf']}/{MODEL_NAME}", "method": "nncf",
                 "file_precision": "int8", "source": w.source.split(" of ")[0],
                 "reference": "onnxruntime/fp32 of model.onnx (its export check: within 1e-6 "
                              "of PyTorch FP32)"}
        if here.get(k):
            entry.update(passed=False, ran=False, reason=here[k])
        else:
            _check_file(entry, path, b, p, w, ref, ref_dsc, rules)
        out[k] = entry
    return out


def add_int8(folder: str | Path, calib_root: str | Path, data_root: str | Path,
             calib_frames: int = 128, frames: int | None = None, extra_frames: int = 0,
             seed: int = 0, bias_correction: bool = False) -> dict:
    """Quantise ``folder``/model.onnx, judge it, and record it (see the module docstring);
    returns the report. ``frames``: the rule's windows (None: the export's parity.frames)."""
    folder = Path(folder)
    if Path(calib_root).resolve() == Path(data_root).resolve():
        raise ValueError(f"--data {data_root}: the same dataset as --calib; expected windows "
                         "that were not used for calibration")
    manifest = read_json(folder / "manifest.json", "manifest.json")
    fp32 = folder / MODEL_NAME
    if sha256_file(fp32) != manifest.get("sha256"):
        raise ValueError(f"{fp32}: sha256 differs from manifest.json's; expected the published "
                         "file")
    cfg_get = export_rules()
    rules = _Rules.from_config(float(manifest["threshold"]), cfg_get)
    n = int(cfg_get("parity.frames", 16)) if frames is None else int(frames)
    try:
        calib = _windows(calib_root, calib_frames, manifest, seed).x
        w = _windows(data_root, n, manifest, seed)
        w_extra = _windows(data_root, extra_frames, manifest, seed + 1) if extra_frames else None
    except DatasetError as e:
        raise ValueError(str(e)) from None
    ref_s = backends.open_session(fp32, "onnxruntime", "fp32", 1)
    with tempfile.TemporaryDirectory(prefix="lumenseg-int8-") as tmp:
        path = Path(tmp) / MODEL_NAME
        proto = quantize_nncf(fp32, calib, manifest["input_name"], bias_correction)
        save_onnx(proto, path, dict(manifest, precision="int8"))
        checks = _judge(path, w, _probs(ref_s, w.x), rules)
        extra = _judge(path, w_extra, _probs(ref_s, w_extra.x), rules) if w_extra else {}
        # every runtime this machine runs, timed in one interleaved loop (auto's "fastest" is a
        # same-run comparison): the INT8 files and the folder's passed FP32 runtimes
        sessions = {"onnxruntime/fp32": ref_s}
        old = manifest.get("checks") or {}
        here = runtime_support.machine_runtimes()
        for k in ("openvino/fp32", "openvino/bf16"):
            if (old.get(k) or {}).get("passed") and not here.get(k):
                b, p = k.split("/")
                sessions[k] = backends.open_session(fp32, b, p, 1)
        for k, c in checks.items():
            if c.get("ran"):
                b, p = k.split("/")
                sessions[k] = backends.open_session(path, b, p, 1)
        x1 = w.x[:1]
        lat = interleaved_latency({k: (lambda s=s: s.run(x1)) for k, s in sessions.items()},
                                  int(cfg_get("reduced.latency_repeats", 20)))
        retimed = {k: dict(old[k]) for k in sessions if k in old}
        for k, c in {**retimed, **checks}.items():
            if k in lat:
                c["latency_s"] = lat[k]
                c["speedup_vs_onnxruntime_fp32"] = lat["onnxruntime/fp32"] / lat[k]
                c["latency_note"] = "re-timed by lumenseg.export.add_int8, with the INT8 runtimes"
            if extra.get(k, {}).get("ran"):
                c["extra_check"] = {kk: extra[k][kk] for kk in (
                    "frames", "source", "mask_agreement", "max_abs_diff", "median_dsc",
                    "dsc_change", "passed")}
        sub = folder / INT8_FOLDERS["nncf"]
        passed = [k for k, c in checks.items() if c.get("passed")]
        if passed:
            sub.mkdir(exist_ok=True)
            shutil.copyfile(path, sub / MODEL_NAME)
            write_json_atomic(sub / "manifest.json", dict(manifest, precision="int8",
                                                          sha256=sha256_file(sub / MODEL_NAME),
                                                          checks={}))
            for k in checks:
                checks[k]["sha256"] = sha256_file(sub / MODEL_NAME)
        elif sub.is_dir():
            shutil.rmtree(sub)
    manifest["checks"] = {**(manifest.get("checks") or {}), **retimed, **checks}
    manifest["int8_recipe"] = {
        "method": "nncf post-training quantisation (lumenseg.export.runtimes.quantize_nncf)",
        "bias_correction": bias_correction, "calibration_windows": len(calib),
        "calibration_dataset": describe_dataset(calib_root),
        "checked_on": describe_dataset(data_root)}
    write_json_atomic(folder / "manifest.json", manifest)
    return {"folder": str(folder), "passed": passed, "checks": checks,
            "recipe": manifest["int8_recipe"]}


def _run(a: argparse.Namespace) -> None:
    rep = add_int8(a.folder, a.calib, a.data, a.calib_frames, a.frames, a.extra_frames, a.seed,
                   a.bias_correction)
    if (Path(a.folder) / "MODEL_CARD.md").is_file():
        update_card_runtimes(Path(a.folder))
    if a.report:
        write_json_atomic(a.report, rep)
    for k, c in rep["checks"].items():
        print(f"  {k}: " + (f"agreement {100 * c['mask_agreement']:.3f}% on {c['frames']} "
                            f"windows, DSC change {c['dsc_change']:+.4f}, "
                            f"x{c.get('speedup_vs_onnxruntime_fp32', float('nan')):.2f}"
                            if c.get("ran") else f"not run ({c.get('reason')})")
              + ("" if c.get("passed") else "  REFUSED"))


def main(argv: list[str] | None = None) -> int:
    """Exit codes (deploy/plumbing/commands.py): 2 a folder or dataset that cannot be used."""
    p = ArgumentParser(prog="python -m lumenseg.export.add_int8",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("folder", help="a published model folder (model.onnx + manifest.json)")
    p.add_argument("--calib", required=True, help="dataset of the calibration windows")
    p.add_argument("--data", required=True, help="dataset of the checked windows (not --calib)")
    p.add_argument("--calib-frames", type=int, default=128)
    p.add_argument("--frames", type=int, default=None,
                   help="windows the rule is judged on (default: configs/export.yaml "
                        "parity.frames)")
    p.add_argument("--extra-frames", type=int, default=0,
                   help="also report the agreement on this many more windows of --data")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--bias-correction", action="store_true",
                   help="NNCF's fast bias correction (off: it cost agreement, see quantize_nncf)")
    p.add_argument("--report", type=Path, default=None, help="write the report JSON here")
    return argparse_command(p, _run, argv)


if __name__ == "__main__":
    sys.exit(main())
