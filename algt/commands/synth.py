"""``algt synth``: write the synthetic successor-LGP dataset (the embedded default)."""

from __future__ import annotations

from pathlib import Path

HELP = "write synthetic aerial successor-LGP samples (train or eval split) to a directory"
DESCRIPTION = """\
Builds road-network worlds (0.15 m/px), renders them as aerial images in one of the style presets
(austin, detroit, miami, paloalto, pittsburgh, washington) and cuts successor-LGP samples from
them exactly as the UrbanLaneGraph preparation does: six files per sample
(<id>-rgb.png, -rgb-context.png, -centerlines-sdf-context.png, -centerlines-sdf-ego-context.png,
-drivable.png, -graph.gpickle). The eval split also writes annotations.pickle
(R[city]["eval"][id] -> DiGraph, one city per style preset) for 'algt evaluate'. The same seed
gives byte-identical files; samples already complete are skipped.

examples:
  algt synth data/synth-train --samples 2000 --seed 0 --workers 2
  algt synth data/synth-eval --samples 300 --seed 1 --split eval --preview
  algt synth data/synth-eval --stats                # realism of the written graphs vs the real ones
  algt synth --stats --samples 600 --seed 3         # realism of freshly generated graphs
  algt synth --task full data/synth-full --tiles 4 --seed 0   # Full-LGP: whole worlds + GT graphs
  algt synth data/synth-real --samples 2000 --levers canopy,camera --lever-share 0.5

--levers switches on the renderer's realism levers (canopy: mature tree crowns over the lanes;
camera: the real crops' colour cast, haze, blur and JPEG; docs/real-imagery.md); --lever-share
cuts that share of each world's samples from its lever rendering and the rest from its plain one
(same poses and graphs). The levers change pixels only. --negative-share (train split) cuts about
that share of the samples at poses off every lane (30 px or more from any lane), with an empty
successor graph, so a model learns to predict nothing there (docs/mapping.md).

--task full writes a Full-LGP benchmark instead: per tile a whole rendered world
(<tile_id>-rgb.png, --size px square), its complete GT lane graph in city pixels
(<tile_id>-graph.gpickle; tile id city_i_X_Y with the tile's offset X, Y), plus
annotations_full_lgp.pickle for 'algt evaluate --task full' and tiles.json. Complete tiles are
skipped, so a killed run resumes; a tile whose PNG or graph is damaged (truncated) is written
again. --size is capped at 10000 px (docs/reliability.md).
"""


def add_arguments(parser) -> None:
    parser.add_argument("out_dir", nargs="?", help="output directory (optional with --stats)")
    parser.add_argument("--task", choices=("successor", "full"), default="successor",
                        help="successor-LGP samples (default) or whole Full-LGP tiles")
    parser.add_argument("--samples", type=int, default=1000, help="number of samples (default 1000)")
    parser.add_argument("--tiles", type=int, default=4, help="--task full: number of tiles (default 4)")
    parser.add_argument("--size", type=int, default=2304,
                        help="--task full: world size in px, 512 to 10000 (default 2304, the generator's world)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--split", choices=("train", "eval"), default="train")
    parser.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    parser.add_argument("--levers", default=None,
                        help="successor task: comma-separated realism levers of canopy,camera ('' = none; "
                             "default: the generator's DEFAULT_LEVERS)")
    parser.add_argument("--lever-share", type=float, default=None,
                        help="share of each world's samples cut from its lever rendering, 0-1 "
                             "(default: the generator's DEFAULT_LEVER_SHARE)")
    parser.add_argument("--negative-share", type=float, default=0.0,
                        help="train split: chance that a sample is cut at a pose off every lane, with an "
                             "empty successor graph, 0 to below 1 (default 0)")
    parser.add_argument("--preview", action="store_true",
                        help="also write OUT_DIR/preview.png: a contact sheet of 16 ROIs with their graphs")
    parser.add_argument("--stats", action="store_true",
                        help="print graph statistics vs the real annotations (median/IQR, KS)")
    parser.add_argument("--real", default=None,
                        help="real annotations pickle for --stats (default ../shared/urbanlanegraph/...)")


def run(args) -> int:
    # here, not at the top: the CLI imports every command to build its parser; torch loads only when one runs
    from rich.console import Console

    from algt.data.sample import list_samples, read_sample
    from algt.data.synthetic import generate_samples, write_split
    from algt.data.synthetic.generator import check_negative_share
    from algt.data.synthetic.render import check_lever_share, check_levers

    console = Console()
    if args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    levers = None if args.levers is None else check_levers(x for x in args.levers.split(",") if x)
    lever_share = None if args.lever_share is None else check_lever_share(args.lever_share)
    if args.task == "full":
        if levers or lever_share is not None:
            raise ValueError("--levers and --lever-share are for the successor task (--task full renders plain worlds)")
        if args.negative_share:
            raise ValueError("--negative-share is for the successor task's train split (--task full writes whole worlds)")
        from algt.data.synthetic.full import ANNOTATIONS_FILE, write_full_tiles

        if args.out_dir is None:
            raise ValueError("give an output directory for --task full")
        out = write_full_tiles(args.out_dir, args.tiles, args.seed, size=args.size, workers=args.workers)
        console.print(f"wrote {args.tiles} Full-LGP tiles ({args.size} px, seed {args.seed}) to {out}; "
                      f"annotations: {out / ANNOTATIONS_FILE}")
        return 0
    if args.out_dir is None and not args.stats:
        raise ValueError("give an output directory (or --stats to only print statistics)")
    if args.samples < 1:
        raise ValueError(f"--samples must be >= 1, got {args.samples}")
    try:
        negative_share = check_negative_share(args.negative_share, args.split)
    except ValueError as err:
        raise ValueError(f"--negative-share: {err}") from None
    out_dir = Path(args.out_dir) if args.out_dir else None
    if out_dir is not None and not (args.stats and out_dir.is_dir() and list_samples(out_dir)):
        write_split(out_dir, args.samples, args.seed, split=args.split, workers=args.workers, levers=levers,
                    lever_share=lever_share, negative_share=negative_share)
        console.print(f"wrote {args.samples} {args.split} samples (seed {args.seed}) to {out_dir}")
    if args.preview:
        from algt.data.synthetic.preview import contact_sheet
        from algt.fileio import atomic_write, png_bytes

        ids = list_samples(out_dir)[:16]
        sheet = contact_sheet([read_sample(out_dir, i, with_masks=False) for i in ids])
        path = out_dir / "preview.png"
        atomic_write(path, png_bytes(sheet, path))
        console.print(f"contact sheet: {path}")
    if args.stats:
        from rich.progress import track

        from algt.data.synthetic.stats import format_report, graph_statistics, load_real_graphs

        real = graph_statistics(load_real_graphs(args.real))
        if out_dir is not None:
            from algt.graph.io import load_graph_pickle

            graphs = [load_graph_pickle(out_dir / f"{i}-graph.gpickle")
                      for i in list_samples(out_dir)]
            source = str(out_dir)
        else:
            graphs = [s.graph for _, s in track(generate_samples(args.samples, args.seed, args.split),
                                                total=args.samples, description="generating", console=console)]
            source = f"{args.samples} generated (seed {args.seed}, {args.split})"
        console.print(f"realism: real eval annotations vs synthetic {source}")
        print(format_report(real, graph_statistics(graphs)))
        from algt.data.synthetic.render import DEFAULT_LEVERS
        from algt.data.synthetic.stats import element_statistics, format_elements

        print(format_elements(element_statistics(args.seed, worlds=2, split=args.split, levers=levers),
                              DEFAULT_LEVERS if levers is None else levers))
    return 0
