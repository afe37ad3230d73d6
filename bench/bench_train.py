"""Training and inference speed of the demo and the paper-default configs on this machine.

Per config: the engine's training step (:func:`algt.engine.train_steps`: forward, criterion with
the Hungarian matching, backward, clipping, fused AdamW; the model, optimizer and stage built as
``algt train`` builds them) on a fixed batch in the model's view, for each lever of ``--levers``:

* ``base``: the config as it is;
* ``bf16``: ``train.amp=bf16`` (CPU autocast through oneDNN, float32 master weights);
* ``compile``: ``torch.compile`` of the model (inductor; its compile time printed apart);
* ``batchN`` (e.g. ``batch16``): a batch of N (samples/s is then the figure to compare);
* any ``key=value`` config override (e.g. ``model.input_size=96``);
* several of them joined by ``+`` (e.g. ``batch16+model.frozen_stages=4``).

The levers' timed rounds alternate (``--rounds``), so a load on a shared machine hits all of them
alike; the figures are medians over the rounds. Then inference ms per crop at batch 1 and 16,
peak memory, and the FLOPs of one training step (``torch.utils.flop_counter`` over a whole step)
per second as a share of this CPU's float32 and bfloat16 matmul peaks (a 2048^3 matmul), measured
in the same run (before every round and after the last, the best of them).

  .venv/bin/python bench/bench_train.py                      # both configs, 2 threads
  .venv/bin/python bench/bench_train.py --configs configs/demo.yaml --levers base bf16 compile batch16
"""

from __future__ import annotations

import argparse
import itertools
import resource
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from benchlib import best_time, median_time
from torch.utils.flop_counter import FlopCounterMode

REPO = Path(__file__).resolve().parents[1]


def matmul_peak_flops(dtype: torch.dtype = torch.float32, n: int = 2048, repeats: int = 5) -> float:
    """Best observed ``dtype`` matmul throughput (FLOP/s) of two n x n matrices."""
    a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
    a @ b
    return 2 * n**3 / best_time(lambda: a @ b, repeats=repeats)


def fake_batch(batch: int, n_cp: int, side: int, seed: int = 0):
    """Random training images (B, 3, side, side) in the model's view and targets (3 GT paths, both lane masks)."""
    g = torch.Generator().manual_seed(seed)
    images = torch.rand(batch, 3, side, side, generator=g)
    targets = [{"points": torch.rand(3, n_cp, 2, generator=g), "sdf_context": torch.rand(side, side, generator=g),
                "sdf_ego_context": torch.rand(side, side, generator=g)} for _ in range(batch)]
    return images, targets


def conv_backward_flops(grad_out_shape, x_shape, w_shape, _bias, _stride, _padding, _dilation, transposed,
                        _output_padding, _groups, output_mask, out_shape=None, **kwargs) -> int:
    """A convolution's backward: the forward pass's FLOPs once per gradient asked (input, weight)."""
    from torch.utils.flop_counter import conv_flop_count

    return (int(output_mask[0]) + int(output_mask[1])) * conv_flop_count(x_shape, w_shape, grad_out_shape, transposed)


class Lever:
    """One variant of a config's training step: its model, optimizer, criterion and batch."""

    def __init__(self, name: str, path: Path):
        from algt.config import load_config
        from algt.data.view import view_side
        from algt.engine import enter_stage
        from algt.models import num_control_points
        from algt.training import build_training

        overrides = ["model.pretrained=false", "train.device=cpu"]  # weights do not change the speed
        parts = name.split("+")
        for part in parts:
            if part == "bf16":
                overrides.append("train.amp=bf16")
            elif part.startswith("batch"):
                overrides.append(f"data.batch_size={int(part[5:])}")
            elif "=" in part:
                overrides.append(part)
            elif part not in ("base", "compile"):
                raise SystemExit(f"unknown lever {part!r} (base, bf16, compile, batchN or key=value, "
                                 "joined by +)")
        self.name, self.cfg = name, load_config(path, overrides)
        self.stage = self.cfg["stages"][-1]
        self.model, self.optimizer, self.scheduler = build_training(self.cfg, torch.device("cpu"))
        self.criterion = enter_stage(self.model, self.cfg, self.stage)
        m = self.cfg["model"]
        self.batch = int(self.cfg["data"]["batch_size"])
        self.side = view_side(512, m["input_crop"], m["input_size"])
        self.batches = itertools.repeat(fake_batch(self.batch, num_control_points(m), self.side))
        self.step_model = self.model
        self.compile_s = None
        if "compile" in parts:
            self.step_model = torch.compile(self.model)
            t = time.perf_counter()
            self.steps(2)
            self.compile_s = time.perf_counter() - t
        self.times: list[float] = []

    def steps(self, n: int) -> float:
        from algt.engine import train_steps

        t = time.perf_counter()
        train_steps(self.step_model, self.criterion, self.batches, self.optimizer, self.scheduler,
                    torch.device("cpu"), first_step=0, num_steps=n, amp=self.cfg["train"]["amp"],
                    grad_clip=float(self.cfg["train"]["grad_clip"]))
        return (time.perf_counter() - t) / n

    def train_flops(self) -> float:
        """FLOPs of one training step of this lever's batch, counted by ``torch.utils.flop_counter``
        over a whole step (forward, criterion, backward), so frozen layers count their forward
        pass only. The counter's own formula for a convolution's backward counts a depthwise
        convolution's weight gradient as a dense one's (30x the forward on the demo's EfficientNet);
        here each gradient of a convolution costs what its forward pass costs, as it does."""
        formulas = {torch.ops.aten.convolution_backward: conv_backward_flops}
        with FlopCounterMode(display=False, custom_mapping=formulas) as counter:
            self.steps(1)
        return counter.get_total_flops()


