"""Training speed of each stage of a planned training, for the plan's time estimate."""

from __future__ import annotations

import itertools
import time

from algt.paper.plan import Training

__all__ = ["measure_step_rates"]


def measure_step_rates(training: Training, steps: int = 5, device=None) -> dict[str, float]:
    """Steps/s of each stage of ``training`` on ``device`` (default: ``train.device``): the engine's
    training step (:func:`algt.engine.train_steps`: forward, loss, backward, clipping, AdamW, under
    the config's autocast) with the stage rule (:func:`algt.engine.enter_stage`), on random inputs
    of the config's batch size and view; one warm-up step first. Pretrained weights are not loaded
    (they do not change the speed)."""
    import torch  # here: the plan (algt paper-tables --dry-run) needs no torch

    from algt import models
    from algt.data.view import view_side
    from algt.device import select_device
    from algt.engine import enter_stage, train_steps
    from algt.training import build_training

    cfg = training.config
    cfg = {**cfg, "model": {**cfg["model"], "pretrained": False, "weights_path": None}}
    device = torch.device(device) if device is not None else select_device(cfg["train"]["device"])
    model, optimizer, scheduler = build_training(cfg, device)
    batch = int(cfg["data"]["batch_size"])
    side = view_side(512, cfg["model"]["input_crop"], cfg["model"]["input_size"])
    n_cp = models.num_control_points(dict(cfg["model"]))
    g = torch.Generator().manual_seed(0)
    images = torch.rand(batch, 3, side, side, generator=g)
    targets = [{"points": torch.rand(2, n_cp, 2, generator=g), "sdf_context": torch.rand(side, side, generator=g),
                "sdf_ego_context": torch.rand(side, side, generator=g)} for _ in range(batch)]
    batches = itertools.repeat((images, targets))
    tcfg = cfg["train"]
    rates = {}
    for stage in cfg["stages"]:
        criterion = enter_stage(model, cfg, stage)

        def run(n: int) -> None:
            train_steps(model, criterion, batches, optimizer, scheduler, device, first_step=0, num_steps=n,
                        amp=tcfg["amp"], grad_clip=float(tcfg["grad_clip"]))

        run(1)  # warm-up
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        start = time.perf_counter()
        run(steps)
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        rates[stage["name"]] = steps / (time.perf_counter() - start)
    return rates
