"""``algt predict``: successor graphs from a trained checkpoint (a sample directory or one crop)."""

from __future__ import annotations

import json

HELP = "predict successor graphs with a checkpoint: a benchmark submission, or one image"
DESCRIPTION = """\
With a sample directory: predict every sample and write a submission in the benchmark format
R[city][split][sample_id] -> DiGraph. The city (and split) of a sample come from the directory's
annotations.pickle when it has one, else the city is the sample id's prefix (austin_40_... ->
austin) and the split is --split.
With --image: one 512x512 RGB context crop (ego at the bottom centre of its central 256x256 ROI,
facing up); a 256x256 ROI crop is padded to a 512 context with black. Writes the graph as JSON.

examples:
  algt predict runs/demo/checkpoint-best.pt data/val --out submission.pickle --viz viz/
  algt evaluate submission.pickle data/val/annotations.pickle
  algt predict runs/demo/checkpoint-best.pt --image crop.png --out graph.json --viz crop-pred.png
"""


def add_arguments(parser) -> None:
    parser.add_argument("checkpoint", help="checkpoint written by 'algt train'")
    parser.add_argument("samples", nargs="?", default=None, help="sample directory (algt.data.sample format)")
    parser.add_argument("--image", default=None, help="one RGB context crop (512x512, or a 256x256 ROI)")
    parser.add_argument("--out", default=None, help="submission pickle (samples) or graph JSON (--image)")
    parser.add_argument("--viz", default=None, help="directory of figures (samples) or one PNG (--image)")
    parser.add_argument("--split", default="eval", help="split key when there is no annotations.pickle")
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))
    parser.add_argument("--p-min", type=float, default=None, help="override postprocess.p_min")
    parser.add_argument("--d-max", type=float, default=None, help="override postprocess.d_max (pixels)")


def run(args) -> int:
    from pathlib import Path

    import torch
    from rich.console import Console

    from algt.data.sample import incomplete_samples, read_sample
    from algt.fileio import atomic_write, check_output_path, make_directory
    from algt.graph import ROI_SIZE
    from algt.graph.io import graph_to_json, save_benchmark_pickle
    from algt.inference import load_predictor
    from algt.pipeline import predict_directory, predict_image, read_context_image, submission_keys, to_submission
    from algt.viz import render_prediction

    console = Console(stderr=True)
    if (args.samples is None) == (args.image is None):
        raise ValueError("give either a sample directory or --image (not both)")
    if args.batch_size < 1:
        raise ValueError(f"--batch-size must be >= 1, got {args.batch_size}")
    if args.samples is not None and args.out is None:
        raise ValueError("--out submission.pickle is required with a sample directory")
    # every output is checked before the model runs: a bad path fails in a second, not after the work
    out = args.out or (str(Path(args.image).with_suffix(".graph.json")) if args.image else None)
    check_output_path(out)
    if args.viz and args.image is not None:
        check_output_path(args.viz)  # one figure
    elif args.viz:
        make_directory(args.viz)  # a figure per sample
    use_cuda = torch.cuda.is_available() if args.device == "auto" else args.device == "cuda"
    device = torch.device("cuda" if use_cuda else "cpu")
    model, postprocess, _ = load_predictor(args.checkpoint, device, args.p_min, args.d_max)

    if args.image is not None:
        context, note = read_context_image(args.image)
        if note and not (model.input_crop and model.input_crop <= ROI_SIZE):  # a model that sees only the ROI loses nothing
            console.print(f"[yellow]{note}")
        pred = predict_image(model, postprocess, context, device)
        atomic_write(out, json.dumps(graph_to_json(pred["graph"])))
        if args.viz:
            render_prediction(args.viz, context, pred["points"], pred["scores"], pred["graph"], title=Path(args.image).name)
        console.print(f"{pred['graph'].number_of_nodes()} nodes, {pred['graph'].number_of_edges()} edges -> {out}")
        return 0

    skipped = incomplete_samples(args.samples)
    if skipped:
        console.print(f"[yellow]warning: {len(skipped)} incomplete sample(s) in {args.samples} have no graph file "
                      f"and are not predicted (e.g. {skipped[0]})")
    predictions = predict_directory(model, postprocess, args.samples, batch_size=args.batch_size, device=device,
                                    console=console)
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