def bench_config(path: Path, levers: list[str], steps: int, rounds: int) -> None:
    built = [Lever(name, path) for name in levers]
    for lever in built:
        lever.steps(2)  # warm-up (oneDNN primitives, allocator)
    peak32, peak16 = 0.0, 0.0
    for _ in range(rounds):  # the peaks between the rounds too: on a shared CPU the best moment counts
        peak32 = max(peak32, matmul_peak_flops(torch.float32))
        peak16 = max(peak16, matmul_peak_flops(torch.bfloat16))
        for lever in built:
            lever.times.append(lever.steps(steps))
    peak32 = max(peak32, matmul_peak_flops(torch.float32))
    peak16 = max(peak16, matmul_peak_flops(torch.bfloat16))
    base = built[0]
    cfg = base.cfg
    params = sum(p.numel() for p in base.model.parameters())
    name = path.relative_to(REPO) if path.is_relative_to(REPO) else path
    print(f"\n== {name}  (backbone {cfg['model']['backbone']}, "
          f"view {base.side} px, {params / 1e6:.1f} M parameters, stage '{base.stage['name']}', "
          f"channels_last {cfg['train']['channels_last']})")
    print(f"  matmul peak (2048^3, this run): float32 {peak32 / 1e9:.1f} GFLOP/s, bfloat16 {peak16 / 1e9:.1f} GFLOP/s")
    print(f"  training, {rounds} alternating rounds of {steps} steps (median):")
    print(f"  {'lever':<22} {'batch':>5} {'ms/step':>8} {'steps/s':>8} {'samples/s':>9} {'x base':>7} "
          f"{'GFLOP/step':>10} {'% fp32 peak':>11} {'% bf16 peak':>11}")
    base_rate = base.batch / statistics.median(base.times)
    for lever in built:
        step_s = statistics.median(lever.times)
        flops = lever.train_flops()
        rate = flops / step_s
        note = f"  (compile {lever.compile_s:.0f} s)" if lever.compile_s is not None else ""
        print(f"  {lever.name:<22} {lever.batch:5d} {step_s * 1000:8.0f} {1 / step_s:8.2f} {lever.batch / step_s:9.1f} "
              f"{lever.batch / step_s / base_rate:7.2f} {flops / 1e9:10.1f} {100 * rate / peak32:10.1f}% "
              f"{100 * rate / peak16:10.1f}%{note}")
    model = base.model.eval()
    with torch.inference_mode():  # inference from whole 512 context crops, as algt predict gives them
        one, sixteen = torch.rand(1, 3, 512, 512), torch.rand(16, 3, 512, 512)
        infer1 = median_time(lambda: model(one), 3)
        infer16 = median_time(lambda: model(sixteen), 1)
    rss_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"  inference       {infer1 * 1000:8.1f} ms/crop at batch 1, {infer16 * 1000 / 16:.1f} ms/crop at batch 16")
    print(f"  peak memory     {rss_mib:8.0f} MiB (process max RSS so far, all levers)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--configs", nargs="+", default=[str(REPO / "configs/demo.yaml"),
                                                          str(REPO / "configs/paper/default.yaml")])
    parser.add_argument("--levers", nargs="+", default=["base"], help="base first, then any of bf16, compile, "
                        "batchN, key=value (default: base)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--steps", type=int, default=5, help="timed training steps per lever and round")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} threads, CPU capability "
          f"{torch.backends.cpu.get_cpu_capability()}")
    for path in args.configs:
        bench_config(Path(path).resolve(), args.levers, args.steps, args.rounds)


if __name__ == "__main__":
    np.random.seed(0)
    main()
