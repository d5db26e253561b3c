"""How the ensemble's two members can share the 2 cores in OpenVINO, timed side by side.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/openvino_members.py models/reference/int8_nncf/model.onnx \
        [--size 128] [--iters 300] [--out benchmarks/results/openvino_members.json]

One thread per compiled model, batch 1, interleaved rounds: the one graph; SF then MF compiled
apart and run one after the other; both ``start_async()`` then both ``wait()`` (what
``members="parallel"`` does); MF's ``infer()`` in a second Python thread (OpenVINO releases the
GIL). Then the throughput of two processes each running the graph, against one. Writes p50s
(ms) to JSON. A measurement, not a test; needs the ensemble graph of lumenseg-export.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from deploy.plumbing.fileio import write_json_atomic  # noqa: E402
from deploy.sessions import ensemble_split  # noqa: E402

CFG = {"INFERENCE_NUM_THREADS": 1, "NUM_STREAMS": 1, "PERFORMANCE_HINT": "LATENCY",
       "ENABLE_CPU_PINNING": False}


def _compile(path: str, size: int):
    import openvino as ov

    core = ov.Core()
    m = core.read_model(path)
    m.reshape({m.inputs[0].get_any_name(): [1, 3, 3, size, size]})
    split = ensemble_split(m)
    if split is None:
        raise SystemExit(f"{path}: not an ensemble graph (sigmoid(c * (a + b)))")
    param = m.get_parameters()[0]
    members = [core.compile_model(ov.Model([p], [param], f"m{i}"), "CPU", CFG)
               .create_infer_request() for i, p in enumerate(split[0])]
    return core.compile_model(m, "CPU", CFG).create_infer_request(), members


def _graph_loop(path: str, size: int, n: int, q) -> None:
    g, _ = _compile(path, size)
    x = np.random.rand(1, 3, 3, size, size).astype(np.float32)
    for _ in range(10):
        g.infer({0: x})
    t = time.perf_counter()
    for _ in range(n):
        g.infer({0: x})
    q.put((time.perf_counter() - t) / n)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("model", help="an ensemble ONNX file (e.g. models/reference/int8_nncf/model.onnx)")
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--iters", type=int, default=300)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "openvino_members.json")
    a = p.parse_args(argv)
    g, reqs = _compile(a.model, a.size)
    x = np.random.rand(1, 3, 3, a.size, a.size).astype(np.float32)
    go, done = threading.Event(), threading.Event()

    def helper() -> None:
        while True:
            go.wait()
            go.clear()
            reqs[1].infer({0: x}, share_inputs=True)
            done.set()

    threading.Thread(target=helper, daemon=True).start()

    def threaded() -> None:
        go.set()
        reqs[0].infer({0: x}, share_inputs=True)
        done.wait()
        done.clear()

    def asyn() -> None:
        for r in reqs:
            r.start_async({0: x}, share_inputs=True)
        for r in reqs:
            r.wait()

    fs = {"graph": lambda: g.infer({0: x}),
          "members_sequential": lambda: [r.infer({0: x}) for r in reqs],
          "members_async": asyn, "members_two_threads": threaded}
    ts: dict[str, list[float]] = {k: [] for k in fs}
    for _ in range(10):
        for f in fs.values():
            f()
    for _ in range(a.iters):
        for k, f in fs.items():
            t = time.perf_counter()
            f()
            ts[k].append(time.perf_counter() - t)
    res = {k: float(np.median(v) * 1000) for k, v in ts.items()}
    q = mp.get_context("spawn").Queue()
    n = a.iters
    one = mp.get_context("spawn").Process(target=_graph_loop, args=(a.model, a.size, n, q))
    one.start()
    one.join()
    t1 = q.get()
    ps = [mp.get_context("spawn").Process(target=_graph_loop, args=(a.model, a.size, n, q))
          for _ in range(2)]
    for pr in ps:
        pr.start()
    for pr in ps:
        pr.join()
    t2 = [q.get(), q.get()]
    out = {"model": a.model, "size": a.size, "iters": a.iters, "p50_ms": res,
           "one_process_ms_per_inference": t1 * 1000,
           "two_processes_ms_per_inference": [t * 1000 for t in t2],
           "two_process_throughput_x": 2 * t1 / max(t2),
           "when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    write_json_atomic(a.out, out)
    for k, v in res.items():
        print(f"{k:22s} p50 {v:.3f} ms")
    print(f"two processes: throughput x{out['two_process_throughput_x']:.2f} of one")
    return 0


if __name__ == "__main__":
    sys.exit(main())
