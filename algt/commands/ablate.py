"""``algt ablate``: the method's ablation table at demo scale on the synthetic dataset."""

from __future__ import annotations

import json

from algt.commands import add_plan_arguments

HELP = "rerun the demo-scale training per representation (and backbone): an ablation table"
DESCRIPTION = """\
Trains the demo configuration once per variant on the same synthetic train split, scores each
on the same eval split with the official metrics, and writes ablation.md (rows = variants, in
the layout of the method's ablation table), ablation.json and one run directory per variant.

Variants: polyline-20 and Bezier-10 with the demo backbone; with --backbones also the other
backbones that fit a CPU (BACKBONE_VARIANTS below).

examples:
  algt ablate --out runs/ablation            # polyline vs Bezier, ~2x the demo's time
  algt ablate --out runs/ablation --quick    # a few minutes
  algt ablate --out runs/ablation --backbones
"""

# The point refinement moves points on the path, which a Bézier's control points are not: both
# representations are compared without it.
REPRESENTATION_VARIANTS = {
    "polyline-20": ["model.representation=polyline", "model.points=20", "model.refine_points=false"],
    "bezier-10": ["model.representation=bezier", "model.points=10", "model.refine_points=false"],
}
# Backbones small enough for a CPU run at demo scale (the paper's resnet50 / vit_b_16 /
# pspnet+resnet50 are in configs/paper/ for GPUs).
BACKBONE_VARIANTS = {
    "resnet18": ["model.backbone=resnet18", "model.pretrained=false", "model.frozen_stages=null",
                 "model.output_stride=null"],
    "efficientnet_lite0": ["model.backbone=efficientnet_lite0", "model.pretrained=true"],
    # the regressor predicts the masks itself (no mask head) and gives no fine maps to refine from
    "pspnet-r18": ["model.backbone=pspnet-r18", "model.pretrained=false", "model.output_stride=32",
                   "model.frozen_stages=null", "model.mask_head=false", "model.exist_features=query",
                   "model.refine_points=false"],
}


def add_arguments(parser) -> None:
    parser.add_argument("--out", default="runs/ablation", help="output directory (default runs/ablation)")
    parser.add_argument("--quick", action="store_true", help="the quick demo scale")
    parser.add_argument("--backbones", action="store_true", help="also vary the backbone (polyline-20)")
    parser.add_argument("--config", default=None, help="training config (default: the demo's)")
    add_plan_arguments(parser)
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides for every variant")


def run(args) -> int:
    # here, not at the top: the CLI imports every command to build its parser; torch loads only when one runs
    from rich.console import Console

    from algt.config import load_config
    from algt.fileio import atomic_write, make_directory
    from algt.metrics import METRIC_LABELS, METRIC_NAMES
    from algt.pipeline import start_demo_run, train_and_evaluate, write_metrics

    console = Console()
    config, _, out_dir, train_dir, eval_dir = start_demo_run(args, console)
    variants = dict(REPRESENTATION_VARIANTS)
    if args.backbones:
        variants.update({f"polyline-20, {k}": REPRESENTATION_VARIANTS["polyline-20"] + v
                         for k, v in BACKBONE_VARIANTS.items()})
    results = {}
    for name, overrides in variants.items():
        console.rule(f"variant {name}")
        cfg = load_config(config, list(args.overrides) + overrides)
        run_dir = out_dir / name.replace(", ", "_")
        make_directory(run_dir)
        result = train_and_evaluate(cfg, run_dir, train_dir, eval_dir, console, args.workers)["result"]
        write_metrics(run_dir / "metrics.json", {"model": result})
        results[name] = result.overall
        atomic_write(out_dir / "ablation.json", json.dumps(results, indent=1))
    rows = ["| variant | " + " | ".join(METRIC_LABELS[k] for k in METRIC_NAMES) + " |", "|---|" + "---:|" * len(METRIC_NAMES)]
    for name, m in results.items():
        rows.append(f"| {name} | " + " | ".join(f"{m[k]:.3f}" for k in METRIC_NAMES) + " |")
    atomic_write(out_dir / "ablation.md", "# algt ablation (synthetic eval split)\n\n" + "\n".join(rows) + "\n")
    console.print("\n".join(rows))
    if {"polyline-20", "bezier-10"} <= set(results):
        better = [METRIC_LABELS[k] for k in METRIC_NAMES if results["polyline-20"][k] > results["bezier-10"][k]]
        console.print(f"polyline-20 beats Bezier-10 on {len(better)}/{len(METRIC_NAMES)} metrics: {', '.join(better)}")
    return 0
