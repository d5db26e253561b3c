"""Training throughput (images/s) of SF and MF: FP32 vs bf16 autocast vs channels_last vs both,
in one run with the four variants' steps interleaved (so machine load hits them alike).

One training step = forward + Dice loss + backward + Adam step on a random batch (batch 8 by
default), default filters (16, 32, 48, 64), exactly as lumenseg.training runs it
(lumenseg.training.precision: bf16 autocast, channels_last 2-D conv weights, FP32 Conv3d).
On CUDA (when available) the same four variants run on the GPU too.
Writes benchmarks/results/train_throughput.json.

    python benchmarks/train_throughput.py [--threads 1] [--batch 8] [--iters 6] [--sizes 128] [--compile]
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
import platform
import time
from pathlib import Path

import torch

from deploy.plumbing.fileio import write_json_atomic
from lumenseg.losses import DiceLoss
from lumenseg.models import build_model, count_parameters
from lumenseg.training.precision import Precision, autocast, cpu_has_bf16, prepare_model

OUT = Path(__file__).resolve().parent / "results" / "train_throughput.json"
VARIANTS = {"fp32": (False, False, False), "bf16": (True, False, False),
            "channels_last": (False, True, False), "bf16+channels_last": (True, True, False)}
COMPILED = {"bf16+channels_last+compile": (True, True, True)}  # --compile: torch.compile (inductor)


def make_step(kind: str, size: int, batch: int, device: torch.device, amp: bool, cl: bool,
              compiled: bool = False):
    torch.manual_seed(0)
    model = build_model(kind).to(device)
    prepare_model(model, Precision(device.type, amp, cl, "benchmark"))
    net = torch.compile(model) if compiled else model
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    loss_fn = DiceLoss()
    x = torch.rand(batch, 3, 3, size, size, device=device)
    y = (torch.rand(batch, 1, size, size, device=device) > 0.5).float()

    def step() -> None:
        with autocast(device, amp):
            logits = net(x)
        loss = loss_fn(logits.float(), y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if device.type == "cuda":
            torch.cuda.synchronize()

    return step, count_parameters(model)


def bench(kind: str, size: int, batch: int, iters: int, warmup: int,
          device: torch.device, compiled: bool = False) -> list[dict]:
    """The variants of one model/size, one step each per round (with ``compiled``, also
    torch.compile's; its compilation happens in the warm-up steps, its time is recorded)."""
    variants = {**VARIANTS, **(COMPILED if compiled else {})}
    steps = {v: make_step(kind, size, batch, device, *variants[v]) for v in variants}
    wall = {v: 0.0 for v in variants}
    cpu = {v: 0.0 for v in variants}
    first = {}
    for i in range(-max(warmup, 2 if compiled else warmup), iters):
        for v, (step, _) in steps.items():
            t0, c0 = time.perf_counter(), time.thread_time()
            step()
            first.setdefault(v, time.perf_counter() - t0)
            if i >= 0:
                wall[v] += time.perf_counter() - t0
                cpu[v] += time.thread_time() - c0
    rows = []
    for v in variants:
        rows.append({"kind": kind, "size_px": size, "batch": batch, "iters": iters,
                     "device": str(device), "variant": v, "parameters": steps[v][1],
                     "seconds_per_step": wall[v] / iters,
                     "images_per_s": batch * iters / wall[v],
                     "images_per_thread_cpu_s": batch * iters / max(cpu[v], 1e-9),
                     "first_step_s": first[v]})
    base = rows[0]["images_per_s"]
    for r in rows:
        r["speedup_vs_fp32"] = r["images_per_s"] / base
    return rows


def markdown_table(rows: list[dict]) -> str:
    lines = ["| device | model | input px | variant | images/s | x vs FP32 (same run) |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['device']} | {r['kind']} | {r['size_px']} | {r['variant']} | "
                     f"{r['images_per_s']:.1f} | x{r['speedup_vs_fp32']:.2f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--iters", type=int, default=6)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--sizes", type=int, nargs="+", default=[128])
    ap.add_argument("--kinds", nargs="+", default=["sf", "mf"])
    ap.add_argument("--compile", action="store_true",
                    help="also time bf16+channels_last under torch.compile (needs a C++ compiler)")
    ap.add_argument("--note", default="")
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    devices = [torch.device("cpu")] + ([torch.device("cuda")] if torch.cuda.is_available() else [])
    load0 = os.getloadavg()
    rows = []
    for dev in devices:
        iters = a.iters if dev.type == "cpu" else max(a.iters, 20)
        for size in a.sizes:
            for kind in a.kinds:
                for r in bench(kind, size, a.batch, iters, a.warmup, dev, a.compile):
                    print(f"{dev} {kind} {size}px batch {a.batch} {r['variant']:18s}: "
                          f"{r['images_per_s']:6.2f} img/s (x{r['speedup_vs_fp32']:.2f})",
                          flush=True)
                    rows.append(r)
    write_json_atomic(a.out, {
        "benchmark": "train_throughput", "what": "forward+DiceLoss+backward+Adam step, random "
        "data; fp32 / bf16 autocast / channels_last / both, interleaved per round",
        "torch": torch.__version__, "threads": a.threads, "cpu_has_bf16": cpu_has_bf16(),
        "cpu": platform.processor() or platform.machine(), "cpu_count": os.cpu_count(),
        "loadavg_start": load0, "loadavg_end": os.getloadavg(), "note": a.note,
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        "results": rows})
    print(markdown_table(rows))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
