"""``algt map``: the lane graph of a whole aerial image, driving the successor model over it."""

from __future__ import annotations

HELP = "lane graph of a whole aerial image: drive the successor model, merge, write Full-LGP/GeoPackage/overlay"
DESCRIPTION = """\
Drives the successor model over IMAGE (any size; resampled to the model's 0.15 m/px): each
pose's rotated 512x512 context crop is predicted (batched), the successor graph is mapped back
to the image and merged into one directed graph (nodes within --merge-radius px fused,
positions averaged); the new leaves become the next poses, until no pose is left or
--max-poses were driven. Seeding (--seeding consensus, the default for a model): the poses of a grid
(--seed-spacing px, --seed-headings each) are predicted first only to vote; the seeds are where
their predictions agree (a lane support map, --seed-min-support), leaves are driven on and
predicted paths kept only while that support holds (--leaf-min-support, --keep-min-support)
and, for a model with lane masks, while the candidates' stitched lane mask holds (--lane-min-prob).
--seeding grid (the default for --oracle) seeds every grid pose and merges every prediction
whole. A killed run resumes from DIR/map-state.pkl.

Writes DIR/full_lgp.pickle (the benchmark's Full-LGP format {city: {split: {tile_id: DiGraph}}},
city pixels), DIR/graph.gpkg (GeoPackage: layers lanes, edges, nodes; in the CRS of a GeoTIFF,
else in the image's pixels as a local frame), for a GeoTIFF also DIR/graph.geojson (RFC 7946: the
lanes in WGS84 lon/lat), DIR/overlay.png (legend, scale bar) and DIR/summary.json (poses, nodes,
time, coordinate_frame); docs/outputs.md.
PNG/JPEG are plain pixels: give their resolution with --gsd (m/px, default 0.15). A GeoTIFF
(north-up, square pixels, read with rasterio) gives its resolution and CRS; --gsd overrides the
resolution. The tile id (city_i_X_Y) comes from the image name (as 'algt synth --task full'
writes them) or --tile-id. With --oracle the GT successor graphs of --gt replace the model
(the aggregation's upper bound); with --gt the Full-LGP metrics are printed.

Limits (docs/reliability.md): IMAGE at most 2^30 px (from its header, before decoding) and
20000x20000 px once at 0.15 m/px; a truncated or corrupt image is an error. One run at a time
per DIR (DIR/.algt.lock); DIR/map-state.pkl resumes only from the same image, checkpoint and GT
bytes and the same settings. Outputs must not be inputs, directories or devices.

An image longer than 4096 px (or any image, with --tile-size PX) is mapped in overlapping tiles
(2048 px cores, 256 px overlap) read by windows, so memory stays bounded; each tile's graph is
kept in DIR/tiles/ (a killed run resumes per tile) and the tiles are stitched into one graph
without seams. Under torchrun the tiles are spread over the processes (rank r maps tiles r::N,
rank 0 stitches); any number of processes gives the graph of one (docs/mapping-scale.md).

examples:
  algt synth --task full data/full --tiles 1 --seed 0
  algt map data/full/austin_0_39178_3232-rgb.png --checkpoint runs/demo/train/checkpoint-last.pt \\
      --out runs/map --gt data/full/annotations_full_lgp.pickle
  algt map data/full/austin_0_39178_3232-rgb.png --oracle --gt data/full/annotations_full_lgp.pickle --out runs/map-oracle
  algt map photo.jpg --checkpoint ckpt.pt --gsd 0.3 --out runs/photo
  algt evaluate runs/map/full_lgp.pickle data/full/annotations_full_lgp.pickle --task full
  torchrun --nproc_per_node 2 -m algt map big.tif --checkpoint ckpt.pt --out runs/big --tile-size 2048
"""


