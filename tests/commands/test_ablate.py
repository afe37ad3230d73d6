"""``algt ablate`` at a tiny size: one run per representation on the same data, and a table that is
those runs' scores."""

import json
import math

import pytest
import yaml

from algt.checkpoint import load_checkpoint
from algt.cli import main
from algt.metrics import METRIC_NAMES

TINY = ["model.input_size=64", "model.hidden_dim=32", "model.dim_feedforward=64", "model.nheads=4",
        "model.enc_layers=1", "model.dec_layers=1", "stages.0.steps=2", "data.batch_size=2", "train.threads=1"]


def _same(a, b):
    """Metric values, NaN written as NaN (ablation.json) or null (metrics.json)."""
    nan = lambda v: v is None or (isinstance(v, float) and math.isnan(v))  # noqa: E731
    return (nan(a) and nan(b)) or a == b


@pytest.mark.slow  # ~30 s: two synthetic worlds are rendered (train, eval), two tiny runs
def test_tiny_ablation_trains_each_representation_and_tabulates_its_scores(tmp_path, capsys):
    out = tmp_path / "abl"
    args = ["ablate", "--quick", "--out", str(out), "--workers", "1", "--train-samples", "4", "--eval-samples", "2"]
    assert main(args + TINY) == 0
    results = json.loads((out / "ablation.json").read_text())
    assert list(results) == ["polyline-20", "bezier-10"]
    table = (out / "ablation.md").read_text().splitlines()
    for name, (representation, points) in {"polyline-20": ("polyline", 20), "bezier-10": ("bezier", 10)}.items():
        run = out / name
        # the variant's own settings, over the shared overrides, on the shared data
        cfg = yaml.safe_load((run / "train" / "config.yaml").read_text())
        assert (cfg["model"]["representation"], cfg["model"]["points"], cfg["model"]["hidden_dim"]) == \
            (representation, points, 32)
        assert cfg["data"]["train_dir"] == str(out / "data" / "train")
        ckpt = load_checkpoint(run / "train" / "checkpoint-last.pt")
        assert ckpt["step"] == 2 and ckpt["config"]["model"]["representation"] == representation
        # the table row is that run's scores on the eval split
        overall = json.loads((run / "metrics.json").read_text())["model"]["overall"]
        assert set(results[name]) == set(METRIC_NAMES)
        assert all(_same(results[name][k], overall[k]) for k in METRIC_NAMES), (results[name], overall)
        (row,) = [line for line in table if line.startswith(f"| {name} |")]
        assert row == f"| {name} | " + " | ".join(f"{results[name][k]:.3f}" for k in METRIC_NAMES) + " |"
    assert len(list((out / "data" / "train").glob("*-graph.gpickle"))) == 4
    assert len(list((out / "data" / "eval").glob("*-graph.gpickle"))) == 2
    assert "polyline-20 beats Bezier-10 on" in capsys.readouterr().out


def test_every_ablation_variant_builds_from_the_demo_config():
    from algt.commands.ablate import BACKBONE_VARIANTS, REPRESENTATION_VARIANTS
    from algt.config import load_config
    import torch

    from algt.models import build_criterion, build_model, num_control_points
    from algt.pipeline import configs_dir

    for name, overrides in {**REPRESENTATION_VARIANTS, **BACKBONE_VARIANTS}.items():
        for config in ("demo.yaml", "demo-quick.yaml"):
            cfg = load_config(configs_dir() / config, overrides + ["model.pretrained=false"])
            model = build_model(cfg["model"]).train()
            n_cp = num_control_points(cfg["model"])
            side = cfg["model"]["input_size"]
            targets = [{"points": torch.rand(1, n_cp, 2), "sdf_context": torch.rand(side, side),
                        "sdf_ego_context": torch.rand(side, side)}]
            losses = build_criterion(cfg["loss"])(model(torch.rand(1, 3, side, side)), targets)
            assert torch.isfinite(losses["loss"]), (name, config)
