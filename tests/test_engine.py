import json
import math
import os
import socket
from pathlib import Path

import pytest
import torch

from algt.checkpoint import load_checkpoint
from algt.cli import main
from algt.config import load_config
from algt.engine import NonFiniteLossError, build_scheduler, evaluate, stage_at
from algt.training import fit
from algt.graph.representation import Representation
from helpers_engine import TINY_MODEL, sample_dir_fixture, write_samples

REPO = Path(__file__).resolve().parents[1]
CONFIGS = sorted((REPO / "configs").rglob("*.yaml"))


sample_dir = sample_dir_fixture(4)


def tiny_cfg(sample_dir, *extra):
    torch.set_num_threads(1)
    return load_config(None, TINY_MODEL + [
        f"data.train_dir={sample_dir}", "data.batch_size=2", "data.augment.enabled=false",
        "train.warmup_steps=2", "train.log_every=1", "train.val_every=0", "train.ckpt_every=0",
        "train.lr=1e-3", "train.backbone_lr=1e-3", *extra])


def _small(path):
    """Overrides that keep a config's architecture but make one step cheap on a CPU."""
    cfg = load_config(path)
    size = 64 if "vit" not in cfg["model"]["backbone"] else 32
    return [f"model.input_size={size}", "model.pretrained=false", "data.batch_size=1"]


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: str(p.relative_to(REPO / "configs")))
def test_every_config_builds_and_steps(path, sample_dir):
    from algt import models

    torch.set_num_threads(1)
    cfg = load_config(path, _small(path))
    torch.manual_seed(0)
    model = models.build_model(dict(cfg["model"]))
    criterion = models.build_criterion(dict(cfg["loss"]))
    from algt.data.dataset import SampleDirDataset, collate_fn

    ds = SampleDirDataset(sample_dir, Representation.from_config(cfg["model"]))
    images, targets = collate_fn([ds[0]])
    model.train()
    outputs = model(images)
    assert outputs["pred_points"].shape[1:] == (cfg["model"]["num_queries"], targets[0]["points"].shape[1], 2)
    loss = criterion(outputs, targets)["loss"]
    loss.backward()
    assert math.isfinite(loss.item())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.parameters())


def test_scheduler_warms_up_and_decays_per_stage():
    p = torch.nn.Parameter(torch.zeros(1))
    opt = torch.optim.AdamW([p], lr=1.0)
    stages = [{"steps": 10, "lr_scale": 1.0}, {"steps": 10, "lr_scale": 0.5}]
    sched = build_scheduler(opt, stages, warmup_steps=2, min_lr_ratio=0.0)
    lrs = []
    for _ in range(20):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert lrs[0] == 0.5 and lrs[1] == 1.0 and lrs[9] < 0.1
    assert lrs[10] == 0.25 and lrs[11] == 0.5 and stage_at(stages, 12) == (1, 2)


