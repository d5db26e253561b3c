"""Publish a trained round as a model folder with a MODEL_CARD.md (the shipped reference model).

    python -m lumenseg.export.model_card runs/reference/rounds --out models/reference

Copies the round's exported ensemble (model.onnx + manifest.json), writes its weights as a plain
state dict (``weights.pt``, ``torch.load(..., weights_only=True)``) with ``weights.json`` (what
to build it with: ``lumenseg.models.build_model(**weights.json["build"])``), and renders
MODEL_CARD.md from rounds.json, the round's evaluation summary and its config. Nothing in the
card is typed by hand: a number missing from the inputs is shown as "n/a".
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from omegaconf import OmegaConf

from deploy.plumbing.commands import ArgumentParser, argparse_command
from deploy.plumbing.config import REPO_ROOT
from deploy.plumbing.fileio import write_json_atomic
from lumenseg.data.format import read_json
from lumenseg.paths import repo_commit

DEFAULT_OUT = REPO_ROOT / "models" / "reference"
# OpenVINO INT8 (NNCF), the fastest runtime that passes the export checks (1.3 MB); onnxruntime's
# QDQ INT8 (int8/, another 1.3 MB, x1.5 over FP32) is left out to keep the folder small
SHIPPED_RUNTIME_FOLDERS = ("int8_nncf",)

REFERENCE_RECIPE = [  # configs/experiment/reference.yaml, docs/training.md "The reference model"
    "lumenseg-synth out=data/reference cases=22 frames=40 test_cases=2 seed=7",
    "lumenseg-collect task=rounds experiment=reference",
    "lumenseg-export run=runs/reference/rounds/round_0/ensemble/final "
    "out=runs/reference/rounds/round_0/export/ensemble_rt data.root=runs/reference/rounds/data_0 "
    "runtimes=auto",
    "python -m lumenseg.export.model_card runs/reference/rounds --round 0 "
    "--export runs/reference/rounds/round_0/export/ensemble_rt --out models/reference",
]

FAILURE_MODES = [
    "Trained on simulated phantoms only (servo.world): real colonoscopy frames are out of "
    "distribution; the detector's 'no lumen' rule (deploy/decision.py) rejects masks over "
    "`max_area` of the frame and unsure outputs, but a confident wrong mask is still possible.",
    "Hues: tested on the held-out hue only; other colours, specular highlights or fluids that the "
    "renderer does not model are untested.",
    "The closed-loop numbers come from the simulated bench of this commit; the real rig's camera, "
    "latency and friction differ.",
]


LOSS_TEXT = {  # cfg.loss.name -> the card's words (lumenseg/losses.py)
    "dice": "L_DSC (the paper's loss)",
    "bce_dice": "BCE + Dice (ours; the paper trains with L_DSC)",
}


def _f(v, nd: int = 3) -> str:
    return "n/a" if v is None else (f"{v:.{nd}f}" if isinstance(v, float) else str(v))


def _acceptance_lines(acc: dict | None) -> list[str]:
    """The closed-loop acceptance section from benchmarks/reference_acceptance.py's JSON."""
    if not acc:
        return []
    rows = [f"| {c.get('criterion')} | {c.get('result')} | "
            + ", ".join(f"{k} {_f(v, 3)}" for k, v in c.items() if k not in ("criterion", "result"))
            + " |" for c in acc.get("criteria") or []]
    return ["## Acceptance (benchmarks/reference_acceptance.py)", "",
            f"Measured {_f(acc.get('when'))}, detector {_f(acc.get('detector'))}; "
            f"all pass: {_f(acc.get('all_pass'))}.", "",
            "| criterion | result | numbers |", "|---|---|---|", *rows, ""]


