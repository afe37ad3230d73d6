"""Training and inference speed of the demo and the paper-default configs on this machine.

Prints, per config: training samples/s (forward + loss + backward + AdamW step, on images in the
model's view as the data pipeline makes them, channels-last if the config says so), inference ms per
crop at batch 1 and 16, peak resident memory (ru_maxrss), model FLOPs per sample (forward,
torch.utils.flop_counter) and the utilisation those FLOPs imply of this CPU's matmul peak, measured
in the same run (a large float32 matmul).

  .venv/bin/python bench/bench_train.py                      # both configs, 2 threads
  .venv/bin/python bench/bench_train.py --configs configs/demo.yaml --threads 1 --steps 3
"""

from __future__ import annotations

import argparse
import resource
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

REPO = Path(__file__).resolve().parents[1]


def matmul_peak_flops(n: int = 2048, repeats: int = 5) -> float:
    """Best observed float32 matmul throughput (FLOP/s)."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t)
    return 2 * n**3 / best


def fake_batch(batch: int, n_cp: int, with_masks: bool, side: int = 512):
    """Random training images (B, 3, side, side), as the data pipeline gives them in the model's view."""
    g = torch.Generator().manual_seed(0)
    images = torch.rand(batch, 3, side, side, generator=g)
    targets = []
    for _ in range(batch):
        t = {"points": torch.rand(3, n_cp, 2, generator=g)}
        if with_masks:
            t["sdf_context"] = torch.rand(side, side, generator=g)
            t["sdf_ego_context"] = torch.rand(side, side, generator=g)
        targets.append(t)
    return images, targets


def timed(fn, repeats: int) -> float:
    fn()  # warm-up
    t = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - t) / repeats


def bench_config(path: Path, steps: int, batch: int, peak: float) -> None:
    from algt import models
    from algt.config import load_config
    from algt.engine import build_optimizer
    from algt.data.view import view_side

    cfg = load_config(path, ["model.pretrained=false"])  # weights do not change the speed
    model = models.build_model(dict(cfg["model"]))
    n_cp = models.num_control_points(dict(cfg["model"]))
    stage = cfg["stages"][-1]
    criterion = models.build_criterion({**cfg["loss"], **stage["losses"]})
    if model.has_regressor and stage["freeze_regressor"]:
        model.set_regressor_trainable(False)
    if cfg["train"]["channels_last"]:
        model = model.to(memory_format=torch.channels_last)
    optimizer = build_optimizer(model, cfg["train"])
    side = view_side(512, cfg["model"]["input_crop"], cfg["model"]["input_size"])
    images, targets = fake_batch(batch, n_cp, model.has_regressor, side)
    params = sum(p.numel() for p in model.parameters())

    def train_step():
        model.train()
        loss = criterion(model(images), targets)["loss"]
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    train_s = timed(train_step, steps)
    model.eval()
    with torch.no_grad():  # inference from whole 512 context crops, as algt predict gives them
        one = torch.rand(1, 3, 512, 512)
        sixteen = torch.rand(16, 3, 512, 512)
        infer1 = timed(lambda: model(one), max(steps, 3))
        infer16 = timed(lambda: model(sixteen), 1)
    with FlopCounterMode(display=False) as counter:  # outside no_grad: its module tracker needs autograd
        model(one)
    flops = counter.get_total_flops()
    achieved = flops / infer1
    rss_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\n== {path.relative_to(REPO)}  (backbone {cfg['model']['backbone']}, input {cfg['model']['input_size']}, "
          f"{params / 1e6:.1f} M parameters, stage '{stage['name']}')")
    print(f"  training        {batch / train_s:8.2f} samples/s   (batch {batch}, {train_s * 1000:.0f} ms/step)")
    print(f"  inference       {infer1 * 1000:8.1f} ms/crop at batch 1, {infer16 * 1000 / 16:.1f} ms/crop at batch 16")
    print(f"  peak memory     {rss_mib:8.0f} MiB (process max RSS so far)")
    print(f"  forward FLOPs   {flops / 1e9:8.2f} GFLOP/sample -> {achieved / 1e9:.1f} GFLOP/s at batch 1 "
          f"= {100 * achieved / peak:.1f}% of the measured matmul peak")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--configs", nargs="+", default=[str(REPO / "configs/demo.yaml"),
                                                          str(REPO / "configs/paper/default.yaml")])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--steps", type=int, default=3, help="timed training steps per config")
    parser.add_argument("--batch", type=int, default=None, help="training batch (default: the config's)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    peak = matmul_peak_flops()
    print(f"torch {torch.__version__}, {args.threads} threads; measured float32 matmul peak "
          f"{peak / 1e9:.1f} GFLOP/s (2048^3)")
    from algt.config import load_config

    for path in args.configs:
        batch = args.batch or int(load_config(path)["data"]["batch_size"])
        bench_config(Path(path).resolve(), args.steps, batch, peak)


if __name__ == "__main__":
    np.random.seed(0)
    main()