def test_overfits_a_few_samples_to_high_apls(tmp_path):
    write_samples(tmp_path / "few", 3)
    cfg = tiny_cfg(tmp_path / "few", "model.input_size=64", "model.points=12", "train.lr=2e-3",
                   "train.backbone_lr=2e-3", "train.grad_clip=1.0", "train.warmup_steps=10", "data.batch_size=3",
                   "loss.alpha=50.0", "stages=[{name: paths, steps: 120}]")
    model = fit(cfg, tmp_path / "run", progress=False)
    from algt import models
    from algt.data.dataset import SampleDirDataset, collate_fn

    loader = torch.utils.data.DataLoader(SampleDirDataset(tmp_path / "few", Representation("polyline", 12)), batch_size=3,
                                         collate_fn=collate_fn)
    postprocess = models.build_postprocess(cfg)
    result = evaluate(model, postprocess, loader, torch.device("cpu"))
    assert result["metrics"]["all"]["apls"] > 0.9, result["per_sample"]
    assert min(m["apls"] for m in result["per_sample"].values()) > 0.8, result["per_sample"]
    lines = [json.loads(s) for s in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert lines[0]["loss"] > 10 * lines[-1]["loss"]
    assert list((tmp_path / "run" / "tensorboard").glob("events.out.tfevents.*"))


def test_resume_matches_an_uninterrupted_run(sample_dir, tmp_path):
    extra = ["data.augment.enabled=true", "model.dropout=0.1", "train.ckpt_every=3", "model.input_size=32",
             "stages=[{name: regressor, steps: 2, losses: {alpha: 0.0, beta: 0.0}}, "
             "{name: paths, steps: 4, freeze_regressor: true, losses: {mask_weight: 0.0}}]",
             "model.backbone=pspnet-r18"]
    cfg = tiny_cfg(sample_dir, *extra)
    full = fit(cfg, tmp_path / "full", progress=False)
    fit(cfg, tmp_path / "killed", stop_after=5, progress=False)  # "killed" after step 5, last ckpt at 3
    ckpt = load_checkpoint(tmp_path / "killed" / "checkpoint-last.pt")
    assert ckpt["step"] == 3  # mid-way through the second stage
    resumed = fit(cfg, tmp_path / "killed", resume=tmp_path / "killed" / "checkpoint-last.pt", progress=False)
    for (name, a), b in zip(full.state_dict().items(), resumed.state_dict().values()):
        assert torch.equal(a, b), name
    final = load_checkpoint(tmp_path / "killed" / "checkpoint-last.pt")
    assert final["step"] == 6 and final["config"] == cfg


def test_resume_with_the_demo_speed_options(sample_dir, tmp_path):
    """In-memory cache, channels-last weights, auxiliary losses, frozen stages: resume stays exact."""
    cfg = tiny_cfg(sample_dir, "data.augment.enabled=true", "data.cache=true", "train.channels_last=true",
                   "model.aux_loss=true", "model.dec_layers=2", "model.frozen_stages=3", "train.ckpt_every=2",
                   "stages.0.steps=4")
    full = fit(cfg, tmp_path / "full", progress=False)
    fit(cfg, tmp_path / "killed", stop_after=3, progress=False)
    resumed = fit(cfg, tmp_path / "killed", resume=tmp_path / "killed" / "checkpoint-last.pt", progress=False)
    stem = full.backbone.body._conv_stem.weight
    assert stem.is_contiguous(memory_format=torch.channels_last) and not stem.requires_grad
    for (name, a), b in zip(full.state_dict().items(), resumed.state_dict().values()):
        assert torch.equal(a, b), name
    logged = [json.loads(line) for line in (tmp_path / "full" / "metrics.jsonl").read_text().splitlines()]
    assert all("loss_points_0" in r for r in logged if r["kind"] == "train")


def test_nan_loss_stops_and_keeps_last_good_checkpoint(sample_dir, tmp_path, monkeypatch):
    from algt import models

    real = models.build_criterion

    def poisoned(cfg_loss):
        criterion, calls = real(cfg_loss), {"n": 0}

        def run(outputs, targets):
            calls["n"] += 1
            losses = criterion(outputs, targets)
            if calls["n"] > 3:
                losses["loss"] = losses["loss"] * float("nan")
            return losses
        return run

    monkeypatch.setattr(models, "build_criterion", poisoned)
    cfg = tiny_cfg(sample_dir, "train.ckpt_every=2", "stages=[{name: paths, steps: 8}]")
    with pytest.raises(NonFiniteLossError, match=r"non-finite loss at step 4.*checkpoint-last\.pt \(step 2\)"):
        fit(cfg, tmp_path / "run", progress=False)
    ckpt = load_checkpoint(tmp_path / "run" / "checkpoint-last.pt")
    assert ckpt["step"] == 2
    assert all(torch.isfinite(v).all() for v in ckpt["model"].values() if v.is_floating_point())


def test_train_cli_rejects_unknown_key(tmp_path, capsys):
    assert main(["train", "--out", str(tmp_path), "model.hidden_dimm=3"]) == 2
    assert "unknown config key 'model.hidden_dimm'" in capsys.readouterr().err


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ddp_worker(rank: int, world: int, port: int, cfg: dict, out: str) -> None:
    os.environ.update(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(world), MASTER_ADDR="127.0.0.1",
                      MASTER_PORT=str(port))
    torch.set_num_threads(1)
    from algt import distributed

    model = fit(cfg, out, progress=False)
    torch.save(model.state_dict(), Path(out) / f"rank{rank}.pt")
    distributed.cleanup()


def test_ddp_two_cpu_processes_end_identical(sample_dir, tmp_path):
    import torch.multiprocessing as mp

    cfg = tiny_cfg(sample_dir, "model.dropout=0.1", "stages=[{name: paths, steps: 2}]")
    out = tmp_path / "ddp"
    out.mkdir()
    mp.start_processes(_ddp_worker, args=(2, _free_port(), cfg, str(out)), nprocs=2, start_method="spawn")
    a, b = (torch.load(out / f"rank{r}.pt", weights_only=True) for r in (0, 1))
    torch.manual_seed(cfg["seed"])  # the run's initial weights (every rank builds its model after this seed)
    initial = __import__("algt.models", fromlist=["build_model"]).build_model(dict(cfg["model"]))
    for name in a:
        assert torch.equal(a[name], b[name]), name
    # the optimiser moved the weights (parameters only: BatchNorm statistics move without it)
    changed = [name for name, p in initial.named_parameters() if not torch.equal(a[name], p.detach())]
    assert len(changed) > len(list(initial.parameters())) // 2, changed
    assert load_checkpoint(out / "checkpoint-last.pt")["step"] == 2


def test_validation_pools_like_the_benchmark():
    from algt.engine import pool_metrics
    from algt.metrics import METRIC_NAMES

    def metrics(v):
        return {k: v for k in METRIC_NAMES}

    pooled = pool_metrics({"austin_1": metrics(1.0), "miami_1": metrics(0.0), "miami_2": metrics(0.0),
                           "miami_3": metrics(float("nan"))})
    assert pooled["miami"]["apls"] == 0.0 and pooled["austin"]["apls"] == 1.0
    assert pooled["all"]["apls"] == 0.5  # mean over cities, not over samples (which would be 1/3)