def render_model_card(info: dict) -> str:
    """MODEL_CARD.md text from ``info`` (keys: name, commit, recipe, loss, data, heldout,
    closed_loop, acceptance, rounds, seconds, model, failure_modes); every missing value renders
    as n/a."""
    heldout = info.get("heldout") or {}
    cl = info.get("closed_loop") or {}
    data = info.get("data") or {}
    lines = [
        f"# Model card: {info.get('name', 'reference')} lumen detector",
        "",
        "The SF + MF two-branch residual U-Net of Lazo et al. 2022 (the paper's network: the "
        "branches' logits averaged, then a sigmoid), trained with "
        f"{LOSS_TEXT.get(info.get('loss'), _f(info.get('loss')))}, members pre-trained and "
        "then fine-tuned jointly (`model=ensemble`), exported to ONNX for `deploy.LumenDetector`.",
        "Our additions: the training data (scripted camera paths plus closed-loop views from "
        "`lumenseg-collect`), the recipe below"
        + (", the BCE + Dice loss" if info.get("loss") == "bce_dice" else "")
        + " and the 'no lumen' rule of the detector.",
        "",
        "## Use",
        "",
        "```",
        "lumenseg-servo model_path=reference phantom_id=C           # the simulated bench",
        "python -m deploy reference VIDEO.mp4              # annotate a video",
        "lumenseg-train train.init_from=reference ...      # fine-tune on your data",
        "```",
        "",
        f"- Input: {_f(info.get('model', {}).get('input'))}; output: lumen probability, threshold "
        f"{_f(info.get('model', {}).get('threshold'))}.",
        "- Files: `model.onnx`, `manifest.json` (sha256, preprocessing, the runtime checks), "
        "`weights.pt` (plain state dict, `torch.load(..., weights_only=True)`), `weights.json` "
        "(how to build the model)"
        + (", and " + ", ".join(f"`{d}/`" for d in info.get("runtime_folders") or [])
           if info.get("runtime_folders") else "") + ".",
        f"- Runtimes checked against PyTorch at export and shipped: "
        f"{_f(', '.join((info.get('runtimes') or {}).get('shipped') or []) or None)}"
        + (f"; checked but not shipped: {', '.join(info['runtimes']['not_shipped'])} "
           "(re-export with `runtimes=auto` for those)"
           if (info.get("runtimes") or {}).get("not_shipped") else "")
        + (f"; failed the export's parity rule: {', '.join(info['runtimes']['refused'])}"
           if (info.get("runtimes") or {}).get("refused") else "") + ".",
        "",
        "## Data",
        "",
        f"- Training dataset: `{_f(data.get('root'))}`: {_f(data.get('cases'))} cases, "
        f"{_f(data.get('frames'))} frames, {_f(data.get('empty_fraction'))} of them with an empty "
        "mask (no lumen in view).",
        f"- Sources: {_f(data.get('sources'))}.",
        f"- Held-out test set: the cases {_f(data.get('test_cases'))} (a hue never seen in "
        "training), never collected or trained on.",
        "",
        "## Training-data provenance",
        "",
        *([f"- {s}" for s in info["provenance"]] if info.get("provenance") else
          ["- Real frames used in training, tuning or choosing this model: none (renders of "
           "`servo/world` only)."]),
        "",
        "## Recipe",
        "",
        f"- Commit: `{_f(info.get('commit'))}`; preset: `experiment=reference`.",
        "- Commands:",
        "",
        "```",
        *[str(c) for c in info.get("recipe") or []],
        "```",
        "",
        f"- Wall time: {_f(info.get('seconds'))}; CPU time: {_f(info.get('cpu_seconds'))} "
        "(s per stage of the run; 0 where a stage was already done).",
        "",
        "## Held-out DSC (median over frames)",
        "",
        "| Model | median DSC |",
        "|---|---|",
        *[f"| {k} | {_f(v)} |" for k, v in heldout.items()],
        "",
        *_acceptance_lines(info.get("acceptance")),
        "## Closed-loop check during training (the rounds' own, not the acceptance)",
        "",
        "Unperturbed navigation trials of at most `collect.max_time_s` simulated each"
        + (f" ({_f(cl.get('max_time_s'), 0)} s)" if cl.get("max_time_s") is not None else "")
        + ": a check that the round's model steers, usually too short to reach the goal, so "
        "progress is its measure.",
        "",
        "| trials | goal reached | progress mm | contacts / trial | contact time s / trial | MAE mm |",
        "|---|---|---|---|---|---|",
        f"| {_f(cl.get('trials'))} | {_f(cl.get('success_rate'), 2)} | "
        f"{_f(cl.get('progress_mm'), 1)} | {_f(cl.get('contacts'), 2)} | "
        f"{_f(cl.get('contact_time_s'), 2)} | {_f(cl.get('mae'), 2)} |",
        "",
        "## Known failure modes",
        "",
        *[f"- {m}" for m in (info.get("failure_modes") or FAILURE_MODES)],
        "",
    ]
    return "\n".join(lines)


def runtimes_line(manifest: dict) -> str:
    """The card's runtimes line from a manifest's ``checks`` (those that passed ship)."""
    checks = manifest.get("checks") or {}
    ok = sorted(k for k, c in checks.items() if c.get("passed"))
    bad = sorted(k for k, c in checks.items() if not c.get("passed"))
    return (f"- Runtimes checked against PyTorch at export and shipped: {_f(', '.join(ok) or None)}"
            + (f"; failed the export's parity rule: {', '.join(bad)}" if bad else "") + ".")


