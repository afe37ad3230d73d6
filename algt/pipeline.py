"""The pipelines behind the commands, without their argument parsing.

* predicting: :func:`predict_directory` (every sample of a directory, the one batching and
  decoding path: :func:`algt.engine.predict_loader`), :func:`predict_image` (one crop) and
  :func:`to_submission` (the benchmark's ``R[city][split][sample_id]`` layout);
* scoring: :func:`score_graphs` (predicted graphs against benchmark-format annotations);
* the representation's upper bound: :func:`oracle_graph`, :func:`oracle_submission`,
  :func:`oracle_scores`;
* the demo's flow: :data:`DEMO_PLANS`, :func:`generate_demo_data`, :func:`train_and_evaluate`,
  :func:`write_metrics`.

``algt/commands/*`` parse arguments, call these and print; no command imports another.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Mapping

from algt.graph.representation import Representation

__all__ = ["DEMO_PLANS", "DEMO_SEED", "configs_dir", "read_context_image", "predict_image", "predict_directory",
           "submission_keys", "to_submission", "score_graphs", "oracle_graph", "oracle_submission",
           "oracle_scores", "generate_demo_data", "train_and_evaluate", "write_metrics"]

# The two demo scales (data sizes here, training in the YAML), visible in one place.
DEMO_PLANS = {
    "full": {"config": "demo.yaml", "train_samples": 3000, "eval_samples": 200},
    "quick": {"config": "demo-quick.yaml", "train_samples": 400, "eval_samples": 50},
}
DEMO_SEED = 0  # the train split's seed; the eval split's is DEMO_SEED + 1


def configs_dir() -> Path:
    """The repository's ``configs/`` folder (algt is installed from its checkout)."""
    path = Path(__file__).resolve().parents[1] / "configs"
    if not path.is_dir():
        raise FileNotFoundError(f"{path}: configs folder not found; pass --config FILE")
    return path


# ----------------------------------------------------------------------------- predicting

def read_context_image(path: str):
    """An RGB crop file -> (512, 512, 3) uint8 context and a note (or None) on padding."""
    import numpy as np

    from algt.graph import CONTEXT_SIZE, ROI_OFFSET, ROI_SIZE
    from algt.mapping.io import read_rgb_image

    rgb = read_rgb_image(path)  # size capped, fully decoded: one line for a damaged file
    if rgb.shape[:2] == (CONTEXT_SIZE, CONTEXT_SIZE):
        return rgb, None
    if rgb.shape[:2] == (ROI_SIZE, ROI_SIZE):
        o = ROI_OFFSET
        context = np.zeros((CONTEXT_SIZE, CONTEXT_SIZE, 3), dtype=np.uint8)
        context[o:o + ROI_SIZE, o:o + ROI_SIZE] = rgb
        return context, (f"note: {path} is a {ROI_SIZE}x{ROI_SIZE} ROI crop; padded with black to the "
                         f"{CONTEXT_SIZE}x{CONTEXT_SIZE} context the model expects (less context: "
                         "expect weaker predictions)")
    raise ValueError(f"{path}: expected a {CONTEXT_SIZE}x{CONTEXT_SIZE} context crop (or a {ROI_SIZE}x{ROI_SIZE} "
                     f"ROI crop), got {rgb.shape[1]}x{rgb.shape[0]}")


def predict_image(model, postprocess, context, device) -> dict:
    """One (512, 512, 3) uint8 context crop -> ``{"points", "scores", "graph"}`` (ROI pixels)."""
    import torch

    from algt.engine import predict_batch

    image = torch.from_numpy(context).permute(2, 0, 1).float().div(255.0)[None].to(device)
    return predict_batch(model, postprocess, image)[0]


def predict_directory(model, postprocess, sample_dir: str | os.PathLike, *, batch_size: int = 8, device=None,
                      amp: str = "none", progress: bool = True, console=None) -> dict[str, dict]:
    """Predict every complete sample of ``sample_dir`` (in :func:`algt.data.sample.list_samples`
    order, batches of ``batch_size``, images in the model's view):
    ``sample_id -> {"points", "scores", "graph"}`` (proposals in ROI pixels, scores, DiGraph)."""
    import torch

    from algt.data.loaders import sample_dir_loader
    from algt.engine import predict_loader

    loader = sample_dir_loader(sample_dir, view=(model.input_crop, model.input_size), batch_size=batch_size)
    pairs = predict_loader(model, postprocess, loader, device or torch.device("cpu"), amp,
                           progress="predict" if progress else None, console=console)
    return {target["sample_id"]: pred for target, pred in pairs}