def add_arguments(parser) -> None:
    parser.add_argument("image", help="aerial image (PNG, JPEG, TIFF or GeoTIFF)")
    parser.add_argument("--checkpoint", default=None, help="checkpoint written by 'algt train'")
    parser.add_argument("--oracle", action="store_true", help="drive with the GT successor graphs of --gt")
    parser.add_argument("--gt", default=None,
                        help="Full-LGP GT: annotations pickle {city: {split: {tile_id: graph}}} or a .gpickle (city px)")
    parser.add_argument("--out", required=True, help="output directory (resumes a run there)")
    parser.add_argument("--gsd", type=float, default=None, help="metres per pixel of IMAGE (default 0.15)")
    parser.add_argument("--tile-id", default=None, help="Full-LGP tile id city_i_X_Y (default: from the name)")
    parser.add_argument("--split", default="eval", help="split key of the Full-LGP pickle (default eval)")
    parser.add_argument("--max-poses", type=int, default=20000, help="pose budget (default 20000)")
    parser.add_argument("--seed-spacing", type=int, default=96, help="seed grid spacing in px (default 96)")
    parser.add_argument("--seed-headings", type=int, default=8, help="headings per seed (default 8)")
    parser.add_argument("--seeding", default=None, choices=("consensus", "grid"),
                        help="consensus (the default with --checkpoint): the grid poses only vote; seeds where "
                             "their predictions agree, leaves and paths kept while they agree. grid (the default "
                             "with --oracle, which predicts nothing off the lanes): every grid pose is a seed")
    parser.add_argument("--seed-min-support", type=float, default=0.065,
                        help="consensus: lane support of a seed (the fraction of the grid poses seeing a place "
                             "that predict a lane through it in that direction; default 0.065)")
    parser.add_argument("--leaf-min-support", type=float, default=0.05,
                        help="consensus: lane support a leaf needs to be driven on (default 0.05)")
    parser.add_argument("--keep-min-support", type=float, default=0.01,
                        help="consensus: a predicted path is cut where its support drops below this "
                             "(default 0.01; 0: no support cut)")
    parser.add_argument("--lane-min-prob", type=float, default=0.3,
                        help="consensus with a model that predicts lane masks (mask head or ego-lane "
                             "regressor): seeds, driven leaves and kept nodes need this lane probability, "
                             "the candidates' stitched context-lane masks (default 0.3; 0: off)")
    parser.add_argument("--aggregation", default="merge", choices=("merge", "field"),  # MapConfig checks it too
                        help="merge (default): the graph of the fused predictions; field: lanes traced along the "
                             "accumulated evidence of every prediction (smooth, one way, each lane once, nodes every "
                             "13 px; docs/mapping.md)")
    parser.add_argument("--merge-radius", type=float, default=None,
                        help="node fusion radius in px (default 10 with a model, whose predictions of one "
                             "lane from different poses lie a few px apart; 6 with --oracle)")
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))
    parser.add_argument("--p-min", type=float, default=None, help="override postprocess.p_min")
    parser.add_argument("--d-max", type=float, default=None, help="override postprocess.d_max (pixels)")
    parser.add_argument("--tile-size", type=int, default=None,
                        help="map in overlapping tiles of this many px (read by windows: bounded memory, "
                             "resumable per tile, split over torchrun processes); default: tiles of 2048 px "
                             "for an image longer than 4096 px, else the whole image at once")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    import json
    from pathlib import Path

    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from algt.mapping import MapConfig, ModelDriver, OracleDriver, default_tile_id, gt_in_image_pixels, map_image
    from algt.mapping.gt import load_tile_gt

    console = Console(stderr=True)
    if args.oracle == (args.checkpoint is not None):
        raise ValueError("give either --checkpoint CKPT or --oracle (with --gt)")
    if args.oracle and args.gt is None:
        raise ValueError("--oracle needs --gt (the GT graph to drive with)")
    if args.max_poses < 1 or args.batch_size < 1:
        raise ValueError("--max-poses and --batch-size must be >= 1")
    for name in ("seed_min_support", "leaf_min_support", "keep_min_support", "lane_min_prob"):
        if not 0 <= getattr(args, name) <= 1:
            raise ValueError(f"--{name.replace('_', '-')} must be in [0, 1] (a fraction), got {getattr(args, name)}")
    if args.merge_radius is not None and not 0 < args.merge_radius < float("inf"):
        raise ValueError(f"--merge-radius must be > 0 px and finite, got {args.merge_radius}")
    if not Path(args.image).is_file():
        raise FileNotFoundError(f"{args.image}: image not found")
    tile = args.tile_id or default_tile_id(args.image)
    from algt.mapping.tiling import DEFAULT_TILE_SIZE, map_tiled, needs_tiling

    tiled = needs_tiling(args.image, args.gsd, args.tile_size)
    if tiled:  # under torchrun: join the process group before the model picks its device
        from algt.distributed import init_distributed

        init_distributed(args.device)
    gt_city = load_tile_gt(args.gt, tile) if args.gt else None
    gt_image = gt_in_image_pixels(gt_city, tile) if gt_city is not None else None
    config = MapConfig(seed_spacing=args.seed_spacing, seed_headings=args.seed_headings,
                       merge_radius=args.merge_radius, max_poses=args.max_poses, batch_size=args.batch_size,
                       seeding=args.seeding or ("grid" if args.oracle else "consensus"),
                       seed_min_support=args.seed_min_support,
                       leaf_min_support=args.leaf_min_support, keep_min_support=args.keep_min_support,
                       lane_min_prob=args.lane_min_prob, aggregation=args.aggregation)
    if args.oracle:
        driver = OracleDriver(gt_image)
        identity = {"driver": "oracle", "gt": str(Path(args.gt).resolve())}
    else:
        import torch

        from algt.inference import load_predictor

        use_cuda = torch.cuda.is_available() if args.device == "auto" else args.device == "cuda"
        device = torch.device("cuda" if use_cuda else "cpu")
        model, postprocess, _ = load_predictor(args.checkpoint, device, args.p_min, args.d_max)
        driver = ModelDriver(model, postprocess, device)
        identity = {"driver": "model", "checkpoint": str(Path(args.checkpoint).resolve()),
                    "p_min": args.p_min, "d_max": args.d_max}
        if args.gt:  # an input too: no output may replace it
            identity["gt"] = str(Path(args.gt).resolve())

    columns = (TextColumn("map"), BarColumn(), TextColumn("{task.completed} poses, {task.fields[queued]} queued"),
               TimeElapsedColumn())
    if tiled:
        summary = map_tiled(args.image, args.out, driver, gsd=args.gsd, tile=tile, split=args.split, config=config,
                            identity=identity, gt_overlay=gt_image, tile_size=args.tile_size or DEFAULT_TILE_SIZE,
                            progress=not args.no_progress)
        if summary is None:
            return 0  # torchrun: rank 0 stitches and reports
        t = summary["tiling"]
        console.print(f"{t['tiles']} tiles ({t['tiles_resumed']} resumed) on {t['ranks']} process(es), "
                      f"{summary['nodes']} nodes, {summary['edges']} edges in {summary['drive_seconds']:.1f} s "
                      f"of mapping -> {args.out}")
    else:
        with Progress(*columns, console=console, transient=True, disable=args.no_progress) as bar:
            task = bar.add_task("map", total=args.max_poses, queued=0)
            summary = map_image(args.image, args.out, driver, gsd=args.gsd, tile=tile, split=args.split,
                                config=config, identity=identity, gt_overlay=gt_image,
                                progress=lambda done, queued: bar.update(task, completed=done, queued=queued))
        console.print(f"{summary['poses_driven']} poses ({'resumed, ' if summary['resumed'] else ''}"
                      f"{'complete' if summary['complete'] else 'budget spent'}), {summary['nodes']} nodes, "
                      f"{summary['edges']} edges in {summary['drive_seconds']:.1f} s of driving -> {args.out}")
    if gt_city is not None:
        from algt.fileio import atomic_write
        from algt.graph.io import load_benchmark_pickle
        from algt.metrics import METRIC_LABELS, graph_arrays
        from algt.metrics.full import FULL_METRIC_NAMES, evaluate_full_arrays

        pred = load_benchmark_pickle(Path(args.out) / "full_lgp.pickle")
        city = summary["city"]
        g, p = graph_arrays(gt_city, "GT"), graph_arrays(pred[city][args.split][tile], "map")
        metrics = evaluate_full_arrays(g, p, tile)
        from algt.metrics.apls import apls
        from algt.metrics.full import prepare_full_lgp

        metrics["apls_all_edges"] = apls(*prepare_full_lgp(g, p, tile), search="all")
        for name in FULL_METRIC_NAMES:
            print(f"{METRIC_LABELS[name]:15s} {metrics[name]:.4f}")
        print(f"{'APLS (all edges)':15s} {metrics['apls_all_edges']:.4f}   (the official search fails on "
              "targets of >1000 nodes, see 'algt evaluate --apls-search')")
        summary["full_lgp_metrics"] = metrics
        atomic_write(Path(args.out) / "summary.json", json.dumps(summary, indent=1))
    return 0
