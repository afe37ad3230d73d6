"""Training and evaluation loops (the CLI lives in ``algt/commands/train.py``).

* :func:`train_one_epoch` runs a number of optimisation steps on an iterator of batches;
* :func:`evaluate` predicts graphs for a loader and scores them with the official metrics
  (:mod:`algt.metrics`), pooled per city and over all samples;
* :func:`fit` is a whole run: stages from the config, AdamW with a warm-up + cosine schedule per
  stage, gradient clipping, autocast (bf16 on CPU, fp16/bf16 on CUDA), DDP under torchrun,
  periodic validation, ``checkpoint-last.pt`` / ``checkpoint-best.pt``, ``metrics.jsonl`` and
  TensorBoard events in the output directory, and ``--resume``.

Steps are counted globally over the stages; the batch of step ``s`` depends only on the seed and
``s`` (:mod:`algt.data.dataset`), and every rank's RNG states are part of ``checkpoint-last.pt``,
so a run resumed from it (with as many processes) ends with the same weights as an uninterrupted run.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import random
import time
from pathlib import Path
from typing import Callable, Iterable, Iterator, Mapping

import numpy as np
import torch
from torch.utils.data import DataLoader

from algt import distributed as dist_utils
from algt import models
from algt.checkpoint import load_checkpoint, load_weights, rng_state, save_checkpoint, set_rng_state
from algt.config import check_resume, save_config, total_steps
from algt.fileio import atomic_write, make_directory, remove_stale_temporaries
from algt.data.dataset import (SampleDirDataset, StepBatchSampler, SyntheticStreamDataset, city_of,
                               collate_fn, sample_to_item)

__all__ = ["NonFiniteLossError", "autocast", "build_optimizer", "build_scheduler", "stage_at",
           "train_one_epoch", "predict_batch", "evaluate", "pool_metrics", "fit"]

LAST = "checkpoint-last.pt"
BEST = "checkpoint-best.pt"


class NonFiniteLossError(RuntimeError):
    """The loss became NaN or infinite: the run stops, the last good checkpoint stays."""


# ----------------------------------------------------------------------------- building blocks

def autocast(device: torch.device, amp: str):
    """Autocast context for ``train.amp`` (none | bf16 | fp16); fp16 needs CUDA."""
    if amp == "none":
        return contextlib.nullcontext()
    if amp == "fp16" and device.type != "cuda":
        raise ValueError("train.amp=fp16 needs a CUDA device; use train.amp=bf16 on CPU")
    return torch.autocast(device_type=device.type, dtype=torch.float16 if amp == "fp16" else torch.bfloat16)


def build_optimizer(model: torch.nn.Module, cfg_train: Mapping) -> torch.optim.AdamW:
    """AdamW over all parameters: ``train.backbone_lr`` for those loaded from pretrained weights
    (ImageNet encoders, :func:`algt.models.weights.pretrained_parameter_names`), ``train.lr`` for
    every freshly initialised one (transformer, heads, and the new layers inside a backbone: the
    fusion projections, the PSPNet pyramid, bottleneck and mask decoders).

    Frozen parameters stay in the optimizer: AdamW skips a parameter whose grad is None, so a
    stage may freeze and a later one unfreeze without rebuilding the optimizer (or its state).
    """
    from algt.models.weights import pretrained_parameter_names

    loaded = pretrained_parameter_names(model)
    pretrained, fresh = [], []
    for name, p in model.named_parameters():
        (pretrained if name in loaded else fresh).append(p)
    groups = [{"params": fresh, "lr": cfg_train["lr"]}]
    if pretrained:
        groups.append({"params": pretrained, "lr": cfg_train["backbone_lr"]})
    # fused: one kernel over all tensors instead of ~10 small ops per tensor (3-4x faster steps of the
    # optimizer on a CPU, measured with bench/optimizer_step.py)
    return torch.optim.AdamW(groups, lr=cfg_train["lr"], weight_decay=cfg_train["weight_decay"], fused=True)


def stage_at(stages: list[Mapping], step: int) -> tuple[int, int]:
    """``(stage index, step within the stage)`` of global step ``step``."""
    start = 0
    for i, stage in enumerate(stages):
        if step < start + stage["steps"]:
            return i, step - start
        start += stage["steps"]
    return len(stages), step - start


def build_scheduler(optimizer, stages: list[Mapping], warmup_steps: int, min_lr_ratio: float):
    """Per stage: linear warm-up over ``warmup_steps`` then cosine decay to ``min_lr_ratio``,
    times the stage's ``lr_scale``."""

    def factor(step: int) -> float:
        i, local = stage_at(stages, step)
        if i >= len(stages):
            return min_lr_ratio
        n = stages[i]["steps"]
        warm = min(warmup_steps, max(n // 2, 1))
        if local < warm:
            f = (local + 1) / warm
        else:
            progress = (local - warm) / max(n - warm, 1)
            f = min_lr_ratio + (1 - min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * progress))
        return f * float(stages[i].get("lr_scale", 1.0))

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


def _to_device(images: torch.Tensor, targets: list[dict], device: torch.device):
    moved = [{k: (v.to(device, non_blocking=True) if torch.is_tensor(v) else v) for k, v in t.items()}
             for t in targets]
    return images.to(device, non_blocking=True), moved


def _float_outputs(outputs: Mapping) -> dict:
    return {k: (v.float() if torch.is_tensor(v) and v.is_floating_point() else v) for k, v in outputs.items()}


def _head_grad_norms(model: torch.nn.Module) -> dict[str, float]:
    """L2 norm of the gradient reaching each prediction head (before clipping): ``grad_norm_exist``,
    ``grad_norm_points``; a head whose gradient is orders below the other's barely learns."""
    core = getattr(model, "module", model)  # under DDP
    norms = {}
    for name, attr in (("grad_norm_exist", "exist_head"), ("grad_norm_points", "points_head")):
        grads = [p.grad for p in getattr(core, attr).parameters() if p.grad is not None] if hasattr(core, attr) else []
        if grads:
            norms[name] = float(torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in grads])))
    return norms


