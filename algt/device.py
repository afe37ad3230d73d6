"""The torch device of a run: one rule for training, prediction, mapping and the benches."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch

__all__ = ["DEVICE_CHOICES", "AMP_CHOICES", "AMP_MODES", "amp_available", "native_bf16", "resolve_amp", "select_device"]

DEVICE_CHOICES = ("auto", "cpu", "cuda")
AMP_CHOICES = ("none", "bf16", "fp16")  # autocast precisions (algt.engine.autocast); fp16 on CUDA only
AMP_MODES = ("auto",) + AMP_CHOICES  # what a command may ask for: auto is resolved by resolve_amp


def amp_available(amp: str, device: torch.device) -> bool:
    """Whether autocast precision ``amp`` (one of AMP_CHOICES) can run on ``device``: fp16 needs CUDA."""
    return amp in AMP_CHOICES and (amp != "fp16" or device.type == "cuda")


def native_bf16(device: torch.device, cpu_flags: str | None = None) -> bool:
    """Whether ``device`` runs bf16 matrix products natively (faster than float32): a CUDA device
    that supports bf16, or a CPU whose flags (``/proc/cpuinfo``, or ``cpu_flags``) list AVX-512 BF16
    or AMX-BF16. Elsewhere bf16 autocast is emulated and slower than float32."""
    if device.type == "cuda":
        import torch

        return bool(torch.cuda.is_bf16_supported())
    if device.type != "cpu":
        return False
    if cpu_flags is None:
        try:
            with open("/proc/cpuinfo") as f:
                cpu_flags = f.read()
        except OSError:  # not Linux: no way to tell, float32 is the safe choice
            return False
    return any(flag in cpu_flags.split() for flag in ("avx512_bf16", "amx_bf16"))


def resolve_amp(choice: str, device: torch.device) -> str:
    """The autocast precision ``choice`` stands for on ``device``: ``auto`` is bf16 where the device
    runs it natively (:func:`native_bf16`), else none (float32); any other choice is itself."""
    if choice == "auto":
        return "bf16" if native_bf16(device) else "none"
    return choice


def select_device(choice: str = "auto", index: int = 0) -> torch.device:
    """``auto``: CUDA device ``index`` when a GPU is present, else the CPU; ``cpu``; ``cuda``
    (a ValueError when no GPU is present). ``index``: the GPU of this process (torchrun's local rank)."""
    import torch  # here, not at the top: the commands' parsers take DEVICE_CHOICES without loading torch

    if choice not in DEVICE_CHOICES:
        raise ValueError(f"unknown device {choice!r}; choose one of {', '.join(DEVICE_CHOICES)}")
    if choice == "cuda" and not torch.cuda.is_available():
        raise ValueError("device cuda was asked for, but no CUDA device is available")
    if choice == "cpu" or not torch.cuda.is_available():
        return torch.device("cpu")
    return torch.device("cuda", index)
