"""Overfit checks: on a few samples the model must learn both heads, not only the geometry.

Four generated samples (one or two GT paths each), a tiny model, a few hundred steps on the CPU.
The existence head has learnt when its BCE ends far below the BCE of the best constant prediction
(``exist_prior``, logged by the criterion), and the aggregated graphs of the training samples must
then score close to their own polyline oracle: a head stuck at the prior fails both.
"""

import json

import numpy as np
import pytest
import torch

from algt.config import load_config
from algt.data.dataset import SampleDirDataset, collate_fn
from algt.engine import evaluate
from algt.training import fit
from algt.graph.aggregate import aggregate_paths
from algt.graph.curves import decode_path, encode_path
from algt.graph.paths import graph_paths_points
from algt.metrics import evaluate_graph
from algt.graph.representation import Representation
from helpers_engine import TINY_MODEL, write_samples

STEPS = 300
VARIANTS = {
    "method": [],  # learned queries, the method's Hungarian matching
    "anchors": ["model.anchors=border", "model.num_queries=8", "loss.match_anchor=3.0"],
}


@pytest.fixture(scope="module")
def sample_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("overfit")
    write_samples(root, 4)
    return root


def _oracle_apls(dataset) -> float:
    values = []
    for i in range(len(dataset)):
        gt = dataset[i][1]["graph"]
        paths = [decode_path(encode_path(p, "polyline", 8)) for p in graph_paths_points(gt)]
        values.append(evaluate_graph(gt, aggregate_paths(paths))["apls"])
    return float(np.mean(values))


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_overfit_a_few_samples_learns_existence(sample_dir, tmp_path, variant):
    torch.set_num_threads(1)
    cfg = load_config(None, TINY_MODEL + VARIANTS[variant] + [
        f"data.train_dir={sample_dir}", "data.batch_size=4", "data.augment.enabled=false", "data.cache=true",
        "train.warmup_steps=20", "train.log_every=1", "train.val_every=0", "train.ckpt_every=0",
        "train.lr=2e-3", "train.backbone_lr=2e-3", "train.grad_clip=1.0", "loss.alpha=50", "loss.match_alpha=2",
        "loss.mask_weight=0", f"stages=[{{name: paths, steps: {STEPS}}}]"])
    model = fit(cfg, tmp_path, progress=False)

    rows = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    last = rows[-20:]
    exist = np.mean([r["loss_exist"] for r in last])
    prior = np.mean([r["exist_prior"] for r in last])
    assert exist < 0.25 * prior, f"loss_exist {exist:.3f} vs constant-prior BCE {prior:.3f}"

    dataset = SampleDirDataset(sample_dir, Representation("polyline", 8), with_masks=False, view=(None, 64))
    loader = torch.utils.data.DataLoader(dataset, batch_size=4, collate_fn=collate_fn)
    from algt.models import build_postprocess

    result = evaluate(model, build_postprocess({**cfg, "postprocess": {**cfg["postprocess"], "p_min": 0.5}}), loader, torch.device("cpu"))
    apls, oracle = result["metrics"]["all"]["apls"], _oracle_apls(dataset)
    assert apls > 0.85 * oracle, f"APLS {apls:.3f} on the training samples, their polyline-8 oracle {oracle:.3f}"