def train_one_epoch(model: torch.nn.Module, criterion: Callable, batches: Iterator, optimizer, scheduler,
                    device: torch.device, *, first_step: int, num_steps: int, amp: str = "none",
                    grad_clip: float = 0.0, scaler: torch.amp.GradScaler | None = None,
                    on_step: Callable[[int, dict], None] | None = None) -> dict[str, float]:
    """Run ``num_steps`` optimisation steps on ``batches``; return the mean of each loss term.

    ``on_step(step, logs)`` is called after each step (``step`` = global step count after it,
    ``logs`` = loss terms and the criterion's diagnostics averaged over the ranks, plus ``lr``,
    ``grad_norm`` and the heads' gradient norms, rank 0's). A non-finite
    loss raises :class:`NonFiniteLossError` before the optimiser touches the weights.
    """
    model.train()
    sums: dict[str, float] = {}
    for i in range(num_steps):
        step = first_step + i
        images, targets = next(batches)
        images, targets = _to_device(images, targets, device)
        with autocast(device, amp):
            outputs = model(images)
        losses = criterion(_float_outputs(outputs), targets)
        loss = losses["loss"]
        logs = dist_utils.all_reduce_mean(
            {k: float(v.detach()) for k, v in losses.items() if torch.is_tensor(v) and v.numel() == 1}, device)
        if not math.isfinite(logs["loss"]):
            terms = ", ".join(f"{k}={v:.4g}" for k, v in logs.items())
            raise NonFiniteLossError(f"non-finite loss at step {step + 1} ({terms})")
        optimizer.zero_grad(set_to_none=True)
        if scaler is not None:
            scaler.scale(loss).backward()
            scaler.unscale_(optimizer)
        else:
            loss.backward()
        params = [p for g in optimizer.param_groups for p in g["params"] if p.grad is not None]
        logs.update(_head_grad_norms(model))
        grad_norm = torch.nn.utils.clip_grad_norm_(params, grad_clip if grad_clip > 0 else float("inf"))
        if scaler is not None:
            scaler.step(optimizer)
            scaler.update()
        else:
            optimizer.step()
        logs["lr"] = optimizer.param_groups[0]["lr"]
        logs["grad_norm"] = float(grad_norm)
        scheduler.step()
        for k, v in logs.items():
            sums[k] = sums.get(k, 0.0) + v
        if on_step is not None:
            on_step(step + 1, logs)
    return {k: v / max(num_steps, 1) for k, v in sums.items()}


