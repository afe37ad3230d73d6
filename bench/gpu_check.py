"""GPU check of the paper configuration (run by ``bench/gpu_check.sh``; under 5 minutes on one GPU).

Trains ``configs/paper/default.yaml`` (PSPNet + ResNet-50, 512 px, batch 8, bf16 autocast, its
two stages: regressor, then paths with the regressor frozen) for a few hundred steps on synthetic
samples held on the GPU, and prints per stage: samples/s and steps/s (after 5 warm-up steps; the
rate ``algt paper-tables --step-rate`` takes), the loss at the start and the end (it must fall),
the peak GPU memory; then the predict latency (forward + aggregation, and forward alone) at batch
1 and 16 on 512x512 context crops. Pretrained weights are not loaded (no internet on GPU nodes;
the speed is the same). Exit status 1 if a stage's loss does not fall.

  bench/gpu_check.sh                      # on a GPU machine
  bench/gpu_check.sh --cpu-smoke          # the same code path on a CPU in a few minutes (64 px, batch 2, 4 + 4 steps)
"""

from __future__ import annotations

import argparse
import itertools
import resource
import sys
import time
from pathlib import Path

import torch
from benchlib import median_time

REPO = Path(__file__).resolve().parents[1]


def synthetic_items(cfg: dict, count: int, device: torch.device):
    """``count`` synthetic training items in the model's view (images, targets with SDF masks), on ``device``,
    and their 512 context crops (for predict)."""
    from algt.data.dataset import sample_to_item
    from algt.graph.representation import Representation
    from algt.data.synthetic import generate_samples

    m = cfg["model"]
    view = (m["input_crop"], m["input_size"])
    images, targets, contexts = [], [], []
    for _, sample in generate_samples(count, seed=1, split="train"):
        image, target = sample_to_item(sample, Representation.from_config(m), view=view, with_masks=True)
        images.append(image.to(device))
        targets.append({k: (v.to(device) if torch.is_tensor(v) else v) for k, v in target.items()})
        contexts.append(torch.from_numpy(sample.rgb_context.copy()).permute(2, 0, 1).float().div(255.0))
    return images, targets, torch.stack(contexts)


