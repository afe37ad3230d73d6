"""``algt export``: a checkpoint as an ONNX or TorchScript file for deployment."""

from __future__ import annotations

from pathlib import Path

from algt.export import EXPORT_FORMATS

HELP = "export a checkpoint's network to ONNX (onnxruntime) or TorchScript for deployment"
DESCRIPTION = """\
Writes the network of CHECKPOINT: (B, 3, 512, 512) float32 RGB context crops in [0, 1] (the
batch size is dynamic) -> pred_logits (B, Q) and pred_points (B, Q, n, 2) in normalised ROI
coordinates, plus context_mask / ego_mask logits for a model with lane masks. The model and
postprocess config travel in the file (ONNX metadata 'algt', TorchScript extra file algt.json),
so 'algt predict model.onnx ...' and 'algt map IMAGE --checkpoint model.onnx' run it with
onnxruntime; decoding the paths and building the graph stays in Python (docs/outputs.md).

examples:
  algt export runs/demo/train/checkpoint-last.pt --format onnx --out model.onnx
  algt predict model.onnx --images crops/ --out runs/crops
  algt export runs/demo/train/checkpoint-last.pt --format torchscript --out model.ts
"""


def add_arguments(parser) -> None:
    parser.add_argument("checkpoint", help="checkpoint written by 'algt train'")
    parser.add_argument("--format", default="onnx", choices=EXPORT_FORMATS, help="onnx (default) or torchscript")
    parser.add_argument("--out", required=True, help="output file (model.onnx, model.ts)")


def run(args) -> int:
    # here, not at the top: the CLI imports every command to build its parser; torch loads only when one runs
    from rich.console import Console

    from algt.export import export_checkpoint

    console = Console(stderr=True)
    if not Path(args.checkpoint).is_file():
        raise FileNotFoundError(f"{args.checkpoint}: checkpoint not found")
    with console.status(f"exporting {args.checkpoint} to {args.format} (a minute or two on a CPU)"):
        meta = export_checkpoint(args.checkpoint, args.out, args.format)
    console.print(f"{args.format}: outputs {', '.join(meta['outputs'])} -> {args.out}")
    return 0
