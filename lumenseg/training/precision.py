"""Which arithmetic a torch run uses: bf16 autocast and channels_last, decided once per run.

``train.amp`` / ``train.channels_last`` (and ``evaluate.amp``) take ``auto | true | false``:

- ``auto``: on CUDA, bf16 autocast + channels_last; on a CPU that has native bf16 instructions
  (AVX512-BF16 or AMX-BF16 in /proc/cpuinfo, and oneDNN available), the same on the CPU;
  FP32 and the default memory format elsewhere (there bf16 is emulated and slower than FP32).
- ``true`` / ``false``: force it on / off on any device (bf16 on a CPU without the instructions
  works, just slowly).

Parameters, optimizer state and checkpoints stay FP32 whatever is chosen: autocast only changes
the dtype of the matmuls/convolutions inside the forward pass (no loss scaling is needed for
bf16), and checkpoints store contiguous FP32 state dicts.
"""

from __future__ import annotations

import contextlib
import functools
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

CPU_BF16_FLAGS = ("avx512_bf16", "amx_bf16")
CHOICES = ("auto", "true", "false")


@functools.lru_cache(maxsize=1)
def cpu_flags() -> frozenset[str]:
    """The CPU feature flags of /proc/cpuinfo (empty where there is none, e.g. macOS)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return frozenset()
    for line in text.splitlines():
        if line.startswith("flags"):
            return frozenset(line.split(":", 1)[1].split())
    return frozenset()


def cpu_has_bf16() -> bool:
    """True when the CPU runs bf16 natively (AVX512-BF16 or AMX-BF16) and oneDNN is available."""
    if not torch.backends.mkldnn.is_available():
        return False
    flags = cpu_flags()
    if flags:
        return any(f in flags for f in CPU_BF16_FLAGS)
    probe = getattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", None)
    try:
        return bool(probe()) if probe is not None else False
    except RuntimeError:
        return False


def _choice(value: object, key: str) -> str:
    s = str(value).strip().lower()
    if s in ("1", "on", "yes"):
        s = "true"
    if s in ("0", "off", "no", "none"):
        s = "false"
    if s not in CHOICES:
        raise ValueError(f"{key} = {value!r}: expected auto, true or false")
    return s


@dataclass(frozen=True)
class Precision:
    """The resolved choice: ``amp`` (bf16 autocast), ``channels_last``, and why (for the log)."""

    device_type: str
    amp: bool
    channels_last: bool
    reason: str

    def describe(self) -> str:
        """One log line, e.g. 'bf16 autocast + channels_last (auto: CPU has amx_bf16)'."""
        what = ("bf16 autocast" if self.amp else "fp32") + (" + channels_last"
                                                            if self.channels_last else "")
        return f"{what} on {self.device_type} ({self.reason})"


def resolve_precision(device: torch.device | str, amp: object = "auto",
                      channels_last: object = "auto", key: str = "train") -> Precision:
    """Resolve ``amp`` / ``channels_last`` (auto | true | false) for ``device``."""
    dev = torch.device(device) if not isinstance(device, torch.device) else device
    a, c = _choice(amp, f"{key}.amp"), _choice(channels_last, f"{key}.channels_last")
    if dev.type == "cuda":
        native, why = True, "CUDA"
    elif dev.type == "cpu":
        native = cpu_has_bf16()
        found = sorted(f for f in CPU_BF16_FLAGS if f in cpu_flags())
        why = (f"CPU has {', '.join(found) or 'bf16 (oneDNN)'}" if native
               else "CPU has no AVX512-BF16/AMX")
    else:
        native, why = False, f"device {dev.type}"
    use_amp = native if a == "auto" else a == "true"
    use_cl = native if c == "auto" else c == "true"
    reason = "; ".join(
        f"{name}={v}" + (f": {why}" if v == "auto" else "")
        for name, v in (("amp", a), ("channels_last", c)))
    return Precision(dev.type, use_amp, use_cl, reason)


def autocast(device: torch.device, amp: bool):
    """bf16 autocast on ``device`` (CUDA or CPU) when ``amp``; a no-op context otherwise."""
    if amp and device.type in ("cuda", "cpu"):
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def to_channels_last(model: nn.Module) -> nn.Module:
    """Put every 4-D parameter/buffer (2-D conv weights) in channels_last, in place; 5-D Conv3d
    weights keep their layout (torch's ``model.to(memory_format=...)`` refuses mixed ranks)."""
    with torch.no_grad():
        for t in list(model.parameters()) + list(model.buffers()):
            if t.dim() == 4:
                t.data = t.data.contiguous(memory_format=torch.channels_last)
    return model


def input_channels_last(x: torch.Tensor, channels_last: bool) -> torch.Tensor:
    """A 4-D batch in channels_last when asked (5-D windows are left alone; the model's first
    2-D convolution then produces channels_last activations from its channels_last weights)."""
    if channels_last and x.dim() == 4:
        return x.contiguous(memory_format=torch.channels_last)
    return x


class FP32Conv3d(nn.Conv3d):
    """A Conv3d that runs in FP32 inside a bf16 autocast region (same parameters, same state
    dict). torch 2.14's CPU bf16 Conv3d backward corrupts the heap (glibc 'double free' abort
    at 128 px, batch 8); the MF stem is 1.3 kMAC per pixel, so FP32 there costs nothing."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        with torch.autocast(device_type=x.device.type, enabled=False):
            return super().forward(x.float())


def _channels_last_input(module: nn.Module, args: tuple):
    """Forward pre-hook: a 4-D conv input in channels_last (upsample/cat outputs are not)."""
    x = args[0] if args else None
    if isinstance(x, torch.Tensor) and x.dim() == 4 and not x.is_contiguous(
            memory_format=torch.channels_last):
        return (x.contiguous(memory_format=torch.channels_last), *args[1:])
    return None


def prepare_model(model: nn.Module, prec: Precision) -> nn.Module:
    """Apply ``prec`` to ``model`` in place: channels_last weights and conv inputs (a pre-hook
    on every Conv2d: without it the convolutions after upsample + concatenation ran in NCHW,
    SF training was 22 % slower), and on a CPU with bf16 autocast every Conv3d kept in FP32
    (see :class:`FP32Conv3d`). Parameters and state dict are unchanged."""
    if prec.channels_last:
        to_channels_last(model)
        for m in model.modules():
            if isinstance(m, nn.Conv2d) and not getattr(m, "_lumenseg_cl_hook", False):
                m.register_forward_pre_hook(_channels_last_input)
                m._lumenseg_cl_hook = True
    if prec.amp and prec.device_type == "cpu":
        for m in model.modules():
            if type(m) is nn.Conv3d:
                m.__class__ = FP32Conv3d
    return model


def fp32_state_dict(model: nn.Module) -> dict[str, torch.Tensor]:
    """The model's state dict as contiguous tensors (what checkpoints store)."""
    return {k: v.contiguous() for k, v in model.state_dict().items()}
