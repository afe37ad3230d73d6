"""The torch device of a run: one rule for training, prediction, mapping and the benches."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch

__all__ = ["DEVICE_CHOICES", "AMP_CHOICES", "amp_available", "select_device"]

DEVICE_CHOICES = ("auto", "cpu", "cuda")
AMP_CHOICES = ("none", "bf16", "fp16")  # autocast precisions (algt.engine.autocast); fp16 on CUDA only


def amp_available(amp: str, device: torch.device) -> bool:
    """Whether autocast precision ``amp`` (one of AMP_CHOICES) can run on ``device``: fp16 needs CUDA."""
    return amp in AMP_CHOICES and (amp != "fp16" or device.type == "cuda")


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
