"""``algt demo``: the main job on the embedded synthetic dataset, end to end on the CPU."""

from __future__ import annotations

import time

from algt.commands import add_plan_arguments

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
  algt demo --config configs/demo-real.yaml --out runs/demo-real   # the model for real imagery (half its
                                  # train images rendered with the realism levers; docs/real-imagery.md)
  algt demo --config configs/demo-map.yaml --out runs/demo-map     # the model for 'algt map' (eight times
                                  # the steps, about two hours; docs/mapping.md)
"""


def add_arguments(parser) -> None:
    parser.add_argument("--out", default="runs/demo", help="report directory (default runs/demo)")
    parser.add_argument("--quick", action="store_true", help="the ~3 minute version (400 + 50 samples, 640 steps at 96 px)")
    parser.add_argument("--config", default=None, help="training config (default configs/demo.yaml)")
    add_plan_arguments(parser)
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides, as for 'algt train'")


def run(args) -> int:
    # here, not at the top: the CLI imports every command to build its parser; torch loads only when one runs
    from rich.console import Console

    from algt.pipeline import oracle_scores, start_demo_run, train_and_evaluate, write_metrics
    from algt.report import write_demo_report

    console = Console()
    start = time.time()
    _, cfg, out_dir, train_dir, eval_dir = start_demo_run(args, console)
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
