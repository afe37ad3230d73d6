"""Cost of the point refinement: one training step of the demo model with and without ``model.refine_points``.

A step is forward, criterion (Hungarian matching included), backward and a fused AdamW step on a
random batch in the model's view, channels-last as the demo trains. The two models alternate
within one process so that the machine's load affects both alike; prints ms per step (median over
the repeats) and the ratio.

  .venv/bin/python bench/refine_step.py [--config configs/demo.yaml] [--threads 2] [--batch 8]
"""

from __future__ import annotations

import argparse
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
    from algt.models import build_criterion, build_model, num_control_points

    cfg = load_config(args.config)
    side = cfg["model"]["input_size"] or 512
    n_cp = num_control_points(cfg["model"])
    torch.manual_seed(0)
    images = torch.rand(args.batch, 3, side, side).contiguous(memory_format=torch.channels_last)
    targets = [{"points": torch.rand(2, n_cp, 2), "sdf_context": torch.rand(side, side),
                "sdf_ego_context": torch.rand(side, side)} for _ in range(args.batch)]
    runs = {}
    for refine in (False, True):
        model = build_model({**cfg["model"], "refine_points": refine}).train().to(memory_format=torch.channels_last)
        optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-4, fused=True)
        runs["refine" if refine else "plain"] = (model, build_criterion(cfg["loss"]), optimizer)

    def step(model, criterion, optimizer) -> None:
        losses = criterion(model(images), targets)
        losses["loss"].backward()
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)

    times: dict[str, list[float]] = {name: [] for name in runs}
    for name, run in runs.items():  # warm-up
        for _ in range(2):
            step(*run)
    for _ in range(args.repeats):
        for name, run in runs.items():
            t0 = time.perf_counter()
            for _ in range(args.steps):
                step(*run)
            times[name].append((time.perf_counter() - t0) / args.steps * 1000)
    plain, refine = statistics.median(times["plain"]), statistics.median(times["refine"])
    extra = sum(p.numel() for p in runs["refine"][0].refiner.parameters())
    print(f"batch {args.batch} at {side} px, {args.threads} thread(s); refiner {extra / 1e3:.1f} k parameters")
    print(f"plain  {plain:7.1f} ms/step")
    print(f"refine {refine:7.1f} ms/step  ({refine / plain:.2f}x)")


if __name__ == "__main__":
    main()