def submission_keys(sample_dir: str | os.PathLike, ids, split: str) -> dict[str, tuple[str, str]]:
    """sample_id -> (city, split): from the directory's annotations.pickle if present, else the
    id's prefix (``austin_40_...`` -> austin) and ``split``."""
    from algt.data.dataset import city_of
    from algt.graph.io import load_benchmark_pickle

    ann = Path(sample_dir) / "annotations.pickle"
    keys = {}
    if ann.is_file():
        for city, splits in load_benchmark_pickle(ann).items():
            for s, graphs in splits.items():
                for sid in graphs:
                    keys[sid] = (city, s)
    return {sid: keys.get(sid, (city_of(sid), split)) for sid in ids}


def to_submission(graphs: Mapping, keys: Mapping[str, tuple[str, str]]) -> dict:
    """``sample_id -> DiGraph`` and ``sample_id -> (city, split)`` -> ``R[city][split][sample_id]``."""
    submission: dict = {}
    for sid, graph in graphs.items():
        city, split = keys[sid]
        submission.setdefault(city, {}).setdefault(split, {})[sid] = graph
    return submission


# ----------------------------------------------------------------------------- scoring

def score_graphs(annotations: Mapping, graphs: Mapping, workers: int = 1):
    """Official metrics of ``graphs`` (sample_id -> DiGraph) against benchmark-format annotations
    (split "eval"): ``(submission in the annotations' layout, SubmissionResult)``."""
    from algt.metrics import evaluate_submission

    submission = {city: {split: {sid: graphs[sid] for sid in samples if sid in graphs}
                         for split, samples in splits.items()} for city, splits in annotations.items()}
    return submission, evaluate_submission(annotations, submission, split="eval", workers=workers)


# ----------------------------------------------------------------------------- the oracle

def oracle_graph(gt, representation: Representation, d_max: float, decode_points: int = 20,
                 aggregation: str = "nearest"):
    """GT DiGraph -> its maximal paths encoded in ``representation``, decoded (``decode_points``
    per Bézier) and aggregated (merge radius ``d_max`` px, ``aggregation`` rule): the graph a
    perfect predictor of that representation gives."""
    from algt.graph.aggregate import aggregate_paths
    from algt.graph.paths import graph_paths_points

    paths = [representation.decode(representation.encode(p), decode_points) for p in graph_paths_points(gt)]
    return aggregate_paths(paths, d_max=d_max, rule=aggregation)


def oracle_submission(gt_all: Mapping, representation: Representation, d_max: float, decode_points: int = 20,
                      aggregation: str = "nearest", progress=None) -> tuple[dict, dict]:
    """:func:`oracle_graph` of every graph of a benchmark-format GT ``R[city][split][id]``.

    Returns ``(submission, stats)``: ``stats`` holds ``samples`` (all), ``skipped`` (a list of
    ``(city, sample_id, reason)`` for graphs the representation cannot encode), ``kept_leaves`` and
    ``kept_splits`` (how many oracle graphs have as many leaves / split nodes as their GT).
    ``progress``: wraps the item list (e.g. a rich ``track``), or None.
    """
    from algt.graph.paths import split_nodes

    def leaves(g) -> int:
        return sum(1 for v in g.nodes if g.out_degree(v) == 0)

    items = [(c, s, i, g) for c, splits in gt_all.items() for s, samples in splits.items() for i, g in samples.items()]
    out: dict = {}
    stats = {"samples": len(items), "skipped": [], "kept_leaves": 0, "kept_splits": 0}
    for city, split, sid, gt in (progress(items) if progress else items):
        try:
            pred = oracle_graph(gt, representation, d_max, decode_points, aggregation)
        except ValueError as exc:
            stats["skipped"].append((city, sid, str(exc)))
            continue
        out.setdefault(city, {}).setdefault(split, {})[sid] = pred
        stats["kept_leaves"] += leaves(pred) == leaves(gt)
        stats["kept_splits"] += len(split_nodes(pred)) == len(split_nodes(gt))
    return out, stats


def oracle_scores(annotations: Mapping, workers: int = 1):
    """The polyline-20 oracle of an eval split: what a perfect polyline-20 predictor scores."""
    from algt.config import DEFAULTS

    graphs = {sid: oracle_graph(g, Representation("polyline", 20), DEFAULTS["postprocess"]["d_max"])
              for splits in annotations.values() for sid, g in splits["eval"].items()}
    return score_graphs(annotations, graphs, workers)[1]


# ----------------------------------------------------------------------------- train and evaluate

