"""``algt map``: the lane graph of a whole aerial image, driving the successor model over it."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from algt.device import AMP_MODES, DEVICE_CHOICES, resolve_amp, select_device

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


class _MapHelp(argparse.RawDescriptionHelpFormatter):
    """``algt map --help`` with the mapping code's own defaults and rules filled in (``%(default)s``
    of a MapConfig setting, ``%(NAME)s`` of the names below). The flags of MapConfig settings
    default to None, MapConfig's value (:func:`algt.mapping.map_config`): reading the defaults
    when the parser is built would import the mapping code (numba, scipy, cv2: about a second)
    into every algt command."""

    def _get_help_string(self, action) -> str:  # the hook of argparse.ArgumentDefaultsHelpFormatter
        from algt.mapping import MapConfig, ModelDriver, OracleDriver  # only when the help is printed
        from algt.mapping.drive import MAP_AGGREGATION_RULES, SEEDING_RULES
        from algt.mapping.pipeline import ORACLE_SEEDING

        values = {"model_merge_radius": ModelDriver.default_merge_radius, "oracle_seeding": ORACLE_SEEDING,
                  "model_aggregation": ModelDriver.default_aggregation,
                  "oracle_aggregation": OracleDriver.default_aggregation,
                  "oracle_merge_radius": OracleDriver.default_merge_radius, "seeding_rules": " or ".join(SEEDING_RULES),
                  "aggregation_rules": " or ".join(MAP_AGGREGATION_RULES),
                  "model_upstream_step": ModelDriver.default_upstream_step,
                  "oracle_upstream_step": OracleDriver.default_upstream_step,
                  "model_lateral_offset": ModelDriver.default_lateral_offset,
                  "oracle_lateral_offset": OracleDriver.default_lateral_offset}
        defaults = {f.name: f.default for f in dataclasses.fields(MapConfig)}
        if action.default is None and action.dest in defaults:
            values["default"] = defaults[action.dest]
        text = action.help or ""
        for name, value in values.items():
            text = text.replace(f"%({name})s", str(value))
        return text


def add_arguments(parser) -> None:
    parser.formatter_class = _MapHelp
    parser.add_argument("image", help="aerial image (PNG, JPEG, TIFF or GeoTIFF)")
    parser.add_argument("--checkpoint", default=None, help="checkpoint written by 'algt train'")
    parser.add_argument("--oracle", action="store_true", help="drive with the GT successor graphs of --gt")
    parser.add_argument("--gt", default=None,
                        help="Full-LGP GT: annotations pickle {city: {split: {tile_id: graph}}} or a .gpickle (city px)")
    parser.add_argument("--out", required=True, help="output directory (resumes a run there)")
    parser.add_argument("--gsd", type=float, default=None, help="metres per pixel of IMAGE (default 0.15)")
    parser.add_argument("--tile-id", default=None, help="Full-LGP tile id city_i_X_Y (default: from the name)")
    parser.add_argument("--split", default="eval", help="split key of the Full-LGP pickle (default eval)")
    # MapConfig's settings: None is MapConfig's default, which MapConfig also checks
    parser.add_argument("--max-poses", type=int, help="pose budget (default %(default)s)")
    parser.add_argument("--seed-spacing", type=int, help="seed grid spacing in px (default %(default)s)")
    parser.add_argument("--seed-headings", type=int, help="headings per seed (default %(default)s)")
    parser.add_argument("--border-seeds", action=argparse.BooleanOptionalAction, default=None,
                        help="also candidate poses along the image border, facing in (default: on with --oracle, "
                             "where they find the lanes entering the image; off with a model, which sees mostly "
                             "padding there; docs/mapping.md)")
    parser.add_argument("--seeding", metavar="RULE",
                        help="%(seeding_rules)s; consensus: the grid poses only vote; seeds where their predictions "
                             "agree, leaves and paths kept while they agree. grid: every grid pose is a seed. "
                             "Default: %(default)s with --checkpoint, %(oracle_seeding)s with --oracle (which "
                             "predicts nothing off the lanes)")
    parser.add_argument("--seed-min-support", type=float,
                        help="consensus: lane support of a seed (the fraction of the grid poses seeing a place "
                             "that predict a lane through it in that direction; default %(default)s)")
    parser.add_argument("--leaf-min-support", type=float,
                        help="consensus: lane support a leaf needs to be driven on (default %(default)s)")
    parser.add_argument("--keep-min-support", type=float,
                        help="consensus: a predicted path is cut where its support drops below this "
                             "(default %(default)s; 0: no support cut)")
    parser.add_argument("--lane-min-prob", type=float,
                        help="consensus with a model that predicts lane masks (mask head or ego-lane "
                             "regressor): seeds, driven leaves and kept nodes need this lane probability, "
                             "the candidates' stitched context-lane masks (default %(default)s; 0: off)")
    parser.add_argument("--upstream-step", type=float,
                        help="px: a prediction whose start joins no mapped lane is also driven from this far "
                             "upstream (up to the image margin), so lanes entering the image are mapped from the "
                             "border (default %(model_upstream_step)s with a model, %(oracle_upstream_step)s with "
                             "--oracle, whose border poses see those lanes; 0: off)")
    parser.add_argument("--lateral-offset", type=float,
                        help="px: after the drive, the lanes mapped are also driven from this far to either side "
                             "(a lane width), where no lane is mapped and the lane masks say lane, so the inner "
                             "lanes of a wide road are mapped (default %(model_lateral_offset)s with a model, "
                             "%(oracle_lateral_offset)s with --oracle; 0: off)")
    parser.add_argument("--lateral-passes", type=int,
                        help="lateral passes, each from the lanes mapped by the ones before (default %(default)s)")
    parser.add_argument("--aggregation", metavar="RULE",
                        help="%(aggregation_rules)s (default %(model_aggregation)s with a model, "
                             "%(oracle_aggregation)s with --oracle); merge: the graph of the fused "
                             "predictions; field: lanes traced along the accumulated evidence of every prediction, "
                             "where several predictions agree (smooth, one way, each lane once; docs/mapping.md)")
    parser.add_argument("--merge-radius", type=float,
                        help="node fusion radius in px (default %(model_merge_radius)s with a model, whose "
                             "predictions of one lane from different poses lie a few px apart; "
                             "%(oracle_merge_radius)s with --oracle)")
    parser.add_argument("--batch-size", type=int, help="poses predicted at once (default %(default)s)")
    parser.add_argument("--device", default="auto", choices=DEVICE_CHOICES)
    parser.add_argument("--amp", default="auto", choices=AMP_MODES,
                        help="the model's mixed precision (fp16: CUDA only). auto (default): bf16 where the device "
                             "runs it natively (a CPU with AVX-512 BF16 or AMX, a CUDA GPU with bf16; there "
                             "1.3-1.5x faster, the map as good, docs/mapping.md), else none (float32)")
    parser.add_argument("--p-min", type=float, default=None, help="override postprocess.p_min")
    parser.add_argument("--d-max", type=float, default=None, help="override postprocess.d_max (pixels)")
    parser.add_argument("--tile-size", type=int, default=None,
                        help="map in overlapping tiles of this many px (read by windows: bounded memory, "
                             "resumable per tile, split over torchrun processes); default: tiles of 2048 px "
                             "for an image longer than 4096 px, else the whole image at once")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    # here, not at the top: the CLI imports every command to build its parser, and the mapping
    # code loads numba, scipy and (for a model) torch
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from algt.mapping.gt import gt_in_image_pixels, load_tile_gt
    from algt.mapping.pipeline import default_tile_id, map_config, map_image, score_map
    from algt.mapping.tiling import DEFAULT_TILE_SIZE, map_tiled, needs_tiling
    from algt.metrics import METRIC_LABELS
    from algt.metrics.full import FULL_METRIC_NAMES

    console = Console(stderr=True)
    if args.oracle == (args.checkpoint is not None):
        raise ValueError("give either --checkpoint CKPT or --oracle (with --gt)")
    if args.oracle and args.gt is None:
        raise ValueError("--oracle needs --gt (the GT graph to drive with)")
    config = map_config(oracle=args.oracle, seed_spacing=args.seed_spacing, seed_headings=args.seed_headings,
                        border_seeds=args.border_seeds,
                        merge_radius=args.merge_radius, max_poses=args.max_poses, batch_size=args.batch_size,
                        seeding=args.seeding, seed_min_support=args.seed_min_support,
                        leaf_min_support=args.leaf_min_support, keep_min_support=args.keep_min_support,
                        lane_min_prob=args.lane_min_prob, upstream_step=args.upstream_step,
                        lateral_offset=args.lateral_offset, lateral_passes=args.lateral_passes,
                        aggregation=args.aggregation)
    if not Path(args.image).is_file():
        raise FileNotFoundError(f"{args.image}: image not found")
    tile = args.tile_id or default_tile_id(args.image)
    tiled = needs_tiling(args.image, args.gsd, args.tile_size)
    if tiled:  # under torchrun: join the process group before the model picks its device
        from algt.distributed import init_distributed

        device = init_distributed(args.device)
    gt_city = load_tile_gt(args.gt, tile) if args.gt else None
    gt_image = gt_in_image_pixels(gt_city, tile) if gt_city is not None else None
    if args.oracle:
        from algt.mapping.drive import OracleDriver

        driver = OracleDriver(gt_image)
        identity = {"driver": "oracle", "gt": str(Path(args.gt).resolve())}
        precision = ""  # no model
    else:
        from algt.inference import load_predictor
        from algt.mapping.drive import ModelDriver

        if not tiled:
            device = select_device(args.device)
        model, postprocess, _ = load_predictor(args.checkpoint, device, args.p_min, args.d_max)
        amp = resolve_amp(args.amp, device)
        driver = ModelDriver(model, postprocess, device, amp)
        precision = f" ({'float32' if amp == 'none' else amp + ' autocast'} on {device.type})"
        identity = {"driver": "model", "checkpoint": str(Path(args.checkpoint).resolve()),
                    "p_min": args.p_min, "d_max": args.d_max, "amp": amp}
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
                      f"of mapping{precision} -> {args.out}")
    else:
        with Progress(*columns, console=console, transient=True, disable=args.no_progress) as bar:
            task = bar.add_task("map", total=config.max_poses, queued=0)
            summary = map_image(args.image, args.out, driver, gsd=args.gsd, tile=tile, split=args.split,
                                config=config, identity=identity, gt_overlay=gt_image,
                                progress=lambda done, queued: bar.update(task, completed=done, queued=queued))
        console.print(f"{summary['poses_driven']} poses ({'resumed, ' if summary['resumed'] else ''}"
                      f"{'complete' if summary['complete'] else 'budget spent'}), {summary['nodes']} nodes, "
                      f"{summary['edges']} edges in {summary['drive_seconds']:.1f} s of driving{precision} -> {args.out}")
    if gt_city is not None:
        metrics = score_map(args.out, gt_city)
        for name in FULL_METRIC_NAMES:
            print(f"{METRIC_LABELS[name]:15s} {metrics[name]:.4f}")
        print(f"{'APLS (all edges)':15s} {metrics['apls_all_edges']:.4f}   (the official search fails on "
              "targets of >1000 nodes, see 'algt evaluate --apls-search')")
    return 0
