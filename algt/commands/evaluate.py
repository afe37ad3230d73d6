"""``algt evaluate``: score a submission with the benchmark's successor-LGP metrics."""

from __future__ import annotations

import json
import math

HELP = "score a submission pickle against annotations (UrbanLaneGraph successor-LGP, Full-LGP or Planning)"
DESCRIPTION = """\
Score PRED.pickle against GT.pickle (both R[city][split][sample_id] -> DiGraph, read through
the safe loader) with the official UrbanLaneGraph metrics, reproduced exactly: TOPO and GEO
precision/recall, APLS, SDA@20, SDA@50 and graph IoU. Pooling as the benchmark: NaN-ignoring
mean per city, then the unweighted mean over cities; a missing prediction scores 0.

--task full scores whole tiles (the benchmark's Full-LGP task): sample ids are tile ids
city_i_X_Y, graphs in city pixels; predicted nodes >= 50 px from every GT node are removed, the
tile offset (X, Y) is subtracted and the metrics without SDA are computed on a 5000x5000 area.
--task planning: on the same prepared tiles, 100 seeded random walks on the GT graph, routes
planned on both graphs, MMD / MED (pixels, lower is better) and SR (see algt.metrics.planning).
Limits (docs/reliability.md): --task full/planning refuse (exit 2, before any scoring) an
annotation without finite 'pos' or undirected, and a graph of more than 50000 nodes on one tile.
An undirected prediction is scored as the official evaluator does, with a warning (direction-
blind metrics; Planning routes along its edges both ways). --json must not be an input.

examples:
  algt evaluate ../shared/urbanlanegraph/example_submission_succ_lgp_eval.pickle \\
                ../shared/urbanlanegraph/annotations_successor_lgp_eval.pickle
  algt evaluate runs/demo/submission.pickle runs/demo/data/eval/annotations.pickle --json scores.json --workers 2
  algt evaluate runs/map/full_lgp.pickle data/full/annotations_full_lgp.pickle --task full   # after 'algt map'
"""



def add_arguments(parser) -> None:
    parser.add_argument("pred", metavar="PRED.pickle", help="submission pickle")
    parser.add_argument("gt", metavar="GT.pickle", help="annotation pickle")
    parser.add_argument("--split", default="eval", help="split to score (default: eval)")
    parser.add_argument("--task", choices=("successor", "full", "planning"), default="successor",
                        help="successor-LGP samples (default), Full-LGP tiles, or Planning on Full-LGP tiles")
    parser.add_argument("--seed", type=int, default=0, help="--task planning: seed of the random walks (default 0)")
    parser.add_argument("--apls-search", choices=("reference", "all"), default="reference",
                        help="reference: the official APLS (its restricted search on targets of "
                             ">1000 nodes fails on most whole tiles, scoring 0); all: search every edge")
    parser.add_argument("--json", metavar="OUT.json", help="write per-sample/per-city/overall JSON")
    parser.add_argument("--workers", type=int, default=1, help="worker processes (default: 1)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    # here, not at the top: the CLI imports every command to build its parser; torch loads only when one runs
    from rich.console import Console
    from rich.progress import Progress
    from rich.table import Table

    from algt.fileio import atomic_write, check_output_path
    from algt.graph.io import load_benchmark_pickle
    from algt.metrics import METRIC_LABELS, evaluate_submission
    from algt.metrics.evaluate import TASKS

    if args.workers < 1:
        raise ValueError("--workers must be >= 1")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    if args.json:
        check_output_path(args.json, inputs=[args.pred, args.gt])
    pred = load_benchmark_pickle(args.pred)
    gt = load_benchmark_pickle(args.gt)
    total = sum(len(s.get(args.split, {})) for s in gt.values())
    console = Console(stderr=True)
    with Progress(console=console, transient=True, disable=args.no_progress) as bar:
        task = bar.add_task("evaluating", total=total)
        result = evaluate_submission(gt, pred, split=args.split, workers=args.workers,
                                     progress=lambda n: bar.advance(task, n), task=args.task,
                                     apls_search=args.apls_search, planning_seed=args.seed)

    if total and result.counts["missing"] == total:  # nothing matched: a wrong file, not a zero score
        hint = next((w for w in result.warnings if "have no annotation" in w or "not strings" in w), "")
        raise ValueError(f"{args.pred}: none of the {total} annotated samples of split {args.split!r} has a "
                         f"prediction{f' ({hint})' if hint else ''}")

    def fmt(v):
        return "nan" if math.isnan(v) else f"{v:.6f}"

    title = {"successor": "successor-LGP", "full": "Full-LGP", "planning": f"Planning (seed {args.seed})"}[args.task]
    table = Table(title=f"UrbanLaneGraph {title}, split {args.split!r}")
    table.add_column("metric")
    for city in result.per_city:
        table.add_column(city, justify="right")
    table.add_column("overall", justify="right", style="bold")
    for m in TASKS[args.task]:
        table.add_row(METRIC_LABELS[m], *(fmt(result.per_city[c][m]) for c in result.per_city),
                      fmt(result.overall[m]))
    out = Console()
    out.width = max(out.width, 132)  # 9 columns of 6-decimal numbers stay readable
    out.print(table)
    for line in result.warnings:
        console.print(f"[yellow]warning: {line}")
    n_missing = sum(len(v) for v in result.missing.values())
    n_fail = sum(len(v) for v in result.failures.values())
    if n_missing or n_fail:
        scored = "scored as an empty graph" if args.task == "planning" else "scored 0"
        console.print(f"{n_missing} sample(s) without prediction ({scored}), {n_fail} failure(s)")
        for city, items in result.failures.items():
            for sample_id, reason in items.items():
                console.print(f"  {city}/{sample_id}: {reason}")
    n_sensitive = sum(len(v) for v in result.apls_order_sensitive.values())
    if n_sensitive and args.task != "planning":
        console.print(f"note: {n_sensitive} sample(s) have geometrically identical edges: the official "
                      "evaluator's APLS depends on its random edge order there and can differ between its "
                      "runs (listed under apls_order_sensitive in --json, with its possible values "
                      "under apls_possible)")
    if args.json:
        text = json.dumps(result.to_json(), indent=1, allow_nan=False)
        atomic_write(args.json, text)
        console.print(f"wrote {args.json}")
    return 0
