"""Where a training step's time goes: ``torch.profiler`` over the engine's training steps.

Builds the run as ``algt train`` does (:func:`algt.training.build_training`,
:func:`algt.engine.enter_stage`, :func:`algt.data.loaders.train_batches` on a sample directory)
and runs :func:`algt.engine.train_steps`. The first epoch fills the item cache (``data.cache``:
the PNG decoding, timed apart); then ``--steps`` steps run under the profiler and the table gives,
per phase of a step (the engine's ``step.*`` labels) and per part of the forward pass (the model's
modules, the criterion's matcher), the CPU time per step in ms and its share of the step, plus the
framework overhead (time inside the labels but outside every ATen op: Python, the dispatcher, the
autograd engine), then the heaviest ATen ops. The profiler adds its own overhead; the unprofiled
ms/step of the same steps is printed beside it.

  .venv/bin/algt synth /tmp/prof-data --samples 32 --seed 3 --split train
  .venv/bin/python bench/profile_train.py --data /tmp/prof-data [--config configs/demo.yaml] [--steps 20]
      [--threads 2] [--by-shape] [key=value ...]
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import torch
from torch.autograd.profiler import record_function

REPO = Path(__file__).resolve().parents[1]

# the model's parts, as (label, attribute of the ALGT module); absent ones are skipped
FORWARD_PARTS = (("backbone", "backbone"), ("input_proj", "input_proj"), ("transformer", "transformer"),
                 ("mask_head", "mask_head"), ("refiner", "refiner"), ("points_head", "points_head"),
                 ("exist_head", "exist_head"), ("anchor_embed", "anchor_embed"))


def label_module(module: torch.nn.Module, label: str) -> None:
    """Wrap every call of ``module`` in a ``record_function(label)`` (forward hooks)."""
    stack: list = []

    def enter(*_):
        scope = record_function(label)
        scope.__enter__()
        stack.append(scope)

    def leave(*_):
        stack.pop().__exit__(None, None, None)

    module.register_forward_pre_hook(enter)
    module.register_forward_hook(leave)


def label_function(namespace, name: str, label: str) -> None:
    """Replace ``namespace.name`` by the same function inside ``record_function(label)``."""
    inner = getattr(namespace, name)

    def wrapped(*args, **kwargs):
        with record_function(label):
            return inner(*args, **kwargs)

    setattr(namespace, name, wrapped)


def profile_rows(prof, steps: int) -> tuple[dict[str, float], dict[str, float], list]:
    """``({label: ms per step (total)}, {label: ms per step (self)}, top ATen ops)``."""
    total, own, ops = {}, {}, []
    for event in prof.key_averages():
        if event.key.startswith(("step.", "part.", "data.")):
            total[event.key] = event.cpu_time_total / 1000 / steps
            own[event.key] = event.self_cpu_time_total / 1000 / steps
        elif event.key.startswith("aten::") or event.key.startswith("mkldnn"):
            ops.append((event.self_cpu_time_total / 1000 / steps, event.key, event.count / steps))
    return total, own, sorted(ops, reverse=True)


def print_table(total: dict, own: dict, ops: list, step_ms: float, wall_ms: float, title: str) -> None:
    from algt.engine import STEP_PHASES

    def row(name: str, ms: float, indent: int = 0) -> None:
        print(f"| {'  ' * indent}{name:<{28 - 2 * indent}} | {ms:8.1f} | {100 * ms / step_ms:5.1f} % |")

    print(f"\n### {title}\n")
    print(f"profiled {step_ms:.1f} ms/step (unprofiled {wall_ms:.1f} ms/step)\n")
    print("| part of a step                 |  ms/step |   share |")
    print("|--------------------------------|---------:|--------:|")
    inside = 0.0
    for phase in STEP_PHASES:
        ms = total.get(f"step.{phase}", 0.0)
        inside += ms
        row(phase, ms)
        parts = {"data": [k for k in total if k.startswith("data.")],
                 "forward": [f"part.{name}" for name, _ in FORWARD_PARTS],
                 "criterion": ["part.matcher"]}.get(phase, [])
        for key in parts:
            if key in total:
                row(key.split(".", 1)[1], total[key], 1)
    row("outside the phases (loop, logs)", max(step_ms - inside, 0.0))
    row("framework overhead (in labels, outside ops)", sum(own.values()))
    print("\nheaviest ATen ops (self CPU time):\n")
    print("| op                                       |  ms/step | calls/step |")
    print("|------------------------------------------|---------:|-----------:|")
    for ms, key, count in ops[:12]:
        print(f"| {key:<40} | {ms:8.2f} | {count:10.0f} |")


def print_convolutions(prof, steps: int, top: int = 12) -> None:
    """The convolutions' forward and backward ops by input shapes (``--by-shape``), heaviest first."""
    rows = [e for e in prof.key_averages(group_by_input_shape=True)
            if e.key in ("aten::convolution_backward", "aten::mkldnn_convolution", "aten::_slow_conv2d_forward",
                         "aten::_slow_conv2d_backward")]
    rows.sort(key=lambda e: -e.self_cpu_time_total)
    print("\nheaviest convolutions by shape (input, weight; self CPU time):\n")
    print("| op                              |  ms/step | calls/step | input           | weight          |")
    print("|---------------------------------|---------:|-----------:|-----------------|-----------------|")
    for e in rows[:top]:
        shapes = e.input_shapes
        x, w = (shapes[1], shapes[2]) if e.key == "aten::convolution_backward" else (shapes[0], shapes[1])
        print(f"| {e.key:<31} | {e.self_cpu_time_total / 1000 / steps:8.2f} | {e.count / steps:10.0f} "
              f"| {'x'.join(map(str, x)):<15} | {'x'.join(map(str, w)):<15} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", required=True, help="a sample directory (algt synth DIR --split train)")
    parser.add_argument("--config", default=str(REPO / "configs/demo.yaml"))
    parser.add_argument("--steps", type=int, default=20, help="profiled steps (default 20)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--by-shape", action="store_true",
                        help="also the convolutions' ops by input shape (the profiler records shapes)")
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    import algt.data.dataset as dataset
    import algt.data.loaders as loaders
    from algt.config import load_config
    from algt.data.loaders import train_batches
    from algt.engine import enter_stage, train_steps
    from algt.training import build_training

    label_function(dataset, "read_sample", "data.decode (PNG)")
    label_function(dataset, "sample_to_item", "data.decode (to tensors)")
    label_function(dataset, "augment_image", "data.augment")
    label_function(loaders, "collate_fn", "data.collate")
    cfg = load_config(args.config, ["model.pretrained=false", f"data.train_dir={args.data}", "data.val_dir=null",
                                    *args.overrides])
    device = torch.device("cpu")
    model, optimizer, scheduler = build_training(cfg, device)
    stage = cfg["stages"][0]
    criterion = enter_stage(model, cfg, stage)
    for label, attr in FORWARD_PARTS:
        if getattr(model, attr, None) is not None:
            label_module(getattr(model, attr), f"part.{label}")
    label_module(criterion.matcher, "part.matcher")
    batches = train_batches(cfg, 0)
    amp, clip = cfg["train"]["amp"], float(cfg["train"]["grad_clip"])

    def run(first: int, n: int) -> float:
        t0 = time.perf_counter()
        train_steps(model, criterion, batches, optimizer, scheduler, device, first_step=first, num_steps=n,
                    amp=amp, grad_clip=clip)
        return time.perf_counter() - t0

    from algt.data.sample import list_samples

    samples, batch = len(list_samples(args.data)), int(cfg["data"]["batch_size"])
    epoch = math.ceil(samples / batch) + 2
    first_epoch = run(0, epoch)  # fills the cache (data.cache) and warms the kernels up
    wall = run(epoch, args.steps) / args.steps
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU], record_shapes=args.by_shape) as prof:
        profiled = run(epoch + args.steps, args.steps) / args.steps
    total, own, ops = profile_rows(prof, args.steps)
    m = cfg["model"]
    print(f"torch {torch.__version__}, {args.threads} thread(s); {Path(args.config).name}: {m['backbone']} at "
          f"{m['input_size']} px, batch {batch}, amp {amp}, channels_last {cfg['train']['channels_last']}, "
          f"{args.steps} profiled steps after a first epoch of {epoch} steps over {samples} samples "
          f"({first_epoch / epoch * 1000:.0f} ms/step with the PNG decoding)")
    print_table(total, own, ops, profiled * 1000, wall * 1000, "one training step (items cached)")
    if args.by_shape:
        print_convolutions(prof, args.steps)


if __name__ == "__main__":
    main()
