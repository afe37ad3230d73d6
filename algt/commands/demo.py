"""``algt demo``: the main job on the embedded synthetic dataset, end to end on the CPU."""

from __future__ import annotations

import time

HELP = "the main job: synthetic data -> train -> predict -> evaluate -> report (CPU, ~18 min)"
DESCRIPTION = """\
Generates a synthetic train and eval split, trains the demo configuration (configs/demo.yaml)
on the CPU, predicts the eval split, scores it with the
official UrbanLaneGraph metrics and writes a report directory:

  report.md            metrics of the model and of the polyline-20 oracle (the upper bound)
  metrics.json         the same, plus per-city and per-sample values
  learning_curve.png   training losses and validation metrics
  qualitative.png      ground truth / prediction / raw proposals (opacity = score)
  failures/            the eval samples with the lowest APLS
  submission.pickle    the predictions in the benchmark's submission format
  train/               checkpoints, config.yaml, metrics.jsonl, TensorBoard events
  data/                the generated samples (reused when the command is run again)

examples:
  algt demo                       # full demo, about 18 minutes on 2 cores
  algt demo --quick               # about 3 minutes, smaller and weaker: a first look
  algt demo --out runs/demo2 train.lr=3e-4     # config overrides as for 'algt train'
"""


def add_arguments(parser) -> None:
    parser.add_argument("--out", default="runs/demo", help="report directory (default runs/demo)")
    parser.add_argument("--quick", action="store_true", help="the ~3 minute version (400 + 50 samples, 640 steps at 96 px)")
    parser.add_argument("--config", default=None, help="training config (default configs/demo.yaml)")
    parser.add_argument("--workers", type=int, default=2, help="processes for data generation (default 2)")
    parser.add_argument("--train-samples", type=int, default=None, help="override the plan's train split size")
    parser.add_argument("--eval-samples", type=int, default=None, help="override the plan's eval split size")
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides, as for 'algt train'")


def run(args) -> int:
    # here, not at the top: the CLI imports every command to build its parser; torch loads only when one runs
    from rich.console import Console

    from algt.config import load_config
    from algt.fileio import make_directory
    from algt.pipeline import DEMO_PLANS, configs_dir, generate_demo_data, oracle_scores, train_and_evaluate, write_metrics
    from algt.report import write_demo_report

    console = Console()
    start = time.time()
    plan = DEMO_PLANS["quick" if args.quick else "full"]
    for flag, value in (("--workers", args.workers), ("--train-samples", args.train_samples),
                        ("--eval-samples", args.eval_samples)):
        if value is not None and value < 1:
            raise ValueError(f"{flag} must be >= 1, got {value}")
    config = args.config or str(configs_dir() / plan["config"])
    cfg = load_config(config, list(args.overrides))  # a bad config fails before anything is written
    out_dir = make_directory(args.out)
    train_dir, eval_dir = generate_demo_data(out_dir / "data", args.train_samples or plan["train_samples"],
                                             args.eval_samples or plan["eval_samples"], args.workers, console)
    result = train_and_evaluate(cfg, out_dir, train_dir, eval_dir, console, workers=args.workers)
    oracle = oracle_scores(result["annotations"], workers=args.workers)
    write_metrics(out_dir / "metrics.json", {"model": result["result"], "oracle_polyline20": oracle})
    console.print("[bold]4/4 report[/]")
    write_demo_report(out_dir, result, oracle, eval_dir)
    m = result["result"].overall
    console.print(
        f"[bold green]demo done[/] in {(time.time() - start) / 60:.1f} min: GEO P/R {m['geo_precision']:.3f}/"
        f"{m['geo_recall']:.3f}, TOPO P/R {m['topo_precision']:.3f}/{m['topo_recall']:.3f}, APLS {m['apls']:.3f}, "
        f"SDA@20/50 {m['sda@20']:.3f}/{m['sda@50']:.3f}, IoU {m['iou']:.3f} "
        f"(oracle APLS {oracle.overall['apls']:.3f}); report: {out_dir / 'report.md'}")
    return 0
