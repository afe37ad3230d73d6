"""CPU-scale faithful check of the paper's model path (configs/paper/default.yaml), at reduced width
and input size on generated data: stage 1 trains the stacked PSPNet ego-lane regressor on its two
SDF masks, stage 2 the path predictor with the regressor frozen, its features F1 fused with a
ResNet's F2. Both must learn: the regressor's mask IoU and the path metrics end well above those
of the same model untrained (the same initial weights)."""

from __future__ import annotations

from pathlib import Path

import torch

from algt import models
from algt.config import load_config
from algt.data.dataset import SampleDirDataset, collate_fn
from algt.engine import evaluate
from algt.training import fit
from algt.metrics.masks import mask_iou
from algt.graph.representation import Representation
from helpers_engine import write_samples

DEFAULT = Path(__file__).resolve().parents[1] / "configs" / "paper" / "default.yaml"
REDUCED = [  # the paper's architecture and schedule shape, smaller
    "model.backbone=pspnet-r18+resnet18", "model.pretrained=false", "model.input_size=64", "model.fusion_dim=32",
    "model.hidden_dim=32", "model.enc_layers=1", "model.dec_layers=1", "model.nheads=2",
    "model.dim_feedforward=64", "model.num_queries=4", "model.points=8",
    "data.batch_size=3", "data.num_workers=0", "data.augment.enabled=false", "data.cache=true", "train.amp=none", "train.threads=1",
    "train.lr=2e-3", "train.backbone_lr=2e-3", "train.warmup_steps=10", "train.grad_clip=1.0",
    "train.val_every=0", "train.ckpt_every=0", "train.log_every=10", "loss.alpha=50.0",
]
STEPS = (STEPS_REGRESSOR, STEPS_PATHS) = (40, 80)


def _scores(model, cfg, sample_dir):
    m = cfg["model"]
    dataset = SampleDirDataset(sample_dir, Representation.from_config(m), view=(m["input_crop"], m["input_size"]))
    loader = torch.utils.data.DataLoader(dataset, batch_size=3, collate_fn=collate_fn)
    model.eval()
    ious = []
    with torch.no_grad():
        for images, targets in loader:
            masks = model.forward_masks(images)
            for key, target in (("context_mask", "sdf_context"), ("ego_mask", "sdf_ego_context")):
                ious.append(mask_iou(masks[key], torch.stack([t[target] for t in targets])))
    postprocess = models.build_postprocess(cfg)
    pooled = evaluate(model, postprocess, loader, torch.device("cpu"))["metrics"]["all"]
    return sum(ious) / len(ious), pooled


def test_the_paper_model_path_learns_at_cpu_scale(tmp_path):
    write_samples(tmp_path / "samples", 6)
    cfg = load_config(DEFAULT, REDUCED + [
        f"data.train_dir={tmp_path / 'samples'}", "data.val_dir=null",
        f"stages=[{{name: regressor, steps: {STEPS_REGRESSOR}, losses: {{alpha: 0.0, beta: 0.0}}}}, "
        f"{{name: paths, steps: {STEPS_PATHS}, freeze_regressor: true, losses: {{mask_weight: 0.0}}}}]"])
    assert cfg["model"]["dropout"] == 0.1 and cfg["loss"]["mask_weight"] == 1.0  # the paper's, kept
    torch.manual_seed(int(cfg["seed"]))
    untrained = models.build_model(dict(cfg["model"]))  # fit's initial weights (same seed)
    iou0, metrics0 = _scores(untrained, cfg, tmp_path / "samples")
    trained = fit(cfg, tmp_path / "run", progress=False)
    iou1, metrics1 = _scores(trained, cfg, tmp_path / "samples")
    print(f"mask IoU {iou0:.3f} -> {iou1:.3f}; untrained {metrics0}; trained {metrics1}")
    # measured (this seed, one thread): mask IoU 0.015 -> 0.46; APLS 0 -> 0.57, GEO recall 0.09 -> 0.78,
    # Graph IoU 0.07 -> 0.40 (the thresholded SDF masks are thin bands at 64 px: IoU 0.46 is a good fit)
    assert iou1 > 0.3 and iou1 > iou0 + 0.25
    assert metrics1["apls"] > 0.4 and metrics1["apls"] > metrics0["apls"] + 0.35
    assert metrics1["geo_recall"] > metrics0["geo_recall"] + 0.4
    assert metrics1["iou"] > metrics0["iou"] + 0.2
