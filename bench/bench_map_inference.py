"""Inference cost per pose of ``algt map``: :meth:`algt.mapping.ModelDriver.predict` at batch 1, 16, 64.

The driver gets 512x512 context crops (the sample directory's, cycled) and returns one successor
graph per pose (:func:`algt.engine.predict_batch`: the forward pass of its inference copy of the
model on the model's view, then the post-processing: decoding and aggregating the paths; ``algt
map`` warps only the view, :func:`algt.mapping.drive.context_crops`). Prints ms per pose of the
whole call and of the forward pass alone (the rest is the post-processing), the median over
``--repeats``; with ``--amp bf16`` also the forward pass under bf16 autocast and the largest
difference of its scores and points from float32's.

  .venv/bin/algt synth /tmp/prof-data --samples 32 --seed 3 --split train
  .venv/bin/python bench/bench_map_inference.py --data /tmp/prof-data [--checkpoint runs/demo/train/checkpoint-last.pt]
      [--batches 1 16 64] [--threads 2]

Without ``--checkpoint`` the demo configuration's model with random weights: every query then scores
about the same, so the post-processing aggregates more paths than a trained model's.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from benchlib import median_time

from algt.mapping.drive import view_images

REPO = Path(__file__).resolve().parents[1]


def load_contexts(data: str, count: int) -> np.ndarray:
    """(count, 512, 512, 3) uint8 context crops of a sample directory's samples, cycled."""
    from algt.data.sample import list_samples, read_sample

    ids = list_samples(data)
    if not ids:
        raise SystemExit(f"{data}: no complete samples (*-graph.gpickle) in this directory")
    crops = [np.asarray(read_sample(data, i, with_masks=False).rgb_context) for i in ids[:count]]
    return np.stack([crops[i % len(crops)] for i in range(count)])


def build_driver(checkpoint: str | None, device: torch.device):
    from algt.mapping import ModelDriver

    if checkpoint:
        from algt.inference import load_predictor

        model, postprocess, _ = load_predictor(checkpoint, device)
    else:
        from algt import models
        from algt.config import load_config

        cfg = load_config(REPO / "configs/demo.yaml", ["model.pretrained=false"])
        torch.manual_seed(0)
        model, postprocess = models.build_model(dict(cfg["model"])).eval(), models.build_postprocess(cfg)
    return ModelDriver(model, postprocess, device), model


def forward_levers(model: torch.nn.Module, fused: torch.nn.Module, crops: np.ndarray, extent: int, rounds: int) -> None:
    """ms per pose of the forward pass, interleaved: contiguous vs channels-last weights on the
    whole 512 px crop, the model's view only (``extent`` px, converted before the float conversion,
    as ModelDriver does), the inference copy (BatchNorms folded, ``algt.models.inference_copy``),
    and that under bf16. The float conversion of the crops counts."""
    variants = {"contiguous fp32": (model, torch.contiguous_format, crops.shape[1], False),
                "channels-last fp32": (model, torch.channels_last, crops.shape[1], False),
                "+ view only": (model, torch.channels_last, extent, False),
                "+ BatchNorm folded": (fused, torch.channels_last, extent, False),
                "+ bf16": (fused, torch.channels_last, extent, True)}
    times: dict[str, list[float]] = {name: [] for name in variants}
    for r in range(rounds + 1):  # round 0 warms each variant up
        for name, (net, fmt, side, bf16) in variants.items():
            net.to(memory_format=fmt)
            with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                t = time.perf_counter()
                net(view_images(crops, side))
                if r:
                    times[name].append(time.perf_counter() - t)
    print(f"\nforward pass at batch {len(crops)}, {rounds} alternating rounds (median):")
    base = statistics.median(times["contiguous fp32"])
    for name, values in times.items():
        ms = statistics.median(values)
        print(f"  {name:<20} {ms * 1000 / len(crops):7.1f} ms/pose  ({base / ms:.2f}x contiguous fp32)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", required=True, help="a sample directory (its context crops are the poses' crops)")
    parser.add_argument("--checkpoint", default=None, help="a trained checkpoint (default: random demo weights)")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 16, 64])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--levers", type=int, default=0, metavar="BATCH",
                        help="also time the forward pass at this batch: weights contiguous / channels-last on the "
                             "whole crop, the model's view only, BatchNorms folded, bf16; alternating (median over "
                             "--repeats rounds)")
    parser.add_argument("--amp", choices=("none", "bf16"), default="none",
                        help="also time the forward pass under bf16 autocast and compare its outputs")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device("cpu")
    driver, model = build_driver(args.checkpoint, device)
    contexts = load_contexts(args.data, max(args.batches + [args.levers]))
    poses = [(256.0, 256.0, 0.0)] * len(contexts)  # the driver reads the crops; poses only pass through
    print(f"torch {torch.__version__}, {args.threads} thread(s); "
          f"{'checkpoint ' + args.checkpoint if args.checkpoint else 'demo model, random weights'}")
    print(f"| batch | predict ms/pose | forward ms/pose | post-processing ms/pose |"
          + (" bf16 forward ms/pose |" if args.amp == "bf16" else ""))
    print("|------:|----------------:|----------------:|------------------------:|"
          + ("---------------------:|" if args.amp == "bf16" else ""))
    worst = {}
    for b in args.batches:
        crops = contexts[:b]
        images = view_images(crops, driver.context_extent)  # what the driver's model gets
        total = median_time(lambda: driver.predict(crops, poses[:b]), args.repeats)
        with torch.inference_mode():
            forward = median_time(lambda: driver.model(images), args.repeats)
        post = total - forward
        line = f"| {b:5d} | {total * 1000 / b:15.1f} | {forward * 1000 / b:15.1f} | {post * 1000 / b:23.1f} |"
        if args.amp == "bf16":
            with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
                half = median_time(lambda: driver.model(images), args.repeats)
                low = driver.model(images)
            with torch.inference_mode():
                full = driver.model(images)
            for key in ("pred_logits", "pred_points"):
                a, c = full[key].float(), low[key].float()
                diff = (a.sigmoid() - c.sigmoid()) if key == "pred_logits" else (a - c) * 256
                worst[key] = max(worst.get(key, 0.0), float(diff.abs().max()))
            line += f" {half * 1000 / b:20.1f} |"
        print(line)
    if args.levers:
        forward_levers(model, driver.model, contexts[: args.levers], driver.context_extent, args.repeats)
    if worst:
        print(f"bf16 vs float32: largest score difference {worst['pred_logits']:.4f}, "
              f"largest point difference {worst['pred_points']:.2f} ROI px")


if __name__ == "__main__":
    main()
