"""The model's view of a context crop: the central ``input_crop`` px, resized to ``input_size``.

The dataset makes its items in this view (cheap at a small model input) and the model applies it
to full context crops (:class:`algt.models.algt.ALGT`); an input already in the view passes
through unchanged, so both give the same images. ROI-normalised coordinates do not depend on it.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["View", "view_extent", "view_side", "model_view"]

View = tuple  # (input_crop, input_size) of the model; None values: no-op


def view_extent(side: int, input_crop: int | None) -> int:
    """Side (context px) of the central square of a context crop of side ``side`` the model sees."""
    return min(input_crop, side) if input_crop else side


def view_side(side: int, input_crop: int | None, input_size: int | None) -> int:
    """Side (px) of the model's view of a context crop of side ``side``."""
    return input_size or view_extent(side, input_crop)


def model_view(images: torch.Tensor, input_crop: int | None, input_size: int | None) -> torch.Tensor:
    """The model's view of context crops: (..., H, H) -> (..., s, s), s = :func:`view_side`.

    The central ``input_crop`` x ``input_crop`` px (the context's centre is the ROI's: 256 keeps
    exactly the ROI), then resized to ``input_size`` (bilinear, antialiased). Works on images
    (B, 3, H, H) or (3, H, H) and on masks (B, 1, H, H) or (H, H); an input whose side is already
    the view's is returned as is. ROI-normalised coordinates do not depend on the view.
    """
    side = images.shape[-1]
    target = view_side(side, input_crop, input_size)
    if side == target:
        return images
    if input_crop and side > input_crop:
        lo = (side - input_crop) // 2
        images = images[..., lo:lo + input_crop, lo:lo + input_crop]
    if images.shape[-1] != target:
        shape = images.shape
        flat = images.reshape(-1, 1, *shape[-2:]) if images.dim() != 4 else images
        flat = F.interpolate(flat, size=(target, target), mode="bilinear", align_corners=False, antialias=True)
        images = flat.reshape(*shape[:-2], target, target)
    return images
