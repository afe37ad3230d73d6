"""CPU latency of the network in torch and in onnxruntime (an ``algt export`` ONNX file), side by side.

Times the network's forward on (B, 3, 512, 512) context crops (what ``algt export`` exports),
and ``Predictor.predict_many`` (crop cutting + network + decoding + aggregation) for both
runtimes, after warm-up runs; prints the median of --repeats and the largest output difference
between the runtimes. Without --checkpoint, a checkpoint of --config's model with random weights
is made (latency depends on the architecture, not on the weights).

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_export.py --threads 1 --batch 1 8
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from benchlib import median_time

REPO = Path(__file__).resolve().parents[1]


def _checkpoint(config: str, folder: Path) -> Path:
    from algt import models
    from algt.checkpoint import save_checkpoint
    from algt.config import load_config

    torch.manual_seed(0)
    cfg = load_config(config, ["model.pretrained=false"])
    path = folder / "random.pt"
    save_checkpoint(path, model=models.build_model(dict(cfg["model"])), optimizer=None, scheduler=None, step=0,
                    config=cfg)
    return path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", default=None, help="checkpoint (default: --config's model, random weights)")
    parser.add_argument("--config", default=str(REPO / "configs" / "demo.yaml"))
    parser.add_argument("--onnx", default=None, help="an exported model.onnx (default: exported here, timed)")
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 8])
    parser.add_argument("--threads", type=int, default=1, help="torch and onnxruntime intra-op threads")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--json", default=None, help="also write the results here")
    args = parser.parse_args()

    import algt
    from algt.export import OnnxModel, export_checkpoint
    from algt.inference import load_predictor

    torch.set_num_threads(args.threads)
    work = Path(tempfile.mkdtemp(prefix="bench-export-"))
    checkpoint = Path(args.checkpoint) if args.checkpoint else _checkpoint(args.config, work)
    onnx_path = Path(args.onnx) if args.onnx else work / "model.onnx"
    export_seconds = None
    if not args.onnx:
        t0 = time.perf_counter()
        export_checkpoint(checkpoint, onnx_path, "onnx")
        export_seconds = time.perf_counter() - t0
    model, postprocess, _ = load_predictor(str(checkpoint), torch.device("cpu"))
    ort_model = OnnxModel(onnx_path, threads=args.threads)
    runtimes = {"torch": algt.Predictor(model, postprocess), "onnxruntime": algt.Predictor(ort_model, postprocess)}
    rng = np.random.default_rng(0)
    rows = []
    for batch in args.batch:
        images = torch.rand(batch, 3, 512, 512, generator=torch.Generator().manual_seed(batch))
        crops = [rng.integers(0, 255, (512, 512, 3), dtype=np.uint8) for _ in range(batch)]
        with torch.no_grad():
            ref, out = model(images), ort_model(images)
        diff = max(float((out[k] - ref[k].float()).abs().max()) for k in out)
        row = {"batch": batch, "max_abs_diff": diff}
        for name, predictor in runtimes.items():
            with torch.no_grad():
                net = median_time(lambda: predictor.model(images), args.repeats, warmup=2)
                full = median_time(lambda: predictor.predict_many(crops, batch_size=batch), args.repeats, warmup=2)
            row[f"{name}_network_ms"] = 1000 * net / batch
            row[f"{name}_predict_ms"] = 1000 * full / batch
        rows.append(row)
    print(f"checkpoint {checkpoint} ({'random weights of ' + args.config if not args.checkpoint else 'given'}), "
          f"{args.threads} thread(s), median of {args.repeats}; torch {torch.__version__}, "
          f"onnxruntime {__import__('onnxruntime').__version__}"
          + (f"; export took {export_seconds:.0f} s" if export_seconds else ""))
    print("| batch | torch network ms/crop | onnxruntime network ms/crop | torch predict ms/crop | "
          "onnxruntime predict ms/crop | max abs output diff |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['batch']} | {r['torch_network_ms']:.1f} | {r['onnxruntime_network_ms']:.1f} | "
              f"{r['torch_predict_ms']:.1f} | {r['onnxruntime_predict_ms']:.1f} | {r['max_abs_diff']:.1e} |")
    if args.json:
        Path(args.json).write_text(json.dumps({"export_seconds": export_seconds, "threads": args.threads,
                                               "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