# ----------------------------------------------------------------------------- evaluation

@torch.no_grad()
def predict_batch(model: torch.nn.Module, postprocess: Callable, images: torch.Tensor, amp: str = "none") -> list[dict]:
    """Images (B, 3, 512, 512) in [0, 1] -> per image ``{"points", "scores", "graph"}``
    (proposals in ROI pixels, their scores, the aggregated DiGraph)."""
    model.eval()
    with autocast(images.device, amp):
        outputs = model(images)
    return list(postprocess(_float_outputs(outputs)))


def pool_metrics(per_sample: Mapping[str, Mapping[str, float]]) -> dict[str, dict[str, float]]:
    """Per-sample metric dicts ``{sample_id: {...}}`` -> ``{"all": ..., city: ...}``, pooled like
    the benchmark: NaN-ignoring mean over each city's samples, then over the cities ("all")."""
    from algt.metrics import pool_cities, pool_samples

    by_city: dict[str, dict] = {}
    for sid, m in per_sample.items():
        by_city.setdefault(city_of(sid), {})[sid] = m
    per_city = {city: pool_samples(samples) for city, samples in by_city.items()}
    return {"all": pool_cities(per_city), **per_city}


def evaluate(model: torch.nn.Module, postprocess: Callable, loader: Iterable, device: torch.device,
             amp: str = "none", progress: bool = False) -> dict:
    """Predict every sample of ``loader`` and score it against its GT graph.

    Returns ``{"metrics": {"all": {...}, city: {...}}, "per_sample": {id: {...}},
    "predictions": {id: {"points", "scores", "graph"}}}``.
    """
    from algt.metrics import evaluate_graph

    per_sample, predictions = {}, {}
    iterator = loader
    if progress:
        from rich.progress import track

        iterator = track(loader, description="validate", transient=True)
    for images, targets in iterator:
        preds = predict_batch(model, postprocess, images.to(device), amp)
        for target, pred in zip(targets, preds):
            sid = target["sample_id"]
            predictions[sid] = pred
            per_sample[sid] = {k: float(v) for k, v in evaluate_graph(target["graph"], pred["graph"]).items()}
    return {"metrics": pool_metrics(per_sample), "per_sample": per_sample, "predictions": predictions}


# ----------------------------------------------------------------------------- a whole run

class _ListDataset(torch.utils.data.Dataset):
    def __init__(self, items):
        self.items = items

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        return self.items[i]


def _train_batches(cfg: Mapping, start_step: int, rank: int, world: int) -> Iterator:
    data, m = cfg["data"], cfg["model"]
    rep, n = m["representation"], m["points"]
    view = (m["input_crop"], m["input_size"])
    augment = data["augment"] if data["augment"]["enabled"] else None
    g = torch.Generator().manual_seed(int(cfg["seed"]))  # keeps DataLoader seeding off the global RNG
    workers = int(data["num_workers"])
    if data["stream"]:
        stream = SyntheticStreamDataset(int(cfg["seed"]), data["stream_split"], rep, n, augment, rank=rank,
                                        world_size=world, batch_size=int(data["batch_size"]),
                                        start_step=start_step, view=view)
        return iter(stream)
    if not data["train_dir"]:
        raise ValueError("config: set data.train_dir (a sample directory) or data.stream=true")
    # the SDF target images are read only when a stage trains the regressor masks
    masks = any({**cfg["loss"], **s["losses"]}["mask_weight"] > 0 for s in cfg["stages"])
    dataset = SampleDirDataset(data["train_dir"], rep, n, augment, with_targets=masks, view=view,
                               cache=bool(data["cache"]))
    sampler = StepBatchSampler(len(dataset), int(data["batch_size"]), int(cfg["seed"]), start_step, rank, world)
    return iter(DataLoader(dataset, batch_sampler=sampler, collate_fn=collate_fn, num_workers=workers,
                           generator=g))


