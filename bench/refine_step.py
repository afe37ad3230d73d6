"""Cost of the point refinement: one training step of the demo model with and without ``model.refine_points``.

A step is the engine's (:func:`algt.engine.train_steps`: forward, criterion with the Hungarian
matching, backward, clipping, fused AdamW) on a random batch in the model's view, the model and
optimizer built as ``algt train`` builds them (channels-last as the demo trains). The two models alternate
within one process so that the machine's load affects both alike; prints ms per step (median over
the repeats) and the ratio.

  .venv/bin/python bench/refine_step.py [--config configs/demo.yaml] [--threads 2] [--batch 8]
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time

import torch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default="configs/demo.yaml")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from algt.config import load_config
    from algt.data.view import view_side
    from algt.engine import enter_stage, train_steps
    from algt.models import num_control_points
    from algt.training import build_training

    runs = {}
    for refine in (False, True):
        cfg = load_config(args.config, [f"model.refine_points={str(refine).lower()}", "model.pretrained=false",
                                        f"data.batch_size={args.batch}"])
        model, optimizer, scheduler = build_training(cfg, torch.device("cpu"))
        criterion = enter_stage(model, cfg, cfg["stages"][-1])
        m = cfg["model"]
        side, n_cp = view_side(512, m["input_crop"], m["input_size"]), num_control_points(m)
        g = torch.Generator().manual_seed(0)
        images = torch.rand(args.batch, 3, side, side, generator=g)
        targets = [{"points": torch.rand(2, n_cp, 2, generator=g), "sdf_context": torch.rand(side, side, generator=g),
                    "sdf_ego_context": torch.rand(side, side, generator=g)} for _ in range(args.batch)]
        runs["refine" if refine else "plain"] = (model, criterion, optimizer, scheduler,
                                                 itertools.repeat((images, targets)), float(cfg["train"]["grad_clip"]))

    def steps(model, criterion, optimizer, scheduler, batches, clip, n: int) -> None:
        train_steps(model, criterion, batches, optimizer, scheduler, torch.device("cpu"), first_step=0,
                    num_steps=n, grad_clip=clip)

    times: dict[str, list[float]] = {name: [] for name in runs}
    for run in runs.values():  # warm-up
        steps(*run, 2)
    for _ in range(args.repeats):
        for name, run in runs.items():
            t0 = time.perf_counter()
            steps(*run, args.steps)
            times[name].append((time.perf_counter() - t0) / args.steps * 1000)
    plain, refine = statistics.median(times["plain"]), statistics.median(times["refine"])
    extra = sum(p.numel() for p in runs["refine"][0].refiner.parameters())
    print(f"batch {args.batch} at {side} px, {args.threads} thread(s); refiner {extra / 1e3:.1f} k parameters")
    print(f"plain  {plain:7.1f} ms/step")
    print(f"refine {refine:7.1f} ms/step  ({refine / plain:.2f}x)")


if __name__ == "__main__":
    main()