def update_card_runtimes(folder: Path) -> None:
    """Rewrite MODEL_CARD.md's runtimes line (and its INT8 line) after a runtime was added to
    a published folder (lumenseg.export.add_int8); the rest of the card is left as it is."""
    card = folder / "MODEL_CARD.md"
    manifest = read_json(folder / "manifest.json", "manifest.json")
    lines = [ln for ln in card.read_text().splitlines() if not ln.startswith("- INT8 (added")]
    out = []
    for ln in lines:
        if ln.startswith("- Files: `model.onnx`,") and "int8_nncf/" not in ln and (
                folder / "int8_nncf").is_dir():
            ln = ln.replace("`manifest.json` (", "`int8_nncf/` (the INT8 file), `manifest.json` (")
        if ln.startswith("- Runtimes checked against PyTorch"):
            ln = runtimes_line(manifest)
            r = manifest.get("int8_recipe")
            int8 = {k: c for k, c in (manifest.get("checks") or {}).items()
                    if k.endswith("/int8") and c.get("ran")}
            if r and int8:
                ln += "\n- INT8 (added to the published folder by `lumenseg.export.add_int8`, " + (
                    f"NNCF, bias correction {'on' if r.get('bias_correction') else 'off'}, "
                    f"{r.get('calibration_windows')} calibration windows; checked against onnxruntime "
                    "FP32 of model.onnx on synthetic windows never used for calibration): "
                    + "; ".join(
                        f"{k} mask agreement {100 * c['mask_agreement']:.3f} % on "
                        f"{c['frames']} windows"
                        + (f" ({100 * c['extra_check']['mask_agreement']:.3f} % on "
                           f"{c['extra_check']['frames']} more)" if c.get("extra_check") else "")
                        + (", passed" if c.get("passed") else ", refused")
                        for k, c in sorted(int8.items())) + " (rule: agreement >= 99.9 %).")
        out.append(ln)
    card.write_text("\n".join(out) + "\n")


def _rel(p) -> str:
    """``p`` relative to the repository when it lies inside it (a card names no machine's paths)."""
    try:
        return str(Path(p).resolve().relative_to(REPO_ROOT.resolve()))
    except ValueError:
        return str(p)


def _copy_runtimes(exp: Path, out: Path, extra: tuple[str, ...]) -> tuple[list[str], list[str]]:
    """Write ``out/manifest.json`` with the checks whose model file ships: ``model.onnx`` and the
    sub-folders named in ``extra`` (e.g. ``int8_nncf``, copied whole); the other checks are
    dropped, so the detector never looks for a file that is not there. Returns (shipped runtimes
    that passed, dropped runtimes)."""
    manifest = read_json(exp / "manifest.json", "manifest.json")
    kept, shipped, dropped, copied = {}, [], [], set()
    for k, c in (manifest.get("checks") or {}).items():
        rel = Path(str(c.get("model") or "model.onnx"))
        sub = rel.parent.as_posix()
        if sub != "." and (sub not in extra or not c.get("passed") or not (exp / rel).is_file()):
            dropped.append(k)  # left out, refused at export (its file would be dead weight), or absent
            continue
        if sub != "." and sub not in copied:
            if (out / sub).exists():
                shutil.rmtree(out / sub)
            shutil.copytree(exp / sub, out / sub)
            copied.add(sub)
        kept[k] = c
        if c.get("passed"):
            shipped.append(k)
    # a previous version's folder that this one does not ship (left out, or its checks refused)
    for sub in ("int8", "int8_nncf"):
        if sub not in copied and (out / sub).is_dir():
            shutil.rmtree(out / sub)
    if manifest.get("checks"):
        manifest["checks"] = kept
    write_json_atomic(out / "manifest.json", manifest)
    return shipped, dropped


