"""``algt train``: train ALGT from a config file (single process or torchrun/DDP)."""

from __future__ import annotations

import sys

HELP = "train the ALGT model from a config (stages, checkpoints, validation, resume, DDP)"
DESCRIPTION = """\
Train as the config says: DEFAULTS <- the YAML file (and its 'base:') <- key=value overrides.
Writes to --out: config.yaml (the resolved config), checkpoint-last.pt, checkpoint-best.pt (by
train.best_metric on the validation split), metrics.jsonl and TensorBoard events (tensorboard/).

Every key, its default and its meaning: algt train --print-config [CFG]. train.device (auto, the
default: CUDA when a GPU is present, else the CPU; or cpu, cuda) picks the device; under torchrun
each process takes the GPU of its local rank.

examples:
  algt train --print-config configs/demo.yaml           # every key: value, meaning, default
  # single process (CPU or one GPU), on the data a fresh 'algt demo' generated
  algt train --config configs/demo.yaml data.train_dir=runs/demo/data/train \\
      data.val_dir=runs/demo/data/eval --out runs/train-demo
  algt train --config configs/demo.yaml data.train_dir=runs/demo/data/train \\
      data.val_dir=runs/demo/data/eval train.device=cpu train.lr=3e-4 --out runs/train-lr3e-4
  # continuing a killed run (same result as an uninterrupted one)
  algt train --config runs/train-demo/config.yaml --out runs/train-demo \\
      --resume runs/train-demo/checkpoint-last.pt
  # the paper's model on prepared UrbanLaneGraph samples (docs/training.md)
  algt train --config configs/paper/default.yaml data.train_dir=data/ulg/train data.val_dir=data/ulg/eval \\
      train.amp=bf16 --out runs/paper
  # several GPUs (nccl) or CPU processes (gloo) on one machine, DistributedDataParallel
  torchrun --nproc_per_node 4 -m algt train --config configs/paper/default.yaml data.train_dir=data/ulg/train \\
      data.val_dir=data/ulg/eval --out runs/paper
  # multi-node: the same on each node
  torchrun --nnodes 2 --node_rank 0 --nproc_per_node 8 --master_addr HOST --master_port 29500 \\
      -m algt train --config configs/paper/default.yaml --out runs/paper
  # no internet: pretrained backbone weights from a file
  algt train --config configs/paper/default.yaml --backbone-weights resnet50.pth --out runs/paper
"""


def add_arguments(parser) -> None:
    parser.add_argument("--config", default=None, help="YAML config (default: the built-in DEFAULTS)")
    parser.add_argument("overrides", nargs="*", metavar="key=value",
                        help="dotted config overrides, e.g. model.hidden_dim=64 train.lr=3e-4")
    parser.add_argument("--out", default="runs/train", help="output directory (default runs/train)")
    parser.add_argument("--resume", default=None, metavar="CKPT", help="continue from this checkpoint")
    parser.add_argument("--allow-config-change", action="store_true",
                        help="with --resume: accept a config that differs from the checkpoint's (e.g. another "
                             "train.lr); without it a changed key is refused, as a resumed run is the same run")
    parser.add_argument("--backbone-weights", default=None, metavar="PATH",
                        help="pretrained backbone weights file (sets model.weights_path)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (logs only)")
    parser.add_argument("--print-config", nargs="?", const=True, default=None, metavar="CFG",
                        help="print every config key of CFG (or --config, or the defaults; with the overrides) "
                             "with its value, its meaning and its default where it differs, then exit")


def run(args) -> int:
    if args.print_config is not None:  # before the torch imports: a config question answers at once
        from algt.config import describe, load_config

        path = args.config if args.print_config is True else args.print_config
        print(describe(load_config(path, args.overrides)))
        return 0

    # here, not at the top: the CLI imports every command to build its parser; torch loads only when one runs
    from algt import distributed
    from algt.config import load_config
    from algt.engine import NonFiniteLossError
    from algt.training import fit

    overrides = list(args.overrides)
    if args.backbone_weights:
        overrides.append(f"model.weights_path={args.backbone_weights}")
    cfg = load_config(args.config, overrides)
    if args.allow_config_change and not args.resume:
        raise ValueError("--allow-config-change only applies with --resume")
    main = True
    try:
        fit(cfg, args.out, resume=args.resume, progress=not args.no_progress,
            allow_config_change=args.allow_config_change)
        main = distributed.is_main_process()
    except NonFiniteLossError as exc:
        print(f"algt train: error: {exc}", file=sys.stderr)
        return 3
    finally:
        distributed.cleanup()
    if main:
        print(f"done: checkpoints, config.yaml and metrics.jsonl in {args.out}")
    return 0
