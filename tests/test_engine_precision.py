"""The reduced-precision path (``train.amp=bf16``: CPU autocast, float32 master weights) against
float32, and the determinism of the training step.

Tolerances (a small demo-like model, random weights, random images in [0, 1]):

* forward under bf16 autocast: existence probabilities within 0.02 of float32's, control points
  within 2 ROI px (bf16 keeps 8 bits of mantissa: ~0.4 % relative per op);
* one training step: the bf16 loss within 2 % of the float32 loss, and the gradient of the
  parameters after the backbone (transformer, heads: one vector) at a cosine similarity >= 0.75
  with float32's (measured 0.80-0.98 per part). The backbone's gradient is not pinned: through
  the BatchNorm backward of an untrained network bf16's 8-bit mantissa leaves it nearly
  uncorrelated with float32's (cosine ~0.1; docs/performance.md), one reason ``train.amp`` stays
  ``none`` (the other: bf16 steps are slower on this CPU).

Both must differ from float32 by more than 0: a bf16 path that silently ran in float32 fails.
"""

from __future__ import annotations

import itertools

import pytest
import torch

from algt.config import load_config
from algt.engine import autocast, enter_stage, train_steps
from algt.training import build_training
from helpers_engine import TINY_MODEL

SIDE = 64  # the tiny model's view


def tiny(*extra: str) -> dict:
    return load_config(None, TINY_MODEL + ["model.mask_head=true", "model.anchors=border", "model.aux_loss=true",
                                           "model.refine_points=true", "train.channels_last=true",
                                           "train.lr=1e-3", "train.backbone_lr=1e-3", "train.warmup_steps=0",
                                           "train.grad_clip=1.0", *extra])


def batch(n: int = 2, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    images = torch.rand(n, 3, SIDE, SIDE, generator=g)
    targets = [{"points": torch.rand(2, 8, 2, generator=g), "sdf_context": torch.rand(SIDE, SIDE, generator=g),
                "sdf_ego_context": torch.rand(SIDE, SIDE, generator=g)} for _ in range(n)]
    return images, targets


def one_step(cfg: dict, amp: str):
    """(loss, gradient of the parameters after the backbone) of one engine training step from the
    config's initial weights."""
    model, optimizer, scheduler = build_training(cfg, torch.device("cpu"))
    criterion = enter_stage(model, cfg, cfg["stages"][0])
    logs = train_steps(model, criterion, itertools.repeat(batch()), optimizer, scheduler, torch.device("cpu"),
                       first_step=0, num_steps=1, amp=amp, grad_clip=1.0)
    grads = [p.grad.flatten() for name, p in model.named_parameters()
             if p.grad is not None and not name.startswith("backbone.")]
    return logs["loss"], torch.cat(grads)


def test_bf16_forward_matches_float32_within_tolerance():
    model, _, _ = build_training(tiny(), torch.device("cpu"))
    model.eval()
    images, _ = batch()
    with torch.inference_mode():
        full = model(images)
        with autocast(torch.device("cpu"), "bf16"):
            low = model(images)
    assert low["pred_points"].dtype == torch.bfloat16 or low["pred_logits"].dtype == torch.bfloat16
    scores = (full["pred_logits"].sigmoid() - low["pred_logits"].float().sigmoid()).abs().max()
    points_px = ((full["pred_points"] - low["pred_points"].float()).abs().max() * 256).item()
    assert 0 < scores <= 0.02
    assert 0 < points_px <= 2.0


def test_bf16_training_step_matches_float32_within_tolerance():
    cfg = tiny()
    loss32, grad32 = one_step(cfg, "none")
    loss16, grad16 = one_step(cfg, "bf16")
    assert loss16 != loss32
    assert abs(loss16 - loss32) <= 0.02 * abs(loss32)
    assert torch.nn.functional.cosine_similarity(grad16, grad32, dim=0) >= 0.75


@pytest.mark.parametrize("amp", ["none", "bf16"])
def test_training_steps_are_deterministic(amp):
    cfg = tiny()

    def run():
        model, optimizer, scheduler = build_training(cfg, torch.device("cpu"))
        criterion = enter_stage(model, cfg, cfg["stages"][0])
        batches = (batch(seed=s) for s in itertools.count())
        losses = []
        train_steps(model, criterion, batches, optimizer, scheduler, torch.device("cpu"), first_step=0,
                    num_steps=3, amp=amp, grad_clip=1.0, on_step=lambda s, logs: losses.append(logs["loss"]))
        return losses

    assert run() == run()


def test_channels_last_inference_matches_contiguous():
    """``load_predictor`` gives channels-last weights (faster CPU convolutions): the predictions are
    the contiguous model's up to float rounding (scores 1e-5, points 1e-3 ROI px)."""
    from algt.engine import predict_batch
    from algt.models import build_postprocess

    cfg = tiny("train.channels_last=false")
    model, _, _ = build_training(cfg, torch.device("cpu"))
    postprocess = build_postprocess(cfg)
    images = torch.rand(2, 3, 512, 512, generator=torch.Generator().manual_seed(1))
    plain = predict_batch(model, postprocess, images)
    model.to(memory_format=torch.channels_last)
    assert model.input_proj.weight.is_contiguous(memory_format=torch.channels_last)
    fast = predict_batch(model, postprocess, images)
    for a, b in zip(plain, fast):
        assert abs(a["scores"] - b["scores"]).max() <= 1e-5
        assert abs(a["points"] - b["points"]).max() <= 1e-3
