"""Mask agreement of the ego-lane regressor: IoU of its predicted masks and their SDF targets."""

from __future__ import annotations

__all__ = ["mask_iou"]


def mask_iou(logits, sdf, threshold: float = 0.5) -> float:
    """IoU of a regressor mask and its SDF target, both thresholded: logits (B, 1, s, s) tensor with
    sigmoid > ``threshold`` against sdf (B, s, s) in [0, 1] > ``threshold`` (1 on the centre line,
    falling off over 20 px); pooled over the batch (NaN when both are empty)."""
    pred = logits.detach().float().sigmoid().squeeze(1) > threshold
    true = sdf.float() > threshold
    union = (pred | true).sum().item()
    return float("nan") if union == 0 else (pred & true).sum().item() / union
