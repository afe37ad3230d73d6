"""``algt train`` end to end at a tiny size: which checkpoint is the best, training on the synthetic
stream, mixed precision (bf16) on the CPU, and the errors of these options."""

import json
import math

import pytest
import torch

from algt.checkpoint import load_checkpoint
from algt.cli import main
from helpers_engine import TINY_MODEL, sample_dir_fixture

TINY_RUN = TINY_MODEL + ["data.augment.enabled=false", "train.ckpt_every=0", "train.warmup_steps=1", "train.log_every=1",
                         "train.lr=3e-3", "train.backbone_lr=3e-3"]


samples = sample_dir_fixture(3)


def _train(out, *overrides):
    return main(["train", "--no-progress", "--out", str(out), *TINY_RUN, *overrides])


def _log(run, kind):
    return [r for r in map(json.loads, (run / "metrics.jsonl").read_text().splitlines()) if r["kind"] == kind]


def _parameters(path):
    """The weights the optimiser trains (not the BatchNorm statistics) of a checkpoint."""
    return {k: v for k, v in load_checkpoint(path)["model"].items() if v.is_floating_point() and "running_" not in k}


def test_checkpoint_best_is_the_validation_with_the_best_metric(samples, tmp_path):
    """Validation after every step; ``checkpoint-best.pt`` holds the step whose logged
    ``train.best_metric`` is best under ``train.best_mode``, with its metrics."""
    run = tmp_path / "run"
    assert _train(run, f"data.train_dir={samples}", f"data.val_dir={samples}", "data.batch_size=3",
                  "train.val_every=1", "postprocess.p_min=0.0", "stages.0.steps=5",
                  "train.best_metric=geo_precision", "train.best_mode=min") == 0
    val = _log(run, "val")
    assert [r["step"] for r in val] == [1, 2, 3, 4, 5]
    values = [r["geo_precision"] for r in val]
    assert len(set(values)) > 1, values  # the selection has something to choose from
    best_step = val[values.index(min(values))]["step"]
    best = load_checkpoint(run / "checkpoint-best.pt")
    assert best["step"] == best_step, (values, best["step"])
    assert best["best"] == {"metric": "geo_precision", "value": min(values), "step": best_step}
    assert best["metrics"]["geo_precision"] == min(values)
    last = load_checkpoint(run / "checkpoint-last.pt")
    assert last["step"] == 5 and last["best"]["step"] == best_step
    if best_step != 5:  # the best weights are those of its own step, not the last
        assert any(not torch.equal(a, b) for a, b in zip(best["model"].values(), last["model"].values()))


def test_checkpoint_best_needs_a_validation_metric(samples, tmp_path, capsys):
    assert _train(tmp_path / "run", f"data.train_dir={samples}", "train.best_metric=loss") == 2
    err = capsys.readouterr().err
    assert "train.best_metric must be one of topo_precision, topo_recall, geo_precision" in err
    assert "got 'loss'" in err and not (tmp_path / "run").exists()
    assert _train(tmp_path / "run", f"data.train_dir={samples}", "train.best_mode=maximum") == 2
    assert "train.best_mode must be one of max, min, got 'maximum'" in capsys.readouterr().err


def test_training_on_the_synthetic_stream(tmp_path):
    """``data.stream=true`` trains on generated samples, no sample directory needed (one run: the
    stream renders a synthetic world first, ~10 s)."""
    from algt import models
    from algt.config import load_config

    assert _train(tmp_path / "run", "data.stream=true", "data.batch_size=1", "stages.0.steps=2") == 0
    ckpt = load_checkpoint(tmp_path / "run" / "checkpoint-last.pt")
    assert ckpt["step"] == 2 and ckpt["config"]["data"]["train_dir"] is None
    losses = [r["loss"] for r in _log(tmp_path / "run", "train")]
    assert len(losses) == 2 and all(math.isfinite(v) and v > 0 for v in losses)
    cfg = load_config(None, TINY_RUN)
    torch.manual_seed(cfg["seed"])  # the run's initial weights
    initial = models.build_model(dict(cfg["model"]))
    trained = _parameters(tmp_path / "run" / "checkpoint-last.pt")
    moved = [n for n, p in initial.named_parameters() if not torch.equal(p.detach(), trained[n])]
    assert len(moved) > len(list(initial.parameters())) // 2


def test_bf16_autocast_on_the_cpu(samples, tmp_path, capsys):
    """``train.amp=bf16`` runs the forward pass in bfloat16 on the CPU: the run ends close to, but not
    exactly at, the float32 run's weights, which stay float32 in the checkpoint."""
    common = [f"data.train_dir={samples}", "data.batch_size=2", "stages.0.steps=2", "train.device=cpu"]
    assert _train(tmp_path / "fp32", *common) == 0
    assert _train(tmp_path / "bf16", *common, "train.amp=bf16") == 0
    full, half = _parameters(tmp_path / "fp32" / "checkpoint-last.pt"), _parameters(tmp_path / "bf16" / "checkpoint-last.pt")
    assert all(v.dtype == torch.float32 for v in half.values())
    differ = [k for k in full if not torch.equal(full[k], half[k])]
    assert differ, "bf16 autocast changed nothing: it did not run"
    assert max(float((full[k] - half[k]).abs().max()) for k in full) < 0.02  # lr 3e-3, 2 Adam steps
    loss_full, loss_half = (_log(tmp_path / r, "train")[0]["loss"] for r in ("fp32", "bf16"))
    assert loss_half != loss_full and loss_half == pytest.approx(loss_full, rel=0.05)
    # fp16 needs CUDA: refused with a message naming the option
    assert _train(tmp_path / "fp16", *common, "train.amp=fp16") == 2
    assert "train.amp=fp16 needs a CUDA device; use train.amp=bf16 on CPU" in capsys.readouterr().err
    assert not (tmp_path / "fp16").exists()  # refused before the run directory is made