def generate_demo_data(data_dir: Path, train_samples: int, eval_samples: int, workers: int, console,
                       levers=(), lever_share: float = 1.0, negative_share: float = 0.0) -> tuple:
    """Synthetic train (seed :data:`DEMO_SEED`, rendered with ``levers`` on ``lever_share`` of the
    samples: ``data.levers``, ``data.lever_share``; off-lane samples by ``data.negative_share``) and
    eval (seed + 1, plain) splits under ``data_dir``; complete samples already there are kept.
    Returns ``(train_dir, eval_dir)``."""
    from algt.data.synthetic import write_split

    train_dir, eval_dir = data_dir / "train", data_dir / "eval"
    rendering = f" (levers {', '.join(levers)} on {lever_share:.0%} of the train samples)" if levers else ""
    if negative_share:
        rendering += f" (about {negative_share:.0%} of the train samples off every lane)"
    console.print(f"[bold]1/4 data[/]: {train_samples} train + {eval_samples} eval synthetic samples{rendering} "
                  f"-> {data_dir}")
    write_split(train_dir, train_samples, seed=DEMO_SEED, split="train", workers=workers, levers=levers,
                lever_share=lever_share, negative_share=negative_share)
    write_split(eval_dir, eval_samples, seed=DEMO_SEED + 1, split="eval", workers=workers)
    return train_dir, eval_dir


def start_demo_run(args, console) -> tuple:
    """What ``algt demo`` and ``algt ablate`` do first with their arguments (``out``, ``quick``,
    ``config``, ``overrides``, ``workers``, ``train_samples``, ``eval_samples``): check them and the
    config (before anything is written), make the output directory, generate the data. Returns
    ``(config_path, cfg, out_dir, train_dir, eval_dir)``."""
    from algt.config import load_config
    from algt.fileio import make_directory

    plan = DEMO_PLANS["quick" if args.quick else "full"]
    for flag, value in (("--workers", args.workers), ("--train-samples", args.train_samples),
                        ("--eval-samples", args.eval_samples)):
        if value is not None and value < 1:
            raise ValueError(f"{flag} must be >= 1, got {value}")
    config_path = args.config or str(configs_dir() / plan["config"])
    cfg = load_config(config_path, list(args.overrides))
    out_dir = make_directory(args.out)
    train_dir, eval_dir = generate_demo_data(out_dir / "data", args.train_samples or plan["train_samples"],
                                             args.eval_samples or plan["eval_samples"], args.workers, console,
                                             cfg["data"]["levers"], cfg["data"]["lever_share"],
                                             cfg["data"]["negative_share"])
    return config_path, cfg, out_dir, train_dir, eval_dir


def train_and_evaluate(cfg: Mapping, out_dir: Path, train_dir, eval_dir, console, workers: int = 1) -> dict:
    """Train ``cfg`` on ``train_dir`` (validating on ``eval_dir``) into ``out_dir/train`` (a fresh
    run), predict and score ``eval_dir``; writes ``out_dir/submission.pickle``.

    Returns ``{"result": SubmissionResult, "predictions": {sample_id: {"points", "scores",
    "graph"}}, "annotations": the eval split's annotations}``.
    """
    import shutil

    from algt.graph.io import load_benchmark_pickle, save_benchmark_pickle
    from algt.models import build_postprocess
    from algt.training import fit

    cfg = {**cfg, "data": {**cfg["data"], "train_dir": str(train_dir), "val_dir": str(eval_dir)}}
    steps = sum(s["steps"] for s in cfg["stages"])
    console.print(f"[bold]2/4 train[/]: {cfg['model']['backbone']} {cfg['model']['representation']}, "
                  f"{steps} steps of batch {cfg['data']['batch_size']} -> {out_dir / 'train'}")
    shutil.rmtree(out_dir / "train", ignore_errors=True)  # a fresh run: no stale logs or checkpoints
    model = fit(cfg, out_dir / "train")
    postprocess = build_postprocess(cfg)
    console.print("[bold]3/4 predict and evaluate[/] the eval split with the official metrics")
    predictions = predict_directory(model, postprocess, eval_dir, batch_size=int(cfg["data"]["batch_size"]))
    annotations = load_benchmark_pickle(eval_dir / "annotations.pickle")
    submission, result = score_graphs(annotations, {sid: p["graph"] for sid, p in predictions.items()}, workers)
    save_benchmark_pickle(submission, out_dir / "submission.pickle")
    return {"result": result, "predictions": predictions, "annotations": annotations}


def write_metrics(path: str | os.PathLike, results: Mapping) -> None:
    """``metrics.json``: ``{name: SubmissionResult.to_json()}`` (overall, per city, per sample)."""
    import json

    from algt.fileio import atomic_write

    atomic_write(path, json.dumps({name: result.to_json() for name, result in results.items()}, indent=1))
