"""Real-time factor of the simulated servo loop and its per-step time split.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/servo_loop.py [--model MODEL_DIR] [--path A]

One navigation trial (path A by default, opening -> goal plane, default sim rig: 320x240 camera,
10 Hz) steered by the oracle detector, so the trajectory does not depend on a trained network.
With --model (an export folder) the control uses that network instead; without it an untrained
ensemble (random init, 256x256, exported like lumenseg-export does) runs as a shadow detector on
every frame, so its cost is in the split. Split per control step: render (camera frame),
detect (oracle moments + ONNX), physics (world stepping), control (the rest of the tick).
Writes benchmarks/results/servo_loop.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

from deploy import LumenDetector
from deploy.plumbing.config import CONFIG_DIR, plain_config
from deploy.plumbing.fileio import write_json_atomic
from servo.loop.detection import OracleDetector
from servo.loop.run import build_rig, run_loop

RESULTS = Path(__file__).resolve().parent / "results" / "servo_loop.json"


class Timed:
    """Accumulates the wall time of calls to ``fn`` under ``key``."""

    def __init__(self, fn, acc: dict, key: str):
        self.fn, self.acc, self.key = fn, acc, key

    def __call__(self, *a, **k):
        t0 = time.perf_counter()
        try:
            return self.fn(*a, **k)
        finally:
            self.acc[self.key] = self.acc.get(self.key, 0.0) + time.perf_counter() - t0


def untrained_ensemble(folder: Path, size: int = 256) -> Path:
    import torch

    from lumenseg.export.export import export_onnx
    from lumenseg.export.folder import build_manifest, onnx_opset, save_onnx, write_manifest
    from lumenseg.models import build_model

    torch.manual_seed(0)
    model = build_model("ensemble").eval()
    folder.mkdir(parents=True, exist_ok=True)
    proto = export_onnx(model, folder / "raw.onnx", 3, (size, size))
    m = build_manifest(T=3, height=size, width=size, model_kind="ensemble", opset=onnx_opset(proto),
                       source_run="benchmark (random init)", precision="fp32")
    save_onnx(proto, folder / "model.onnx", m)
    (folder / "raw.onnx").unlink()
    write_manifest(folder, m)
    return folder


def main(argv: list[str] | None = None) -> int:
    from hydra import compose, initialize_config_dir

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", type=Path, default=None, help="export folder to steer with")
    p.add_argument("--path", default="A")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--size", type=int, default=256, help="input size of the untrained ensemble")
    p.add_argument("--overrides", nargs="*", default=[], help="extra servo config overrides")
    p.add_argument("--out", type=Path, default=RESULTS)
    a = p.parse_args(argv)
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("servo", overrides=["detector=oracle", f"phantom_id={a.path}", *a.overrides])
    plain = plain_config(cfg)
    acc: dict = {}
    with tempfile.TemporaryDirectory(prefix="lumenseg-servo-bench-") as tmp:
        model_dir = a.model or untrained_ensemble(Path(tmp) / "ensemble", a.size)
        onnx = LumenDetector(model_dir, threads=a.threads)
        rig = build_rig(plain, a.path, 0)
        rig.read_frame = Timed(rig.read_frame, acc, "render")
        rig.clock._advance = Timed(rig.clock._advance, acc, "physics")
        if a.model is None:
            oracle = OracleDetector(rig.ground_truth_mask)

            class Shadow:  # steer with the oracle, pay for the network on every frame
                def update(self, frame):
                    onnx.update(frame)
                    return oracle.update(frame)

            det = Shadow()
        else:
            det = onnx
        det.update = Timed(det.update, acc, "detect")
        t0 = time.perf_counter()
        res = run_loop(plain, rig, Path(tmp) / "telemetry.csv", 0, detector=det)
        wall = time.perf_counter() - t0
    steps = max(res.steps - 1, 1)
    split = {k: 1000.0 * v / steps for k, v in acc.items()}
    split["control"] = 1000.0 * wall / steps - sum(split.values())
    out = {"path": a.path, "outcome": res.state.value, "reason": res.reason,
           "steering": "model" if a.model else "oracle (untrained ensemble as shadow detector)",
           "model": str(a.model) if a.model else f"ensemble {a.size}x{a.size} random init",
           "camera": list(rig.frame_wh), "rate_hz": plain["loop"]["rate_hz"],
           "sim_time_s": res.t_end, "wall_time_s": wall, "realtime_factor": res.t_end / wall,
           "steps": res.steps, "per_step_ms": split, "threads": a.threads,
           "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                       "loadavg": os.getloadavg()}}
    runs = json.loads(a.out.read_text()).get("runs", []) if a.out.is_file() else []
    key = (out["model"], out["path"], tuple(out["camera"]), a.threads)
    runs = [r for r in runs if (r["model"], r["path"], tuple(r["camera"]), r["threads"]) != key]
    write_json_atomic(a.out, {"runs": runs + [out]}, sort_keys=False)
    print(json.dumps(out, indent=2))
    return 0 if res.state.value == "DONE" else 1


if __name__ == "__main__":
    raise SystemExit(main())
