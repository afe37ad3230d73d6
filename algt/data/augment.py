"""Context augmentation: train for the real input's missing context.

A real ROI crop comes without its surroundings: ``algt predict --image`` pads the 256 px ROI with
black into the 512 px context the model expects. :func:`drop_context` gives a training image the
same padding with probability ``data.augment.context_dropout``: everything of the model's view
outside the ROI set to 0. A model whose view is the ROI alone (``model.input_crop: 256``, the demo)
never sees the context, so there it changes nothing.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
import torch

from algt.graph import CONTEXT_SIZE, ROI_SIZE

__all__ = ["roi_box", "drop_context", "augment_context"]


def roi_box(side: int, input_crop: int | None) -> tuple[int, int]:
    """``(lo, hi)`` pixel bounds of the ROI in a model view of side ``side`` px made from the
    central ``input_crop`` px of the context (None: the whole 512 px context)."""
    crop = min(input_crop or CONTEXT_SIZE, CONTEXT_SIZE)
    half = side * min(ROI_SIZE / crop, 1.0) / 2
    return int(round(side / 2 - half)), int(round(side / 2 + half))


def drop_context(image: torch.Tensor, input_crop: int | None) -> torch.Tensor:
    """(3, s, s) view with every pixel outside the ROI set to 0 (black), as a padded ROI crop."""
    lo, hi = roi_box(image.shape[-1], input_crop)
    out = torch.zeros_like(image)
    out[..., lo:hi, lo:hi] = image[..., lo:hi, lo:hi]
    return out


def augment_context(image: torch.Tensor, view, cfg: Mapping, seed: int) -> torch.Tensor:
    """:func:`drop_context` with probability ``cfg["context_dropout"]`` (0 or absent: never), drawn
    from ``seed``; ``view`` = the model's ``(input_crop, input_size)``."""
    p = float(cfg.get("context_dropout", 0.0))
    if p <= 0 or np.random.default_rng([seed, 3]).random() >= p:
        return image
    return drop_context(image, view[0] if view else None)
