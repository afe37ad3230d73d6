"""``algt predict``: successor graphs from a trained model (a sample directory, one image, or many)."""

from __future__ import annotations

import glob
import json
from pathlib import Path

from algt.device import DEVICE_CHOICES, select_device

HELP = "predict successor graphs with a checkpoint: a benchmark submission, one image, or a folder of images"
DESCRIPTION = """\
With a sample directory: predict every sample and write a submission in the benchmark format
R[city][split][sample_id] -> DiGraph. The city (and split) of a sample come from the directory's
annotations.pickle when it has one, else the city is the sample id's prefix (austin_40_... ->
austin) and the split is --split.

With --image IMAGE (one) or --images DIR|GLOB (many; no GT needed): images of any size (PNG,
JPEG, GeoTIFF; --gsd m/px when not 0.15). The model sees the 512x512 context around a pose,
rotated so that the heading points up. The pose is --pose X Y HEADING (one image) or a row of
--poses CSV (header image,x,y,heading; one row per image file name); by default the image is
centred in the context with the ego at the bottom centre of its central 256x256 ROI, facing up
(for a 512x512 context crop exactly the ego of a sample). X, Y are pixels of the image (x right,
y down), HEADING degrees clockwise from up (0 up/north, 90 right/east). Writes one JSON per image:
the pose, the coordinate frame, the graph (nodes, node scores, edges), every path with its score
and the lanes (docs/outputs.md). Outputs go to --out, by default under ./runs/predict/ (never
next to the inputs).

A model file ending in .onnx (written by 'algt export') runs with onnxruntime on the CPU.

examples:
  algt predict runs/demo/train/checkpoint-last.pt runs/demo/data/eval --out submission.pickle --viz viz/
  algt evaluate submission.pickle runs/demo/data/eval/annotations.pickle
  algt predict runs/demo/train/checkpoint-last.pt --image runs/demo/data/eval/detroit_1_100000_000-rgb.png \\
      --out graph.json --viz crop-pred.png
  algt predict ckpt.pt --image area.tif --pose 1200 860 45 --out graph.json
  algt predict ckpt.pt --images 'photos/*.png' --poses poses.csv --out runs/photos --viz runs/photos/viz
  algt predict model.onnx --images crops/ --out runs/crops
"""