def build_val_loader(cfg: Mapping) -> DataLoader | None:
    """Validation loader from ``data.val_dir`` or ``data.val_samples`` synthetic val samples (or None)."""
    data, m = cfg["data"], cfg["model"]
    rep, n = m["representation"], m["points"]
    view = (m["input_crop"], m["input_size"])
    if data["val_dir"]:
        dataset = SampleDirDataset(data["val_dir"], rep, n, with_targets=False, view=view, cache=bool(data["cache"]))
    elif data["val_samples"]:
        from algt.data.synthetic import generate_samples

        samples = generate_samples(int(data["val_samples"]), seed=int(cfg["seed"]), split="eval")
        dataset = _ListDataset([sample_to_item(s, rep, n, view=view, with_sdf=False) for _, s in samples])
    else:
        return None
    return DataLoader(dataset, batch_size=int(data["batch_size"]), shuffle=False, collate_fn=collate_fn,
                      num_workers=int(data["num_workers"]))


def _set_stage_trainable(model: torch.nn.Module, stage: Mapping) -> None:
    if getattr(model, "has_regressor", False):
        model.set_regressor_trainable(not stage["freeze_regressor"])


class _RunLog:
    """metrics.jsonl + TensorBoard events + rich progress bar (rank 0 only)."""

    def __init__(self, out_dir: Path, total: int, start: int, enabled: bool, progress: bool):
        self.enabled = enabled
        self.writer = None
        self.progress = None
        if not enabled:
            return
        from torch.utils.tensorboard import SummaryWriter

        self.jsonl = open(out_dir / "metrics.jsonl", "a")
        self.writer = SummaryWriter(str(out_dir / "tensorboard"), purge_step=start if start else None)
        if progress:
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                                       TimeRemainingColumn)

            self.progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                                     TextColumn("loss {task.fields[loss]}"), TimeElapsedColumn(), TextColumn("ETA"),
                                     TimeRemainingColumn())
            self.progress.start()
            self.task = self.progress.add_task("train", total=total, completed=start, loss="-")

    def record(self, kind: str, step: int, values: Mapping[str, float], **extra) -> None:
        if not self.enabled:
            return
        self.jsonl.write(json.dumps({"kind": kind, "step": step, **extra, **values}) + "\n")
        self.jsonl.flush()
        for k, v in values.items():
            if isinstance(v, (int, float)) and math.isfinite(v):
                self.writer.add_scalar(f"{kind}/{k}", v, step)

    def advance(self, stage: str, step: int, loss: float) -> None:
        if self.progress is not None:
            self.progress.update(self.task, completed=step, description=f"train [{stage}]", loss=f"{loss:.4f}")

    def print(self, text: str) -> None:
        if not self.enabled:
            return
        if self.progress is not None:
            self.progress.console.print(text)
        else:
            print(text, flush=True)

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()
        if self.enabled:
            self.writer.close()
            self.jsonl.close()


def _keep_earlier_config(path: Path, cfg: Mapping, step: int) -> None:
    """A resumed run with another config keeps the earlier ``config.yaml`` beside the new one."""
    import yaml

    if not path.is_file():
        return
    text = path.read_text()
    try:
        same = yaml.safe_load(text) == dict(cfg)
    except yaml.YAMLError:
        same = False
    if same:
        return
    keep = path.with_name(f"config.before-step{step}.yaml")
    n = 1
    while keep.exists():
        if keep.read_text() == text:
            return
        n += 1
        keep = path.with_name(f"config.before-step{step}-{n}.yaml")
    atomic_write(keep, text)


def _trim_log(path: Path, step: int) -> None:
    """Drop the ``metrics.jsonl`` rows after ``step`` (and a line cut by a kill)."""
    if not path.is_file():
        return
    lines = path.read_text().splitlines(keepends=True)
    kept = []
    for line in lines:
        try:
            row = json.loads(line)
        except ValueError:
            continue  # half a line: the process died while writing it
        if not line.endswith("\n"):
            continue
        if isinstance(row, dict) and isinstance(row.get("step"), int) and row["step"] > step:
            continue
        kept.append(line)
    if kept != lines:
        atomic_write(path, "".join(kept))


