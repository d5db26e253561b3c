"""Training throughput (images/s) of the SF and MF models at 128 and 256 px.

One training step = forward + Dice loss + backward + Adam step on a random batch (batch 8 by
default), with the default filters (16, 32, 48, 64). CPU with ``--threads`` torch threads, and
CUDA (bf16 autocast, channels_last) when available. Writes benchmarks/results/train_throughput.json.

    python benchmarks/train_throughput.py [--threads 2] [--batch 8] [--iters 3] [--sizes 128 256]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import torch

from lumenseg.data.format import write_json_atomic
from lumenseg.losses import DiceLoss
from lumenseg.models import build_model, count_parameters
from lumenseg.training.engine import autocast

OUT = Path(__file__).resolve().parent / "results" / "train_throughput.json"


def bench(kind: str, size: int, batch: int, iters: int, warmup: int, device: torch.device) -> dict:
    torch.manual_seed(0)
    model = build_model(kind).to(device)
    if device.type == "cuda":
        model.to(memory_format=torch.channels_last)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    loss_fn = DiceLoss()
    x = torch.rand(batch, 3, 3, size, size, device=device)
    y = (torch.rand(batch, 1, size, size, device=device) > 0.5).float()

    def step() -> None:
        with autocast(device, True):
            logits = model(x)
        loss = loss_fn(logits.float(), y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    for _ in range(warmup):
        step()
    if device.type == "cuda":
        torch.cuda.synchronize()
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(iters):
        step()
    if device.type == "cuda":
        torch.cuda.synchronize()
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"kind": kind, "size_px": size, "batch": batch, "iters": iters,
            "device": str(device), "parameters": count_parameters(model),
            "seconds_per_step": dt / iters, "images_per_s": batch * iters / dt,
            # CPU seconds of this process per step: less sensitive to other jobs on the machine
            "cpu_seconds_per_step": cpu / iters, "images_per_cpu_s": batch * iters / cpu}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--iters", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--sizes", type=int, nargs="+", default=[128, 256])
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    devices = [torch.device("cpu")] + ([torch.device("cuda")] if torch.cuda.is_available() else [])
    rows = []
    for dev in devices:
        iters = a.iters if dev.type == "cpu" else max(a.iters, 20)
        for size in a.sizes:
            for kind in ("sf", "mf"):
                r = bench(kind, size, a.batch, iters, a.warmup if dev.type == "cpu" else 5, dev)
                print(f"{dev} {kind} {size}px batch {a.batch}: {r['images_per_s']:.2f} img/s "
                      f"({r['seconds_per_step']:.3f} s/step, {r['images_per_cpu_s']:.2f} img per CPU-s)", flush=True)
                rows.append(r)
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    write_json_atomic(a.out, {
        "load_average_1_5_15": load, "cpu_count": os.cpu_count(),
        "benchmark": "train_throughput", "what": "forward+DiceLoss+backward+Adam step, random data",
        "torch": torch.__version__, "threads": a.threads, "cpu": platform.processor() or
        platform.machine(), "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available()
        else None, "results": rows})
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