def batches(images, targets, batch: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    while True:
        idx = torch.randint(len(images), (batch,), generator=g).tolist()
        yield torch.stack([images[i] for i in idx]), [targets[i] for i in idx]


def sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def timed(fn, repeats: int, device) -> float:
    """Median seconds of ``fn()`` with the device synchronised after each call."""
    return median_time(lambda: (fn(), sync(device)), repeats)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default=str(REPO / "configs/paper/default.yaml"))
    parser.add_argument("--steps", type=int, nargs=2, default=(100, 200), metavar=("REGRESSOR", "PATHS"),
                        help="steps of the two stages (default 100 200)")
    parser.add_argument("--samples", type=int, default=64, help="synthetic samples cycled through (default 64)")
    parser.add_argument("--cpu-smoke", action="store_true",
                        help="CPU, 64 px input, batch 2, 4 + 4 steps, 4 samples: checks the code path, not the speed")
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides")
    args = parser.parse_args()

    from algt import models
    from algt.config import load_config
    from algt.device import select_device
    from algt.engine import enter_stage, predict_batch, train_steps
    from algt.training import build_training

    overrides = ["model.pretrained=false", *args.overrides]
    if args.cpu_smoke:
        overrides = ["model.pretrained=false", "model.input_size=64", "data.batch_size=2", "train.device=cpu",
                     *args.overrides]
        args.steps, args.samples = (4, 4), 4
        torch.set_num_threads(2)
    cfg = load_config(args.config, overrides)
    stages = [dict(s) for s in cfg["stages"]]
    if len(stages) == len(args.steps):
        for stage, n in zip(stages, args.steps):
            stage["steps"] = n
    else:
        for stage in stages:
            stage["steps"] = sum(args.steps) // len(stages)
    try:
        device = select_device(cfg["train"]["device"])
    except ValueError as exc:  # train.device cuda without a GPU
        print(f"gpu_check: {exc}", file=sys.stderr)
        return 2
    use_cuda = device.type == "cuda"
    if not use_cuda and not args.cpu_smoke:
        print("no CUDA device: this is a GPU check (use --cpu-smoke for the code path on a CPU)", file=sys.stderr)
        return 2
    amp = cfg["train"]["amp"]
    batch = int(cfg["data"]["batch_size"])
    name = torch.cuda.get_device_name(device) if use_cuda else "CPU"
    print(f"gpu_check: {Path(args.config).name} on {name}, torch {torch.__version__}, amp {amp}, batch {batch}, "
          f"input {cfg['model']['input_size']} px, backbone {cfg['model']['backbone']}")

    t0 = time.perf_counter()
    images, targets, contexts = synthetic_items(cfg, args.samples, device)
    print(f"  data: {args.samples} synthetic samples in {time.perf_counter() - t0:.1f} s")
    warmup = min(int(cfg["train"]["warmup_steps"]), 20)
    cfg = {**cfg, "stages": stages, "train": {**cfg["train"], "warmup_steps": warmup}}
    model, optimizer, scheduler = build_training(cfg, device)
    print(f"  model: {sum(p.numel() for p in model.parameters()) / 1e6:.1f} M parameters")
    if use_cuda:
        torch.cuda.reset_peak_memory_stats(device)
    stream = batches(images, targets, batch)
    falling, step = True, 0
    for stage in stages:
        criterion = enter_stage(model, cfg, stage)
        losses, stamps = [], []

        def on_step(s, logs):
            sync(device)
            stamps.append(time.perf_counter())
            losses.append(logs["loss"])

        train_steps(model, criterion, stream, optimizer, scheduler, device, first_step=step,
                    num_steps=stage["steps"], amp=amp, grad_clip=float(cfg["train"]["grad_clip"]), on_step=on_step)
        step += stage["steps"]
        warm = min(5, len(stamps) - 2)
        rate = (len(stamps) - 1 - warm) / (stamps[-1] - stamps[warm])
        k = max(1, len(losses) // 10)
        first, last = sum(losses[:k]) / k, sum(losses[-k:]) / k
        ok = last < first
        falling &= ok
        print(f"  stage {stage['name']:<9} {stage['steps']:4d} steps: {rate * batch:7.1f} samples/s "
              f"({rate:.2f} steps/s); loss {first:.4f} -> {last:.4f} (mean of first/last {k}) "
              f"{'falls' if ok else 'DOES NOT FALL'}")
    if use_cuda:
        peak = torch.cuda.max_memory_allocated(device) / 2**30
        print(f"  peak GPU memory (training): {peak:.2f} GiB allocated, "
              f"{torch.cuda.max_memory_reserved(device) / 2**30:.2f} GiB reserved")
    else:
        print(f"  peak RSS: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.2f} GiB")

    postprocess = models.build_postprocess(cfg)
    model.eval()
    repeats = 1 if args.cpu_smoke else 10
    for n in (1, 16):
        crops = contexts[list(itertools.islice(itertools.cycle(range(len(contexts))), n))].to(device)
        full = timed(lambda: predict_batch(model, postprocess, crops, amp), repeats, device)

        def forward():
            with torch.no_grad(), torch.autocast(device.type, dtype=torch.bfloat16, enabled=amp == "bf16"):
                model(crops)

        bare = timed(forward, repeats, device)
        print(f"  predict batch {n:2d}: {full * 1000:8.1f} ms/batch = {full * 1000 / n:7.1f} ms/crop "
              f"(forward alone {bare * 1000:.1f} ms/batch)")
    print(f"  total {time.perf_counter() - t0:.0f} s; loss falling in every stage: {falling}")
    return 0 if falling else 1


if __name__ == "__main__":
    sys.exit(main())