def publish(rounds_dir: str | Path, out: str | Path = DEFAULT_OUT, round_k: int | None = None,
            recipe: list[str] | None = None, export: str | Path | None = None,
            extra: tuple[str, ...] = SHIPPED_RUNTIME_FOLDERS,
            acceptance: str | Path | None = None) -> Path:
    """Copy round ``round_k`` (default: the last) of ``rounds_dir`` into ``out`` with its card;
    ``extra``: the export's reduced-precision sub-folders shipped beside model.onnx;
    ``acceptance``: benchmarks/reference_acceptance.py's JSON for the card's acceptance table."""
    import torch

    commit = repo_commit()  # before this writes into a tracked models/ folder
    rd = Path(rounds_dir)
    rows = read_json(rd / "rounds.json", "rounds.json")["rounds"]
    row = rows[-1] if round_k is None else next(r for r in rows if r["round"] == round_k)
    # the round's own export (onnxruntime/fp32 checked), or a re-export of the same checkpoint
    # with more runtimes checked (lumenseg-export ... runtimes=auto)
    exp = Path(row["model"] if export is None else export)
    src_run = rd / f"round_{row['round']}" / "ensemble" / "final"
    if export is not None:
        got = read_json(exp / "manifest.json", "manifest.json").get("source_run")
        if got is None or Path(got).resolve() != src_run.resolve():
            raise ValueError(f"--export {exp}: manifest.json source_run is {got!r}, expected the "
                             f"round's checkpoint {src_run}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    shutil.copy2(exp / "model.onnx", out / "model.onnx")
    shipped, dropped = _copy_runtimes(exp, out, extra)
    refused = sorted(k for k, c in (read_json(exp / "manifest.json", "manifest.json")
                                    .get("checks") or {}).items() if not c.get("passed"))
    ck = torch.load(src_run / "checkpoint_final.pt",
                    map_location="cpu", weights_only=True)
    meta = ck["meta"]
    # float16 halves the file (the ONNX model keeps fp32); load_state_dict casts back to the
    # model's dtype, and fp16's 3 significant digits are plenty to start a fine-tuning from
    torch.save({k: v.half() if v.is_floating_point() else v for k, v in ck["model"].items()},
               out / "weights.pt")
    write_json_atomic(out / "weights.json", {
        "dtype": "float16 (load_state_dict casts to the model's dtype)",
        "build": {"kind": meta["kind"], "filters": meta["filters"], "mf_stem": meta["mf_stem"],
                  "n_frames": meta["n_frames"], "member_filters": meta.get("member_filters")},
        "meta": {k: meta[k] for k in ("image_size", "threshold", "normalization", "mode", "commit")
                 if k in meta}})
    manifest = read_json(out / "manifest.json", "manifest.json")
    ds = read_json(Path(row["data"]) / "dataset.json", "dataset.json")
    run_cfg = src_run / "config.yaml"
    loss = (OmegaConf.select(OmegaConf.load(run_cfg), "loss.name") if run_cfg.is_file()
            else None)
    info = {
        "name": out.name, "commit": commit, "loss": loss,
        "recipe": REFERENCE_RECIPE if recipe is None else recipe,
        "model": {"input": f"{manifest['T']} frames x {manifest['height']}x{manifest['width']} px "
                           f"{manifest.get('color_order', '')}",
                  "threshold": manifest.get("threshold")},
        "data": {"root": _rel(row["data"]), **(row.get("dataset") or {}),
                 "sources": sorted({_rel(s) if s != "synthetic" else s
                                    for s in [ds.get("source"), *ds.get("merged_from", [])] if s}),
                 "test_cases": ds.get("test_cases")},
        "heldout": row.get("heldout_median_dsc"), "closed_loop": row.get("closed_loop"),
        "acceptance": None if acceptance is None else read_json(Path(acceptance), "acceptance"),
        "seconds": row.get("seconds"), "cpu_seconds": row.get("cpu_seconds"),
        "runtimes": {"shipped": shipped,
                     "not_shipped": [k for k in dropped if k not in refused],
                     "refused": refused},
        "runtime_folders": sorted(d for d in extra if (out / d).is_dir()),
    }
    (out / "MODEL_CARD.md").write_text(render_model_card(info))
    return out


def _run(a: argparse.Namespace) -> None:
    try:
        out = publish(a.rounds_dir, a.out, a.round, export=a.export, acceptance=a.acceptance)
    except (KeyError, StopIteration) as e:  # a rounds folder without what it should hold
        raise ValueError(f"{a.rounds_dir}: {e!r}") from e
    print(f"wrote {out} (model.onnx, manifest.json, weights.pt, weights.json, MODEL_CARD.md)")


def main(argv: list[str] | None = None) -> int:
    """Exit codes (deploy/plumbing/commands.py): 2 a rounds folder that cannot be published."""
    p = ArgumentParser(prog="python -m lumenseg.export.model_card", description=__doc__.split(
        "\n\n")[0])
    p.add_argument("rounds_dir", help="the rounds folder of lumenseg-collect task=rounds")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT)
    p.add_argument("--round", type=int, default=None, help="which round (default: the last)")
    p.add_argument("--export", type=Path, default=None,
                   help="model folder to ship instead of the round's own export (a re-export of "
                        "the round's ensemble checkpoint with runtimes=auto)")
    p.add_argument("--acceptance", type=Path, default=None,
                   help="benchmarks/reference_acceptance.py's JSON: the card's acceptance table")
    return argparse_command(p, _run, argv)


if __name__ == "__main__":
    sys.exit(main())
