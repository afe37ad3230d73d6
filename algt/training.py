"""A whole training run: :func:`fit`.

Stages from the config, AdamW with a warm-up + cosine schedule per stage, gradient clipping,
autocast (bf16 on CPU, fp16/bf16 on CUDA), DDP under torchrun, periodic validation,
``checkpoint-last.pt`` / ``checkpoint-best.pt``, ``metrics.jsonl`` and TensorBoard events in the
output directory (:class:`RunLog`), and ``--resume``. The loops are :mod:`algt.engine`'s, the
loaders :mod:`algt.data.loaders`'; the CLI is ``algt/commands/train.py``.

Steps are counted globally over the stages; the batch of step ``s`` depends only on the seed and
``s`` (:mod:`algt.data.dataset`), and every rank's RNG states are part of ``checkpoint-last.pt``,
so a run resumed from it (with as many processes) ends with the same weights as an uninterrupted run.
"""

from __future__ import annotations

import json
import math
import os
import random
from pathlib import Path
from typing import Mapping

import numpy as np
import torch

from algt import distributed as dist_utils
from algt import models
from algt.checkpoint import load_checkpoint, load_weights, rng_state, save_checkpoint, set_rng_state
from algt.config import check_resume, save_config, total_steps
from algt.data.loaders import build_val_loader, train_batches
from algt.device import amp_available
from algt.engine import (NonFiniteLossError, build_optimizer, build_scheduler, enter_stage, evaluate, stage_at,
                         train_steps)
from algt.fileio import atomic_write, make_directory, remove_stale_temporaries

__all__ = ["LAST", "BEST", "RunLog", "build_training", "fit"]

LAST = "checkpoint-last.pt"
BEST = "checkpoint-best.pt"


class RunLog:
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


def build_training(cfg: Mapping, device: torch.device) -> tuple[torch.nn.Module, torch.optim.Optimizer, object]:
    """The model (initialised from ``torch.manual_seed(cfg.seed)``, on ``device``, channels-last if
    ``train.channels_last``), its AdamW optimizer and learning-rate schedule, as :func:`fit` trains
    them (the benches build theirs here too)."""
    tcfg = cfg["train"]
    torch.manual_seed(int(cfg["seed"]))  # the same initial weights on every rank
    model = models.build_model(dict(cfg["model"])).to(device)
    if tcfg["channels_last"]:
        model = model.to(memory_format=torch.channels_last)
    optimizer = build_optimizer(model, tcfg)
    scheduler = build_scheduler(optimizer, list(cfg["stages"]), int(tcfg["warmup_steps"]), float(tcfg["min_lr_ratio"]))
    return model, optimizer, scheduler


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
    if not amp_available(tcfg["amp"], device):  # before anything is written
        raise ValueError("train.amp=fp16 needs a CUDA device; use train.amp=bf16 on CPU")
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
    model, optimizer, scheduler = build_training(cfg, device)
    postprocess = models.build_postprocess(cfg)
    stages = list(cfg["stages"])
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
    log = RunLog(out_dir, total, step, enabled=main, progress=progress)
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
            criterion = enter_stage(model, cfg, stage)
            train_model = model
            if world > 1:
                ids = [device.index] if device.type == "cuda" else None
                # a zero loss weight leaves a head without gradient: DDP must look for unused parameters
                weights = {**cfg["loss"], **stage["losses"]}
                unused = any(float(weights[k]) == 0 for k in ("alpha", "beta", "mask_weight") if k in weights)
                train_model = torch.nn.parallel.DistributedDataParallel(model, device_ids=ids,
                                                                        find_unused_parameters=unused)
            batches = train_batches(cfg, step, rank, world)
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
                    train_steps(train_model, criterion, batches, optimizer, scheduler, device, first_step=step,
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
