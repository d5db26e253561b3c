"""DDP on CPU: two processes with the gloo backend train one run folder (rank 0 writes)."""

from __future__ import annotations

import json
import os
import socket
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp

from lumenseg.training import load_model


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, world: int, port: int, overrides: list[str], out: str) -> None:
    os.environ.update(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(world),
                      MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    from lumenseg.training import train
    from tests.helpers.config import compose

    cfg = compose("train", *overrides)
    res = train(cfg)
    Path(out, f"rank{rank}.json").write_text(json.dumps(res))


@pytest.mark.slow
def test_ddp_two_processes_gloo(toy_root, tmp_path) -> None:
    runs = tmp_path / "runs"
    overrides = [f"data.root={toy_root}", f"runs_dir={runs}", "name=ddp", "data.image_size=32",
                 "model.filters=[4,8]", "data.workers=0", "train.batch_size=4",
                 "train.progress=false", "train.max_epochs=2", "device=cpu"]
    # fork: the children reuse the imported torch (spawn would re-import it, ~10 s on 2 cores)
    mp.start_processes(_worker, args=(2, _free_port(), overrides, str(tmp_path)), nprocs=2,
                       join=True, start_method="fork")
    r0 = json.loads((tmp_path / "rank0.json").read_text())
    r1 = json.loads((tmp_path / "rank1.json").read_text())
    assert r0 == r1  # validation is reduced over ranks: both see the same numbers
    assert r0["epochs"] == 2 and r0["skipped"] is False
    run = runs / "ddp" / "sf" / "final"
    assert run == Path(r0["run_dir"])
    assert sorted(p.name for p in run.iterdir() if p.name != ".lock") == [  # .lock: deploy.plumbing.runlock
        "checkpoint_best.pt", "checkpoint_final.pt", "checkpoint_latest.pt", "config.yaml",
        "curves.png", "metrics.csv"]
    model, meta = load_model(run)
    assert meta["world_size"] == 2
    assert not any(k.startswith("module.") for k in model.state_dict())
    assert len((run / "metrics.csv").read_text().strip().splitlines()) == 3
