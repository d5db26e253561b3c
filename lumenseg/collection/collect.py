"""``lumenseg-collect``: closed-loop data aggregation (DAgger-style) on the simulated rig.

    lumenseg-collect detector=oracle out=data/loop collect.trials=8        # task=collect
    lumenseg-collect detector=onnx model_path=runs/x/export/ensemble out=data/loop_r1
    lumenseg-collect task=evaluate model_path=runs/x/export/ensemble        # closed loop only
    lumenseg-collect task=rounds rounds.base_data=data/synth rounds.n=3     # train -> export ->
                                                                            # collect -> merge -> ...

``task=collect`` runs the servo loop (servo.loop.run.run_loop, the same loop as lumenseg-servo) on the
simulated bench with the given detector and perturbations: a random start bend, Gaussian noise on
the detected centre, dropped detections, and deliberate excursions (the centre the controller sees
is offset for a while, so the robot steers towards the wall). Every frame the detector was given
is written with the rig's ground-truth mask, one case per trial, frames consecutive at the
control rate (so MF windows are real). The perturbations change only what the controller sees;
the labels are the renderer's truth. ``task=rounds`` is in lumenseg.collection.rounds.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from deploy.detector import Detection
from deploy.plumbing.config import check_keys, plain_config
from deploy.plumbing.fileio import write_json_atomic
from lumenseg.collection.wall_views import wall_clip
from lumenseg.data.format import (
    DATASET_JSON,
    read_json,
    write_case,
    write_dataset_json,
)
from servo.analysis.metrics import navigation_metrics
from servo.experiments.bench import calibrate, centering_start
from servo.loop.detection import make_detector
from servo.loop.run import build_rig, run_loop
from servo.loop.telemetry import read_telemetry
from servo.world.appearance import TRAIN_HUES

PERTURB_KEYS = ("start_bend_rev", "noise_px", "dropout", "excursion_prob", "excursion_s",
                "excursion_px")


def log(msg: str) -> None:
    print(f"[collect] {msg}", flush=True)


class PerturbedDetector:
    """Wraps a detector: records every frame it is given (with the rig's ground-truth mask) and
    perturbs the detection the loop sees. Pixels are scaled from a 640 px wide image.

    noise_px: std of Gaussian noise on the centre; dropout: probability of a missed detection;
    excursion_prob: probability per frame of starting an excursion (centre offset by
    excursion_px in a random direction for excursion_s seconds); dt: s between frames.
    """

    def __init__(self, inner, rig, rng: np.random.Generator, dt: float, noise_px: float = 0.0,
                 dropout: float = 0.0, excursion_prob: float = 0.0, excursion_s: float = 2.0,
                 excursion_px: float = 0.0, record: bool = True, **_: object) -> None:
        self.inner, self.rig, self.rng, self.dt = inner, rig, rng, float(dt)
        scale = float(rig.frame_wh[0]) / 640.0
        self.noise_px, self.excursion_px = float(noise_px) * scale, float(excursion_px) * scale
        self.dropout, self.excursion_prob = float(dropout), float(excursion_prob)
        self.excursion_s = float(excursion_s)
        self.record = bool(record)
        self.frames: list[np.ndarray] = []
        self.masks: list[np.ndarray] = []
        self._bias = np.zeros(2)
        self._left = 0.0
        self.excursions = 0
        self.dropouts = 0

    def reset(self) -> None:
        if hasattr(self.inner, "reset"):
            self.inner.reset()

    def _offset(self) -> np.ndarray:
        if self._left <= 0 and self.excursion_px > 0 and self.rng.random() < self.excursion_prob:
            phi = self.rng.uniform(0, 2 * math.pi)
            self._bias = self.excursion_px * np.array([math.cos(phi), math.sin(phi)])
            self._left = self.excursion_s
            self.excursions += 1
        off = self._bias.copy() if self._left > 0 else np.zeros(2)
        self._left -= self.dt
        if self.noise_px > 0:
            off += self.rng.normal(0.0, self.noise_px, 2)
        return off

    def update(self, frame):
        det = self.inner.update(frame)
        if self.record and frame is not None:
            gt = self.rig.ground_truth_mask()
            if gt is not None:
                self.frames.append(np.array(frame, dtype=np.uint8, copy=True))
                self.masks.append((np.asarray(gt) > 0).astype(np.uint8))
        off = self._offset()
        if not det.found:
            return det
        if self.dropout > 0 and self.rng.random() < self.dropout:
            self.dropouts += 1
            return Detection(False, None, None, det.mask, det.area, det.latency_s, "dropout")

        def shift(c):
            return None if c is None else (float(c[0] + off[0]), float(c[1] + off[1]))

        return Detection(True, shift(det.center), shift(det.raw_center), det.mask, det.area,
                         det.latency_s, getattr(det, "reason", "ok"))


def check_collect(plain: dict) -> dict:
    """The ``collect`` section, validated (a clear error names the key)."""
    c = dict(plain["collect"])
    p = check_keys(c["perturb"], PERTURB_KEYS, "collect.perturb")
    for k in ("dropout", "excursion_prob"):
        if not 0.0 <= float(p.get(k, 0.0)) <= 1.0:
            raise ValueError(f"collect.perturb.{k} = {p[k]}, expected a probability in [0, 1]")
    if int(c["trials"]) < 1:
        raise ValueError(f"collect.trials = {c['trials']}, expected >= 1")
    paths = list(c["paths"])
    for path in paths:
        if path not in ("A", "B", "C", "D"):
            raise ValueError(f"collect.paths: unknown path {path!r}; expected A, B, C or D")
    if plain["rig"]["kind"] != "sim":
        raise ValueError("lumenseg-collect runs on the simulated rig (rig=sim): it needs the "
                         "ground-truth masks")
    if plain.get("detector") not in ("oracle", "onnx"):
        raise ValueError(f"detector: expected oracle or onnx, got {plain.get('detector')!r}")
    if plain.get("detector") == "onnx" and not plain.get("model_path"):
        raise ValueError("detector=onnx needs model_path=PATH (an exported model folder) or "
                         "model_path=reference")
    if int(c["centering_trials"]) < 0 or not float(c["centering_time_s"]) > 0:
        raise ValueError(f"collect.centering_trials = {c['centering_trials']} (>= 0) and "
                         f"collect.centering_time_s = {c['centering_time_s']} (> 0) expected")
    return {"trials": int(c["trials"]), "paths": paths, "perturb": p,
            "centering_trials": int(c["centering_trials"]),
            "centering_time_s": float(c["centering_time_s"]),
            "max_time_s": float(c["max_time_s"]), "prefix": str(c["prefix"]),
            "hues": list(c["hues"] or TRAIN_HUES), "force": bool(c["force"])}


def _calibrations(plain: dict, paths, seed: int, out: Path) -> dict:
    """J_hat per path with the oracle at the straight pose (servo.experiments.bench.calibrate)."""
    oracle = dict(plain, detector="oracle", J=None)
    return {p: calibrate(oracle, p, seed, out)[0] for p in paths}


def _start(mode: str, tcfg: dict, s: int, rng: np.random.Generator, pert: dict) -> list[float]:
    """q0 of one trial: navigation, the tip at the opening with a random bend up to
    ``start_bend_rev``; centering, the paper's centring start (servo.experiments.bench.centering_start:
    in front of the mould face, the lumen >= start_offset_px from the image centre)."""
    if mode == "centering":
        return list(centering_start(tcfg, s, dict(tcfg["experiments"]))[0])
    a = rng.uniform(0.0, float(pert.get("start_bend_rev", 0.0)))
    phi = rng.uniform(0.0, 2 * math.pi)
    return [float(a * math.cos(phi)), float(a * math.sin(phi)), 0.0]


def run_trials(plain: dict, out: Path, record: bool, perturb: bool, seed: int | None = None,
               trials: int | None = None, tag: str = "", mode: str = "navigation"
               ) -> tuple[list[dict], list[tuple]]:
    """Run ``collect.trials`` trials (paths cycled, training hues cycled) with the configured
    detector; returns (rows, [(case_id, meta, frames, masks), ...]) (frames only if ``record``).
    ``mode="centering"``: ``collect.centering_trials`` centring trials instead (path A, no
    insertion, ``collect.centering_time_s`` each; seeds apart from the experiments' and the
    navigation trials')."""
    c = check_collect(plain)
    seed = int(plain["seed"]) if seed is None else int(seed)
    centering = mode == "centering"
    n = (c["centering_trials"] if centering else c["trials"]) if trials is None else int(trials)
    paths = ["A"] if centering else c["paths"]
    tel_dir = out / "telemetry"
    tel_dir.mkdir(parents=True, exist_ok=True)
    J = _calibrations(plain, sorted(set(paths[k % len(paths)] for k in range(n))), seed,
                      out) if plain.get("J") is None and n > 0 else None
    pert = dict(c["perturb"]) if perturb else {}
    shared = None
    if plain["detector"] == "onnx":
        shared = make_detector("onnx", plain["model_path"], None, plain.get("threads"),
                               fov=None)  # the simulated camera draws no sensor border
    rows, cases = [], []
    rate = float(plain["loop"]["rate_hz"])
    for k in range(n):
        path = paths[k % len(paths)]
        hue = float(c["hues"][(k + seed) % len(c["hues"])])
        s = seed * 10000 + (5000 if centering else 0) + k
        rng = np.random.default_rng([s, 41])
        tcfg = dict(plain, hue=hue, J=(J[path].tolist() if J is not None else plain["J"]))
        q0 = _start(mode, tcfg, s, rng, pert)
        rig = build_rig(tcfg, path, s, q0=q0)
        inner = shared if shared is not None else make_detector("oracle", rig=rig)
        det = PerturbedDetector(inner, rig, rng, 1.0 / rate, record=record, **pert)
        det.reset()
        tel = tel_dir / f"{tag}{k:03d}.csv"
        t0 = time.perf_counter()
        ov = ({"insertion": False, "on_timeout": "done", "max_time_s": c["centering_time_s"]}
              if centering else {"insertion": True, "max_time_s": c["max_time_s"]})
        res = run_loop(tcfg, rig, tel, s, detector=det, overrides=ov)
        row = {"trial": k, "mode": mode, "path": path, "hue": hue, "seed": s, "q0": q0,
               "outcome": res.state.value, "reason": res.reason, "sim_time_s": res.t_end,
               "wall_time_s": time.perf_counter() - t0, "frames": len(det.frames),
               "excursions": det.excursions, "dropouts": det.dropouts,
               "success": res.state.value == "DONE" and res.reason == "goal reached",
               "progress_mm": float(rig.world.progress_mm)}
        try:
            t = read_telemetry(tel)
            tip = np.stack([t["tip_x"], t["tip_y"], t["tip_z"]], axis=1)[:-1]
            m = navigation_metrics(t["t"][:-1], tip, rig.centerline(), t["state"][:-1],
                                   t["contact"][:-1])
            row.update({k2: m.get(k2) for k2 in ("mae", "maxae", "contacts", "contact_time_s")})
        except (ValueError, KeyError) as e:
            row["metrics_error"] = str(e)
        if record:
            row["empty_fraction"] = (float(np.mean([not m.any() for m in det.masks]))
                                     if det.masks else None)
            cid = f"{c['prefix']}_{'cen_' if centering else ''}{k:03d}"
            meta = {"source": "closed_loop", "mode": mode, "subject": path, "path": path, "hue": hue,
                    "fps": rate, "seed": s, "detector": plain["detector"],
                    "model": plain.get("model_path"), "perturb": pert, "outcome": row["outcome"],
                    "reason": row["reason"], "held_out_hue": False,
                    **border_record(plain["rig"].get("camera"))}
            cases.append((cid, meta, det.frames, det.masks))
        log(f"{mode} trial {k} path {path} hue {hue:g}: {row['outcome']} ({row['reason']}), "
            f"{row['progress_mm']:.0f} mm, {row.get('contacts')} contacts, {row['frames']} frames, "
            f"{row['wall_time_s']:.1f} s")
        rows.append(row)
    return rows, cases


def border_record(cam: dict | None) -> dict:
    """The rig camera's black border for case.json (``camera.border``, read back by
    lumenseg.data.case_fov.case_fov_mask: one FOV for the labels, training and evaluation)."""
    cam = dict(cam or {})
    if cam.get("border") in (None, "none"):
        return {}
    return {"camera": {"border": str(cam["border"]),
                       "border_radius": float(cam.get("border_radius", 0.8))}}


def summarise(rows: list[dict]) -> dict:
    """Means over trials (NaN-free values only) and the goal rate."""
    out: dict = {"trials": len(rows), "success_rate": float(np.mean([r["success"] for r in rows]))
                 if rows else None}
    for k in ("progress_mm", "mae", "maxae", "contacts", "contact_time_s", "frames",
              "empty_fraction"):
        v = np.array([r[k] for r in rows if r.get(k) is not None], dtype=float)
        v = v[np.isfinite(v)]
        out[k] = float(v.mean()) if v.size else None
    return out


def wall_cases(plain: dict) -> list[tuple]:
    """``collect.wall_clips`` scripted clips turning from the lumen into the wall
    (lumenseg.collection.wall_views; ``collect.wall_frames`` frames each, training hues, the rig camera)."""
    c = dict(plain["collect"])
    n, f = int(c["wall_clips"] or 0), int(c["wall_frames"])
    cam = dict(plain["rig"]["camera"])
    size = (int(cam["width"]), int(cam["height"]))
    out = []
    seed = int(plain["seed"])
    for j in range(n):
        renders, info = wall_clip(seed * 100000 + j, f, size, list(c["hues"] or TRAIN_HUES),
                                  camera=cam)
        meta = {"source": "wall_clip", "subject": info["path"], **info, "fps": 10.0,
                "seed": seed * 100000 + j, "held_out_hue": False, **border_record(cam)}
        out.append((f"{c['prefix']}_wall_{j:03d}", meta,
                    [np.ascontiguousarray(r.image_rgb[..., ::-1]) for r in renders],
                    [r.mask for r in renders]))
    return out


def clips(cases: list[tuple], clip: int | None, every: int | None):
    """Whole trials (``clip`` None) or, per trial, clips of ``clip`` consecutive frames starting
    every ``every`` frames (cases ``<id>_<j>``): fewer, still consecutive frames per trial."""
    for cid, meta, frames, masks in cases:
        if not clip or meta.get("source") != "closed_loop":
            yield cid, meta, frames, masks
            continue
        clip, every = int(clip), int(every or clip)
        if clip < 3 or every < clip:
            raise ValueError(f"collect.clip_frames = {clip} (>= 3) and clip_every = {every} "
                             "(>= clip_frames) expected")
        for j, a in enumerate(range(0, max(len(frames) - clip + 1, 0), every)):
            yield (f"{cid}_{j:02d}", {**meta, "first_step": a}, frames[a:a + clip],
                   masks[a:a + clip])


def collect(cfg) -> dict:
    """``task=collect``: run perturbed trials and write them as cases of the dataset ``out``
    (dataset.json lists old and new cases; the new ones are never test cases)."""
    plain = plain_config(cfg)
    check_collect(plain)
    out = Path(plain["out"])
    summary_path = out / "collect.json"
    if summary_path.is_file() and not plain["collect"]["force"]:
        log(f"{out}: already collected ({summary_path}); collect.force=true collects again")
        return read_json(summary_path, "collect summary")
    out.mkdir(parents=True, exist_ok=True)
    rows, cases = run_trials(plain, out / ".collect", record=True, perturb=True)
    cen_rows, cen_cases = run_trials(plain, out / ".collect", record=True, perturb=True,
                                     tag="cen_", mode="centering")
    cases += cen_cases + wall_cases(plain)
    ids = []
    clip, every = plain["collect"].get("clip_frames"), plain["collect"].get("clip_every")
    n_frames = n_empty = 0
    for cid, meta, frames, masks in clips(cases, clip, every):
        if len(frames) < 3:
            log(f"{cid}: only {len(frames)} frame(s), not written (MF windows need 3)")
            continue
        write_case(out, cid, frames, masks, meta)
        ids.append(cid)
        n_frames += len(frames)
        n_empty += sum(not m.any() for m in masks)
    old = read_json(out / DATASET_JSON, "dataset.json") if (out / DATASET_JSON).is_file() else {}
    listed = [c for c in old.get("cases", []) if c not in ids] + ids
    write_dataset_json(out, str(old.get("name", out.name)), listed, source="closed_loop",
                       test_cases=list(old.get("test_cases", [])))
    s = {"out": str(out), "cases": ids, "detector": plain["detector"],
         "model": plain.get("model_path"), "perturb": plain["collect"].get("perturb"),
         "summary": summarise(rows), "trials": rows, "centering_trials": cen_rows,
         "frames_written": n_frames,
         "empty_fraction_written": n_empty / n_frames if n_frames else None}
    write_json_atomic(summary_path, s)
    log(f"{len(ids)} cases, {n_frames} frames -> {out} "
        f"(empty masks {100 * (s['empty_fraction_written'] or 0):.1f}%, goal "
        f"{100 * (s['summary']['success_rate'] or 0):.0f}%)")
    return s


def closed_loop(cfg, out: Path | None = None) -> dict:
    """``task=evaluate``: unperturbed navigation trials with the detector (no frames kept)."""
    plain = plain_config(cfg)
    c = dict(plain["collect"])
    out = Path(out or plain["out_dir"])
    rows, _ = run_trials(plain, out, record=False, perturb=False,
                         trials=int(c["eval_trials"]), tag="eval_")
    s = {"detector": plain["detector"], "model": plain.get("model_path"),
         "summary": summarise(rows), "trials": rows}
    write_json_atomic(out / "closed_loop.json", s)
    return s
