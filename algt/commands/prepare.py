"""``algt prepare``: UrbanLaneGraph successor-LGP samples from the raw dataset."""

from __future__ import annotations

from algt.data.urbanlanegraph import CITIES, SPLITS

HELP = "turn the raw UrbanLaneGraph dataset of one city/split into successor-LGP samples"
DESCRIPTION = """\
Reads <root>/<city>/<city>.png, <city>_centerlines.png, <city>_drivable.png and the tile graphs
<root>/<city>/tiles/<split>/*.gpickle, walks every tile graph from its start nodes as the
benchmark's own preparation does, and writes one sample per accepted walk pose into OUT_DIR
(<tile>_<walk>_<step>-rgb.png, -rgb-context.png, -centerlines-sdf-context.png,
-centerlines-sdf-ego-context.png, -drivable.png, -graph.gpickle). --split eval also writes
OUT_DIR/annotations.pickle in the benchmark format (cities already in it are kept).

Memory stays bounded: each city image is decoded once into an uncompressed cache
(OUT_DIR/.cache/ or --cache-dir; about 4 bytes per pixel for RGB, 1 for masks) and crops are
read from it. Runs are seeded and resumable: rerunning the same command skips complete samples
and gives the same result as an uninterrupted run.

examples:
  algt prepare /data/urbanlanegraph data/ulg/austin/train --city austin --split train --workers 2
  algt prepare /data/urbanlanegraph data/ulg/eval --city detroit --split eval --max-samples 500
  algt prepare /data/urbanlanegraph data/paloalto/test --city paloalto --split test
  algt prepare /data/urbanlanegraph data/ulg/eval --city miami --split eval --cache-dir /scratch/ulg-cache
"""


def add_arguments(parser) -> None:
    parser.add_argument("root", help="raw UrbanLaneGraph root holding <city>/ directories")
    parser.add_argument("out_dir", help="sample directory to write (created; resumed if it exists)")
    parser.add_argument("--city", required=True, help=f"city name ({', '.join(CITIES)})")
    parser.add_argument("--split", required=True, choices=SPLITS,
                        help="tiles/<split>/ of the raw dataset (test: only where the tiles are present)")
    parser.add_argument("--workers", type=int, default=1, help="worker processes over tiles (default 1)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of walks and pose noise (default 0)")
    parser.add_argument("--max-samples", type=int, default=None,
                        help="cap on sample attempts for this city/split, spread evenly over its walks "
                             "(default: no cap)")
    parser.add_argument("--cache-dir", default=None,
                        help="where decoded city images are cached (default OUT_DIR/.cache)")


def run(args) -> int:
    # here, not at the top: the CLI imports every command to build its parser; torch loads only when one runs
    from rich.console import Console
    from rich.table import Table

    from algt.data.urbanlanegraph import prepare_city

    if args.workers < 1:
        raise ValueError(f"--workers must be at least 1, got {args.workers}")
    if args.max_samples is not None and args.max_samples < 1:
        raise ValueError(f"--max-samples must be at least 1, got {args.max_samples}")
    if args.seed < 0:
        raise ValueError(f"--seed must be non-negative, got {args.seed}")
    console = Console()
    stats = prepare_city(args.root, args.out_dir, args.city, args.split, seed=args.seed,
                         workers=args.workers, max_samples=args.max_samples,
                         cache_dir=args.cache_dir, console=console)

    table = Table(title=f"algt prepare {args.city}/{args.split} -> {args.out_dir}", show_header=False)
    table.add_row("tiles", str(stats.tiles))
    for reason, n in sorted(stats.skipped_tiles.items()):
        table.add_row("  skipped tiles", f"{n}  ({reason})")
    table.add_row("walks", f"{stats.walks}  ({stats.looped_walks} ended at a revisited node)")
    table.add_row("sample attempts", str(stats.attempts))
    table.add_row("samples written", str(stats.written))
    table.add_row("samples already complete", str(stats.existing))
    for reason, n in sorted(stats.rejected.items()):
        table.add_row("  rejected", f"{n}  ({reason})")
    console.print(table)
    if stats.written + stats.existing == 0:
        raise ValueError(f"{args.root}: no sample was written for {args.city}/{args.split} ({stats.tiles} tiles, "
                         f"{stats.attempts} attempts; see the skipped tiles and rejections above)")
    if args.split in ("eval", "test"):
        console.print(f"annotations: {args.out_dir}/annotations.pickle")
    return 0
