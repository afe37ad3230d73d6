"""``algt oracle``: the representation's upper bound on a ground-truth file."""

from __future__ import annotations

import math

from algt.config import DEFAULTS
from algt.graph import AGGREGATION_RULES, REPRESENTATIONS

HELP = "encode every GT graph's paths in a representation, decode, aggregate: the upper bound"
DESCRIPTION = """\
For every ground-truth graph: decompose it into maximal paths, encode each path as a polyline of
N points or a Bezier curve of degree N, decode it back, aggregate the paths into one graph and
write the result as a benchmark submission. Scoring it with 'algt evaluate' gives what a perfect
predictor of that representation could reach.

examples:
  algt oracle runs/demo/data/eval/annotations.pickle --representation polyline --points 20 --out oracle-poly20.pickle
  algt oracle runs/demo/data/eval/annotations.pickle --representation bezier --points 10 --d-max 8 \\
      --out oracle-bez10.pickle
  algt evaluate oracle-poly20.pickle runs/demo/data/eval/annotations.pickle
"""


def add_arguments(parser) -> None:
    d_max = DEFAULTS["postprocess"]["d_max"]

    parser.add_argument("gt", help="ground truth in the benchmark format R[city][split][id] -> DiGraph")
    parser.add_argument("--representation", choices=REPRESENTATIONS, default="polyline")
    parser.add_argument("--points", type=int, default=None,
                        help="polyline points (default 20) or Bezier degree (default 10)")
    parser.add_argument("--decode-points", type=int, default=20,
                        help="points sampled along each decoded Bezier curve (default 20)")
    parser.add_argument("--d-max", type=float, default=d_max,
                        help=f"aggregation merge radius in pixels (default {d_max})")
    parser.add_argument("--aggregation", choices=AGGREGATION_RULES, default="nearest",
                        help="merge rule: nearest (the method's, default) or divergence (splits where paths part)")
    parser.add_argument("--out", required=True, help="output submission pickle")


def run(args) -> int:
    # here, not at the top: the CLI imports every command to build its parser; torch loads only when one runs
    from rich.console import Console
    from rich.progress import track

    from algt.fileio import check_output_path
    from algt.graph.io import load_benchmark_pickle, save_benchmark_pickle
    from algt.graph.representation import Representation
    from algt.pipeline import oracle_submission

    console = Console()
    if args.points is not None and args.points < 2:  # as the config's model.points
        raise ValueError(f"--points must be >= 2, got {args.points}")
    if args.decode_points < 2:
        raise ValueError(f"--decode-points must be >= 2, got {args.decode_points}")
    if not 0 < args.d_max < math.inf:
        raise ValueError(f"--d-max must be > 0 px and finite, got {args.d_max}")
    representation = Representation(args.representation, args.points)  # --points None: its default
    check_output_path(args.out, inputs=[args.gt])
    gt_all = load_benchmark_pickle(args.gt)
    out, stats = oracle_submission(gt_all, representation, args.d_max, args.decode_points, args.aggregation,
                                   progress=lambda items: track(items, description="oracle", console=console))
    for city, sid, reason in stats["skipped"]:
        console.print(f"[yellow]skipped {city}/{sid}: {reason}")
    save_benchmark_pickle(out, args.out)
    written = stats["samples"] - len(stats["skipped"])
    console.print(
        f"wrote {written} samples to {args.out} ({representation.name}, n={representation.n}, d_max={args.d_max} px); "
        f"leaf count preserved {stats['kept_leaves'] / max(written, 1):.1%}, "
        f"split count preserved {stats['kept_splits'] / max(written, 1):.1%}"
    )
    return 0