def _check_data_dirs(cfg: Mapping) -> None:
    """FileNotFoundError / ValueError naming the config key when the data cannot be read."""
    from algt.data.sample import list_samples

    data = cfg["data"]
    if not data["stream"] and not data["train_dir"]:
        raise ValueError("config: set data.train_dir (a sample directory) or data.stream=true")
    for key in ("train_dir", "val_dir"):
        if data[key] and not (key == "train_dir" and data["stream"]):
            try:
                found = list_samples(data[key])
            except FileNotFoundError:
                raise FileNotFoundError(f"{data[key]}: not a sample directory (data.{key})") from None
            if not found:
                raise FileNotFoundError(f"{data[key]}: no complete samples (*-graph.gpickle) in this directory "
                                        f"(data.{key})")


def _is_better(value: float, best: float | None, mode: str) -> bool:
    if not math.isfinite(value):
        return False
    return best is None or (value > best if mode == "max" else value < best)


def fit(cfg: Mapping, out_dir: str | os.PathLike, resume: str | os.PathLike | None = None,
        stop_after: int | None = None, progress: bool = True, allow_config_change: bool = False) -> torch.nn.Module:
    """Train as ``cfg`` says, writing checkpoints and logs to ``out_dir``; return the model.

    ``resume``: a checkpoint of an earlier run of the same config to continue from; a config
    that differs from the checkpoint's is refused (:func:`algt.config.check_resume`) unless
    ``allow_config_change``. The run's earlier ``config.yaml`` is then kept as
    ``config.before-step<N>.yaml``, and ``metrics.jsonl`` rows logged after the checkpoint
    (by the killed process) are dropped, so that the resumed log has each step once.
    ``stop_after``: stop right after this global step without writing anything (as if the
    process were killed there; used to test ``resume``).
    """
    out_dir = Path(out_dir)
    tcfg = cfg["train"]
    _check_data_dirs(cfg)  # before anything is written
    resumed = None
    if resume is not None:
        resumed = load_checkpoint(resume)
        check_resume(resumed["config"], cfg, str(resume), allow_config_change)
    torch.set_num_threads(int(tcfg["threads"]) or dist_utils.default_threads())
    device = dist_utils.init_distributed(tcfg["device"])
    rank, world = dist_utils.rank(), dist_utils.world_size()
    main = rank == 0
    if main:
        make_directory(out_dir)
        if resumed is not None:
            _keep_earlier_config(out_dir / "config.yaml", cfg, int(resumed["step"]))
            _trim_log(out_dir / "metrics.jsonl", int(resumed["step"]))
        save_config(cfg, out_dir / "config.yaml")

    seed = int(cfg["seed"])
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)  # the same initial weights on every rank
    model = models.build_model(dict(cfg["model"])).to(device)
    if tcfg["channels_last"]:
        model = model.to(memory_format=torch.channels_last)
    postprocess = models.build_postprocess({**cfg["postprocess"], "representation": cfg["model"]["representation"]})
    optimizer = build_optimizer(model, tcfg)
    stages = list(cfg["stages"])
    scheduler = build_scheduler(optimizer, stages, int(tcfg["warmup_steps"]), float(tcfg["min_lr_ratio"]))
    scaler = torch.amp.GradScaler("cuda") if tcfg["amp"] == "fp16" else None
    torch.manual_seed(seed + rank)  # dropout differs per rank
    step, best = 0, {}
    if resume is not None:
        if main:  # a checkpoint write cut by the kill leaves its hidden temporary file behind
            remove_stale_temporaries(out_dir, Path(resume).parent)
        ckpt = resumed
        load_weights(model, ckpt, resume)
        optimizer.load_state_dict(ckpt["optimizer"])
        scheduler.load_state_dict(ckpt["scheduler"])
        step, best = int(ckpt["step"]), dict(ckpt.get("best") or {})
        ranks = ckpt.get("rng_ranks")
        if ranks is not None and len(ranks) != world:
            raise ValueError(f"{resume}: written by a run of {len(ranks)} process(es); resume it with "
                             f"{len(ranks)} (this run has {world}): each rank continues its own RNG stream")
        if ranks is not None:
            set_rng_state(ranks[rank])  # every rank its own stream (dropout masks differ per rank)
        elif world == 1:
            set_rng_state(ckpt["rng"])
        else:
            raise ValueError(f"{resume}: holds one process's RNG state only (a checkpoint-best.pt, or written "
                             f"by an older algt); resume a run of {world} processes from its checkpoint-last.pt")

    total = total_steps(cfg)
    val_loader = build_val_loader(cfg) if main else None
    log = _RunLog(out_dir, total, step, enabled=main, progress=progress)
    last_ckpt = {"path": str(resume) if resume else None, "step": step if resume else None}

    def checkpoint(name: str, metrics: Mapping | None = None) -> None:
        # checkpoint-last.pt is written at the same step on every rank: it gathers each rank's RNG
        rng_ranks = dist_utils.all_gather_object(rng_state()) if name == LAST else None
        if main:
            save_checkpoint(out_dir / name, model=model, optimizer=optimizer, scheduler=scheduler, step=step,
                            config=cfg, metrics=metrics, best=best, rng_ranks=rng_ranks)
            if name == LAST:
                last_ckpt.update(path=str(out_dir / name), step=step)

    def validate() -> None:
        if main and val_loader is not None:
            result = evaluate(model, postprocess, val_loader, device, tcfg["amp"])
            pooled = result["metrics"]
            log.record("val", step, pooled["all"])
            for city, values in pooled.items():
                if city != "all":
                    log.record(f"val_{city}", step, values)
            metric = tcfg["best_metric"]
            if metric not in pooled["all"]:
                raise ValueError(f"config: train.best_metric={metric!r} is not a validation metric "
                                 f"(choose from {sorted(pooled['all'])})")
            value = pooled["all"][metric]
            log.print(f"step {step}: val " + " ".join(f"{k}={v:.3f}" for k, v in pooled["all"].items()))
            if _is_better(value, best.get("value"), tcfg["best_mode"]):
                best.update(metric=metric, value=float(value), step=step)
                checkpoint(BEST, pooled["all"])
        dist_utils.barrier()

    try:
        stage_index, _ = stage_at(stages, step)
        for si in range(stage_index, len(stages)):
            stage = stages[si]
            stage_end = sum(s["steps"] for s in stages[: si + 1])
            _set_stage_trainable(model, stage)
            criterion = models.build_criterion({**cfg["loss"], **stage["losses"]})
            train_model = model
            if world > 1:
                ids = [device.index] if device.type == "cuda" else None
                # a zero loss weight leaves a head without gradient: DDP must look for unused parameters
                weights = {**cfg["loss"], **stage["losses"]}
                unused = any(float(weights[k]) == 0 for k in ("alpha", "beta", "mask_weight") if k in weights)
                train_model = torch.nn.parallel.DistributedDataParallel(model, device_ids=ids,
                                                                        find_unused_parameters=unused)
            batches = _train_batches(cfg, step, rank, world)
            while step < stage_end:
                marks = [stage_end]
                for every in (int(tcfg["val_every"]), int(tcfg["ckpt_every"])):
                    if every > 0:
                        marks.append((step // every + 1) * every)
                if stop_after is not None:
                    marks.append(max(stop_after, step + 1))
                chunk = min(marks) - step

                def on_step(s: int, logs: dict) -> None:
                    log.advance(stage["name"], s, logs["loss"])
                    if s % max(int(tcfg["log_every"]), 1) == 0 or s == stage_end:
                        log.record("train", s, logs, stage=stage["name"])

                try:
                    train_one_epoch(train_model, criterion, batches, optimizer, scheduler, device, first_step=step,
                                    num_steps=chunk, amp=tcfg["amp"], grad_clip=float(tcfg["grad_clip"]),
                                    scaler=scaler, on_step=on_step)
                except NonFiniteLossError as exc:
                    where = (f"the last good checkpoint is {last_ckpt['path']} (step {last_ckpt['step']})"
                             if last_ckpt["path"] else "no checkpoint was written yet in this run")
                    raise NonFiniteLossError(f"{exc} in stage {stage['name']!r}: training stopped; {where}. "
                                             "Lower train.lr, check the data, or use train.grad_clip.") from None
                step += chunk
                dist_utils.broadcast_buffers(model)
                if stop_after is not None and step >= stop_after:
                    return model
                val_due = int(tcfg["val_every"]) > 0 and step % int(tcfg["val_every"]) == 0
                if val_due or step == total:
                    validate()
                ckpt_due = int(tcfg["ckpt_every"]) > 0 and step % int(tcfg["ckpt_every"]) == 0
                if ckpt_due or step == stage_end:
                    checkpoint(LAST)
        return model
    finally:
        log.close()
