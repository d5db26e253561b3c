"""train.amp / train.channels_last = auto | true | false: the choice, the FP32 Conv3d guard, and
a toy model trained in bf16 reaching the FP32 run's val DSC."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import torch

import lumenseg.training.precision as precision
from lumenseg.models import build_model
from lumenseg.training import train
from lumenseg.training.precision import (
    FP32Conv3d,
    Precision,
    autocast,
    prepare_model,
    resolve_precision,
)
from tests.helpers.data import make_toy_dataset

# bf16 rounds every convolution to 8 mantissa bits; on this toy task the two runs' best val DSC
# differ by ~0.01. 0.05 is the stated tolerance (a broken bf16 path lands far below: ~0.3).
BF16_DSC_TOLERANCE = 0.05


@pytest.fixture()
def flags(monkeypatch):
    """flags({...}) fakes the CPU's /proc/cpuinfo flags."""
    def set_flags(fs: set[str]) -> None:
        monkeypatch.setattr(precision, "cpu_flags", lambda: frozenset(fs))
    return set_flags


def test_auto_follows_the_cpu_flags(flags) -> None:
    flags({"avx512f", "amx_bf16", "avx512_bf16"})
    p = resolve_precision("cpu", "auto", "auto")
    assert p.amp and p.channels_last and "amx_bf16" in p.describe()
    flags({"avx2", "avx512f"})
    p = resolve_precision("cpu", "auto", "auto")
    assert not p.amp and not p.channels_last and "no AVX512-BF16/AMX" in p.describe()
    # explicit values win over the CPU; bools from Hydra overrides are accepted
    p = resolve_precision("cpu", True, "false")
    assert p.amp and not p.channels_last
    assert resolve_precision("cuda", "auto", "auto").amp


def test_bad_value_names_the_key() -> None:
    with pytest.raises(ValueError, match=r"train\.amp = 'fast'.*auto, true or false"):
        resolve_precision("cpu", "fast", "auto")


def test_prepare_keeps_parameters_and_runs_conv3d_in_fp32() -> None:
    torch.manual_seed(0)
    m = build_model("mf", filters=[4, 8])
    m.extra = torch.nn.Conv3d(3, 4, 3)  # a plain Conv3d is kept in FP32 under CPU bf16
    before = {k: v.clone() for k, v in m.state_dict().items()}
    prepare_model(m, Precision("cpu", amp=True, channels_last=True, reason="test"))
    assert isinstance(m.extra, FP32Conv3d)
    assert not isinstance(m.stem[0], FP32Conv3d)  # the MF stem runs as a 2-D conv, in bf16
    after = m.state_dict()
    assert after.keys() == before.keys()
    assert all(torch.equal(after[k], before[k]) for k in before)
    convs = [p for p in m.parameters() if p.dim() == 4 and p.shape[-1] > 1]
    assert convs and all(p.is_contiguous(memory_format=torch.channels_last)
                         and not p.is_contiguous() for p in convs)
    seen = {}
    m.stem[0].register_forward_hook(lambda mod, i, o: seen.update(dtype=o.dtype))
    with autocast(torch.device("cpu"), True):
        y = m(torch.rand(2, 3, 3, 16, 16))
    assert seen["dtype"] == torch.bfloat16 and y.shape == (2, 1, 16, 16)
    y.float().sum().backward()  # backward through the bf16 stem works (a bf16 Conv3d crashed)
    with autocast(torch.device("cpu"), True):
        z = m.extra(torch.rand(1, 3, 4, 8, 8))
    assert z.dtype == torch.float32
    assert all(p.dtype == torch.float32 for p in m.parameters())


def _best(run_dir: str) -> float:
    rows = list(csv.DictReader((Path(run_dir) / "metrics.csv").open()))
    return max(float(r["val_dsc"]) for r in rows)


@pytest.mark.slow
def test_bf16_reaches_the_fp32_val_dsc(compose_train, tmp_path, capsys) -> None:
    root = make_toy_dataset(tmp_path / "ds", n_cases=6, n_frames=10, size=(32, 32), seed=3)
    common = [f"data.root={root}", "model=mf", "name=prec", "data.image_size=32",
              "model.filters=[8,16]", "data.workers=0", "train.batch_size=4",
              "train.progress=false", "train.max_epochs=6", "train.lr=3e-3", "threads=1"]
    fp32 = train(compose_train(*common, f"runs_dir={tmp_path / 'fp32'}", "train.amp=false",
                               "train.channels_last=false"))
    log_fp32 = capsys.readouterr().out
    bf16 = train(compose_train(*common, f"runs_dir={tmp_path / 'bf16'}", "train.amp=true",
                               "train.channels_last=true"))
    log_bf16 = capsys.readouterr().out
    assert "fp32 on cpu" in log_fp32 and "bf16 autocast + channels_last on cpu" in log_bf16
    a, b = _best(fp32["run_dir"]), _best(bf16["run_dir"])
    assert a > 0.8, a
    print(f"best val DSC fp32 {a:.4f} bf16 {b:.4f}")
    assert b >= a - BF16_DSC_TOLERANCE, (a, b)
    # checkpoints stay plain contiguous FP32 state dicts
    ck = torch.load(Path(bf16["run_dir"]) / "checkpoint_final.pt", weights_only=True)
    assert all(v.dtype in (torch.float32, torch.int64) and v.is_contiguous()
               for v in ck["model"].values())
