"""Time of one AdamW step over the demo model's trainable parameters: for-loop, foreach, fused.

The demo trains on a CPU, where PyTorch's default AdamW runs ~10 small ops per parameter tensor;
``algt.engine.build_optimizer`` uses the fused kernel. Prints ms per step (median of the repeats)
and the ratios, measured in one process so that the machine's load affects all three alike.

  .venv/bin/python bench/optimizer_step.py [--config configs/demo.yaml] [--threads 1]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default="configs/demo.yaml")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from algt.config import load_config
    from algt.models import build_model

    model = build_model(dict(load_config(args.config)["model"]))
    params = [p for p in model.parameters() if p.requires_grad]
    for p in params:
        p.grad = torch.randn_like(p)
    print(f"{len(params)} trainable tensors, {sum(p.numel() for p in params) / 1e6:.2f} M parameters")
    times: dict[str, list[float]] = {"for-loop": [], "foreach": [], "fused": []}
    options = {"for-loop": {"foreach": False}, "foreach": {"foreach": True}, "fused": {"fused": True}}
    for _ in range(args.repeats):
        for name, kwargs in options.items():
            optimizer = torch.optim.AdamW(params, lr=1e-4, **kwargs)
            optimizer.step()  # allocates the state
            start = time.perf_counter()
            for _ in range(args.steps):
                optimizer.step()
            times[name].append((time.perf_counter() - start) / args.steps * 1000)
    base = statistics.median(times["for-loop"])
    for name, values in times.items():
        ms = statistics.median(values)
        print(f"{name:>9}: {ms:7.1f} ms/step  ({base / ms:.2f}x the for-loop)")


if __name__ == "__main__":
    main()
