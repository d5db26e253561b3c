"""Shared model tester for SF, MF and ensemble: shapes, backward, stride error, parameter counts."""

from __future__ import annotations

import pytest
import torch

from lumenseg.models import MF_STEMS, build_model, count_parameters

CASES = [("sf", "conv3d"), ("mf", "conv3d"), ("mf", "stack"), ("ensemble", "conv3d")]


@pytest.mark.parametrize("kind,stem", CASES)
def test_shape_backward_and_stride(kind: str, stem: str) -> None:
    torch.manual_seed(0)
    m = build_model(kind, filters=(4, 8), mf_stem=stem)
    assert m.stride == 4
    x = torch.rand(2, 3, 3, 16, 24, requires_grad=True)
    y = m(x)
    assert y.shape == (2, 1, 16, 24)
    y.mean().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all()
    grads = [p.grad for p in m.parameters()]
    assert all(g is not None for g in grads)
    with pytest.raises(ValueError, match=r"not divisible by the network stride 4.*H=18 -> 20"):
        m(torch.rand(1, 3, 3, 18, 24))
    with pytest.raises(ValueError, match=r"window \[N, T=3, 3, H, W\]"):
        m(torch.rand(1, 3, 16, 24))


@pytest.mark.parametrize("kind,stem", CASES)
def test_parameter_counts_default_filters(kind: str, stem: str) -> None:
    n = count_parameters(build_model(kind, filters=(16, 32, 48, 64), mf_stem=stem))
    # Authors' branches: about 0.44-0.6 M. Ours: SF 434,801; MF 437,921 (conv3d) / 435,761 (stack).
    lo, hi = (0.40e6, 0.65e6) if kind != "ensemble" else (0.80e6, 1.3e6)
    assert lo < n < hi, n
    if kind == "sf":
        assert n == 434_801


def test_default_stride_is_16() -> None:
    assert build_model("sf").stride == 16
    build_model("mf")(torch.rand(1, 3, 3, 32, 48))  # 32 and 48 are multiples of 16


def test_mf_uses_past_frames_sf_does_not() -> None:
    torch.manual_seed(0)
    x = torch.rand(1, 3, 3, 16, 16)
    x2 = x.clone()
    x2[:, 0] = torch.rand(1, 3, 16, 16)  # change I(t-2) only
    for stem in MF_STEMS:
        mf = build_model("mf", filters=(4, 8), mf_stem=stem).eval()
        assert not torch.allclose(mf(x), mf(x2)), stem
    sf = build_model("sf", filters=(4, 8)).eval()
    assert torch.equal(sf(x), sf(x2))
    x3 = x.clone()
    x3[:, -1] = torch.rand(1, 3, 16, 16)  # change I(t): SF must react
    assert not torch.allclose(sf(x), sf(x3))


def test_ensemble_is_mean_of_member_logits() -> None:
    torch.manual_seed(0)
    ens = build_model("ensemble", filters=(4, 8)).eval()
    x = torch.rand(2, 3, 3, 16, 16)
    torch.testing.assert_close(ens(x), 0.5 * (ens.sf(x) + ens.mf(x)))


def test_bad_kind_and_stem() -> None:
    with pytest.raises(ValueError, match="model.kind"):
        build_model("xx")
    with pytest.raises(ValueError, match="model.mf_stem"):
        build_model("mf", mf_stem="lstm")


def test_temporal_stem_is_the_papers_conv3d() -> None:
    """The MF stem, computed in 2-D over the stacked frames, equals Conv3d(3x3x3) + BatchNorm3d
    on the same weights, and a state dict of the Conv3d form loads unchanged."""
    from torch import nn

    torch.manual_seed(0)
    mf = build_model("mf", filters=(4, 8)).eval()
    conv3 = nn.Conv3d(3, 16, (3, 3, 3), padding=(0, 1, 1), bias=False)
    bn3 = nn.BatchNorm3d(16).eval()
    with torch.no_grad():
        bn3.running_mean.uniform_(-0.5, 0.5)
        bn3.running_var.uniform_(0.5, 2.0)
        bn3.weight.uniform_(0.5, 1.5)
    old = {"0.weight": conv3.weight, **{f"1.{k}": v for k, v in bn3.state_dict().items()}}
    mf.stem.load_state_dict(old)  # keys and shapes of the Conv3d + BatchNorm3d stem
    x = torch.rand(2, 3, 3, 16, 16)  # [N, T, 3, H, W]
    with torch.no_grad():
        ref = torch.relu(bn3(conv3(x.transpose(1, 2)))).squeeze(2)
        got = mf.stem(x.transpose(1, 2))
    assert got.shape == ref.shape == (2, 16, 16, 16)
    assert torch.allclose(got, ref, atol=1e-5)
    with pytest.raises(ValueError, match="T = 3 frames"):
        mf.stem[0](torch.rand(1, 3, 2, 8, 8))


def test_upsample_backward_sums_each_block_like_torchs() -> None:
    """resunet.Upsample2x: the forward is nn.Upsample's, the pooled backward gives the same
    gradient (bit for bit, float and bf16, channels_last kept); eval is the plain op."""
    from lumenseg.models.resunet import Upsample2x

    up = Upsample2x().train()
    ref = torch.nn.Upsample(scale_factor=2, mode="nearest")
    for dtype in (torch.float32, torch.bfloat16):
        torch.manual_seed(0)
        x = torch.randn(2, 5, 6, 7, dtype=dtype).to(memory_format=torch.channels_last)
        g = torch.randn(2, 5, 12, 14, dtype=dtype)
        xa = x.clone().requires_grad_(True)
        xb = x.clone().requires_grad_(True)
        ya, yb = up(xa), ref(xb)
        assert torch.equal(ya, yb)
        ya.backward(g)
        yb.backward(g)
        assert torch.equal(xa.grad, xb.grad), dtype
        assert xa.grad.is_contiguous(memory_format=torch.channels_last)
    assert torch.equal(up.eval()(x), ref(x))