def add_arguments(parser) -> None:
    parser.add_argument("checkpoint", help="checkpoint written by 'algt train' (or a .onnx of 'algt export')")
    parser.add_argument("samples", nargs="?", default=None, help="sample directory (algt.data.sample format)")
    parser.add_argument("--image", default=None, help="one RGB image of any size")
    parser.add_argument("--images", default=None, help="a folder of images, or a glob pattern (quote it)")
    parser.add_argument("--pose", nargs=3, type=float, default=None, metavar=("X", "Y", "HEADING"),
                        help="--image: ego pixel x, y and heading (degrees clockwise from up)")
    parser.add_argument("--poses", default=None, help="--images: CSV with the header image,x,y,heading")
    parser.add_argument("--gsd", type=float, default=None, help="metres per pixel of the images (default 0.15)")
    parser.add_argument("--out", default=None,
                        help="submission pickle (samples), graph JSON (--image) or folder (--images); "
                             "default under ./runs/predict/")
    parser.add_argument("--viz", default=None, help="directory of figures (samples, --images) or one PNG (--image)")
    parser.add_argument("--split", default="eval", help="split key when there is no annotations.pickle")
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--device", default="auto", choices=DEVICE_CHOICES)
    parser.add_argument("--p-min", type=float, default=None, help="override postprocess.p_min")
    parser.add_argument("--d-max", type=float, default=None, help="override postprocess.d_max (pixels)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    # here, not at the top: the CLI imports every command to build its parser, and the model loads torch
    from rich.console import Console

    console = Console(stderr=True)
    modes = [m for m in (args.samples, args.image, args.images) if m is not None]
    if len(modes) != 1:
        raise ValueError("give one of: a sample directory, --image IMAGE, --images DIR|GLOB")
    if args.batch_size < 1:
        raise ValueError(f"--batch-size must be >= 1, got {args.batch_size}")
    if args.pose is not None and args.image is None:
        raise ValueError("--pose goes with --image (use --poses CSV with --images)")
    if args.poses is not None and args.images is None:
        raise ValueError("--poses goes with --images (use --pose X Y HEADING with --image)")
    if args.samples is not None:
        return _predict_samples(args, console)
    from algt.fileio import check_output_path, make_directory
    from algt.predictor import Predictor, read_poses_csv

    if args.image is not None:
        images = [Path(args.image)]
        if not images[0].is_file():
            raise FileNotFoundError(f"{args.image}: image not found")
        poses = {images[0].name: tuple(args.pose)} if args.pose else None
        out = check_output_path(args.out or Path("runs/predict") / f"{images[0].stem}.json")
        if args.viz:
            check_output_path(args.viz)
    else:
        images = _image_list(args.images)
        poses = read_poses_csv(args.poses) if args.poses else None
        out = make_directory(args.out or "runs/predict")
        if args.viz:
            make_directory(args.viz)
    predictor = Predictor.from_checkpoint(args.checkpoint, args.device, args.p_min, args.d_max)
    written = _write_predictions(predictor, images, poses, out, args, console)
    where = out if args.image is None else written[0]
    console.print(f"{len(written)} prediction(s) -> {where}" + (f", figures in {args.viz}" if args.viz else ""))
    return 0


def _image_list(spec: str):
    """A folder (its image files) or a glob pattern -> sorted paths; one line when none."""
    suffixes = {".png", ".jpg", ".jpeg", ".tif", ".tiff"}
    if Path(spec).is_dir():
        paths = sorted(p for p in Path(spec).iterdir() if p.suffix.lower() in suffixes and p.is_file())
    else:
        paths = sorted(Path(p) for p in glob.glob(spec) if Path(p).is_file())
    if not paths:
        raise FileNotFoundError(f"{spec}: no image files (PNG, JPEG, TIFF) there")
    stems = [p.stem for p in paths]
    if len(set(stems)) != len(stems):
        dup = next(s for s in stems if stems.count(s) > 1)
        raise ValueError(f"{spec}: two images named {dup}.* (their outputs would collide)")
    return paths


def _write_predictions(predictor, images, poses, out, args, console) -> list:
    # not at the top, as in run: torch and the mapping code load only when predicting
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from algt.fileio import atomic_write
    from algt.graph import CONTEXT_SIZE, ROI_SIZE
    from algt.mapping.geodata import coordinate_frame
    from algt.predictor import iter_predictions, prediction_to_json
    from algt.viz import render_prediction

    written = []
    crop = getattr(predictor.model, "input_crop", None)  # a model that sees only the ROI misses no context
    columns = (TextColumn("predict"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=True, disable=args.no_progress or len(images) < 2) as bar:
        task = bar.add_task("predict", total=len(images))
        for path, image, pred in iter_predictions(predictor, images, poses, args.gsd, args.batch_size):
            if min(image.rgb.shape[:2]) < CONTEXT_SIZE and not (crop and crop <= ROI_SIZE):
                size = f"{image.rgb.shape[1]}x{image.rgb.shape[0]}"
                console.print(f"[yellow]note: {path.name} is {size} px at 0.15 m/px, smaller than the "
                              f"{CONTEXT_SIZE}x{CONTEXT_SIZE} context: padded with black beyond the image "
                              "(less context: expect weaker predictions)")
            frame = coordinate_frame(image)
            frame.pop("description", None)
            if frame["kind"] == "crs":  # pixel coordinates; the transform maps pixel corners to the CRS
                frame["kind"] = "image_pixels"
            record = prediction_to_json(pred, path.name, image.source_size, frame)
            target = out if args.image is not None else Path(out) / f"{path.stem}.json"
            atomic_write(target, json.dumps(record))
            written.append(target)
            if args.viz:
                figure = args.viz if args.image is not None else Path(args.viz) / f"{path.stem}-pred.png"
                render_prediction(figure, pred.context, pred.roi_paths, pred.scores, pred.roi_graph, title=path.name)
            bar.advance(task)
    return written


def _predict_samples(args, console) -> int:
    # not at the top, as in run: torch and the mapping code load only when predicting
    from algt.data.sample import incomplete_samples, read_sample
    from algt.fileio import check_output_path, make_directory
    from algt.graph.io import save_benchmark_pickle
    from algt.inference import load_predictor
    from algt.pipeline import predict_directory, submission_keys, to_submission
    from algt.viz import render_prediction

    if args.out is None:
        raise ValueError("--out submission.pickle is required with a sample directory")
    check_output_path(args.out)  # every output is checked before the model runs
    if args.viz:
        make_directory(args.viz)
    device = select_device(args.device)
    model, postprocess, _ = load_predictor(args.checkpoint, device, args.p_min, args.d_max)
    skipped = incomplete_samples(args.samples)
    if skipped:
        console.print(f"[yellow]warning: {len(skipped)} incomplete sample(s) in {args.samples} have no graph file "
                      f"and are not predicted (e.g. {skipped[0]})")
    predictions = predict_directory(model, postprocess, args.samples, batch_size=args.batch_size, device=device,
                                    progress=not args.no_progress, console=console)
    keys = submission_keys(args.samples, predictions, args.split)
    save_benchmark_pickle(to_submission({sid: p["graph"] for sid, p in predictions.items()}, keys), args.out)
    if args.viz:
        for sid, pred in predictions.items():
            sample = read_sample(args.samples, sid, with_masks=False)
            render_prediction(Path(args.viz) / f"{sid}-pred.png", sample.rgb_context, pred["points"], pred["scores"],
                              pred["graph"], gt=sample.graph, title=sid)
    console.print(f"wrote {len(predictions)} predictions to {args.out}"
                  + (f" ({len(skipped)} incomplete sample(s) skipped)" if skipped else "")
                  + (f", figures in {args.viz}" if args.viz else ""))
    return 0
