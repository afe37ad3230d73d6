"""``algt paper-tables``: the method's ablation and test-set tables on the real data, its protocol."""

from __future__ import annotations

import math
import os

HELP = "reproduce the method's two tables on UrbanLaneGraph Palo Alto (prepare, train, evaluate; resumable)"
DESCRIPTION = """\
The method's protocol: Palo Alto only. Prepares paloalto train/eval (and test, where the raw data
has tiles/test: the public release withholds them) under OUT/data/, trains every config of the
ablation table (configs/paper/: 9 rows, 7 distinct trainings: Polyline, PSPNet and (4,4,128,10)
are one model; the test-set model PSPNet + ResNet-50 is the ablation row of that name), scores the
ablation rows on the eval split (final weights) and the test-set row on the test split (weights
chosen on eval), with the official metrics. Writes OUT/ablation.md/.json and OUT/test.md/.json,
each row beside the published figures, after every evaluation. Rerunning continues where it
stopped: prepared splits, finished trainings and evaluations are kept, a killed training resumes
from its checkpoint-last.pt.

--dry-run prints the plan: rows, config, backbone, training (shared ones marked "="), stages and
steps, estimated time (from --step-rate, or measured here with --measure-steps), status.
Several GPUs: run it under torchrun (each training is DDP; rank 0 prepares and evaluates).

examples:
  algt paper-tables --data /data/urbanlanegraph --out runs/paper --dry-run --step-rate 4.2
  algt paper-tables --data /data/urbanlanegraph --out runs/paper --dry-run --measure-steps 20
  algt paper-tables --data /data/urbanlanegraph --out runs/paper
  torchrun --nproc_per_node 4 -m algt paper-tables --data /data/urbanlanegraph --out runs/paper
  algt paper-tables --data /data/urbanlanegraph --out runs/quick --steps-scale 0.01   # a quick look
"""


MAX_STEPS_SCALE = 100.0  # a hundred times the method's schedule: beyond it, a typo


def add_arguments(parser) -> None:
    parser.add_argument("--data", required=True, help="raw UrbanLaneGraph root holding paloalto/")
    parser.add_argument("--out", default="runs/paper", help="output directory (default runs/paper)")
    parser.add_argument("--dry-run", action="store_true", help="print the plan only")
    parser.add_argument("--configs", default=None, help="folder of the paper configs (default configs/paper)")
    parser.add_argument("--steps-scale", type=float, default=1.0,
                        help="multiply every stage's steps (default 1: the method's schedule; in (0, 100])")
    parser.add_argument("--step-rate", type=float, default=None, metavar="STEPS_PER_S",
                        help="training steps/s per process, for the time estimate (e.g. from bench/gpu_check.sh)")
    parser.add_argument("--measure-steps", type=int, default=0, metavar="N",
                        help="measure each training's step rate here with N steps per stage (dry run)")
    parser.add_argument("--gpus", type=int, default=int(os.environ.get("WORLD_SIZE", 1)),
                        help="processes of the run, for the plan (default: WORLD_SIZE or 1)")
    parser.add_argument("--workers", type=int, default=4, help="processes for preparing the splits (default 4)")
    parser.add_argument("--max-samples", type=int, default=None,
                        help="cap on the sample attempts of each prepared split (default: all; a quick look)")
    parser.add_argument("--city", default="paloalto", help="city of the protocol (default paloalto)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars (logs only)")
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides for every training")


def run(args) -> int:
    # here, not at the top: the CLI imports every command to build its parser; torch loads only when one runs
    from rich.console import Console
    from rich.table import Table

    from algt import distributed
    from algt.paper import build_plan, format_plan, measure_step_rates, run_plan

    if args.workers < 1 or args.gpus < 1 or args.measure_steps < 0:
        raise ValueError("--workers and --gpus must be at least 1, --measure-steps at least 0")
    if args.max_samples is not None and args.max_samples < 1:
        raise ValueError(f"--max-samples must be at least 1, got {args.max_samples}")

    if args.step_rate is not None and not 0 < args.step_rate < math.inf:
        raise ValueError(f"--step-rate must be a positive finite number of steps/s, got {args.step_rate}")
    if not 0 < args.steps_scale <= MAX_STEPS_SCALE:
        raise ValueError(f"--steps-scale must be in (0, {MAX_STEPS_SCALE:g}], got {args.steps_scale}")
    console = Console(width=220) if args.dry_run else Console()  # the plan is a wide table
    plan = build_plan(args.data, args.out, configs_dir=args.configs, overrides=args.overrides,
                      steps_scale=args.steps_scale, step_rate=args.step_rate, gpus=args.gpus, city=args.city)
    if args.dry_run:
        if args.measure_steps:
            for training in plan.trainings:
                training.rates = measure_step_rates(training, args.measure_steps)
                console.print(f"measured {training.name}: " + ", ".join(
                    f"{k} {v:.3f} steps/s" for k, v in training.rates.items()))
        rows, lines = format_plan(plan)
        table = Table(title=f"algt paper-tables plan -> {args.out}")
        for column in ("table", "group", "variant", "config", "backbone", "training", "stages (steps)",
                       "est. time", "split", "status"):
            table.add_column(column)
        for row in rows:
            table.add_row(*row)
        console.print(table)
        for line in lines:
            console.print(line)
        return 0
    try:
        run_plan(plan, workers=args.workers, max_samples=args.max_samples, progress=not args.no_progress, console=console)
    finally:
        distributed.cleanup()
    if distributed.is_main_process():
        console.print(f"tables: {args.out}/ablation.md, {args.out}/test.md (and .json)")
    return 0
