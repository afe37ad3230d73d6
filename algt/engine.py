"""Training and prediction loops, pure: they take built objects and iterators and return values.

* :func:`train_steps` runs a number of optimisation steps on an iterator of batches (the one
  training step: the run, the benches and the GPU check all call it), each phase labelled for
  ``torch.profiler`` (:data:`STEP_PHASES`, ``bench/profile_train.py``);
* :func:`enter_stage`: the one stage rule (the regressor frozen or not, the stage's loss weights);
* :func:`predict_batch` predicts the graphs of a batch of images;
* :func:`predict_loader` predicts the graphs of every item of a loader (the one prediction loop);
* :func:`evaluate` predicts graphs for a loader and scores them with the official metrics
  (:mod:`algt.metrics`), pooled per city and over all samples;
* the optimiser and learning-rate schedule of a run (:func:`build_optimizer`, :func:`build_scheduler`).

A whole run (stages, checkpoints, logs, validation, DDP, resume) is :func:`algt.training.fit`;
its loaders are :mod:`algt.data.loaders`.
"""

from __future__ import annotations

import contextlib
import math
from typing import Callable, Iterable, Iterator, Mapping

import torch

from algt import distributed as dist_utils
from algt.data.dataset import city_of
from algt.device import amp_available

__all__ = ["NonFiniteLossError", "STEP_PHASES", "autocast", "build_optimizer", "build_scheduler", "stage_at",
           "enter_stage", "train_steps", "predict_batch", "predict_loader", "evaluate", "pool_metrics"]


class NonFiniteLossError(RuntimeError):
    """The loss became NaN or infinite: the run stops, the last good checkpoint stays."""


# ----------------------------------------------------------------------------- building blocks

def autocast(device: torch.device, amp: str):
    """Autocast context for ``train.amp`` (none | bf16 | fp16); fp16 needs CUDA."""
    if amp == "none":
        return contextlib.nullcontext()
    if not amp_available(amp, device):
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
    # fused: one kernel over all tensors instead of ~10 small ops per tensor (2.5x faster steps of the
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


def enter_stage(model: torch.nn.Module, cfg: Mapping, stage: Mapping):
    """Set ``model`` up for ``stage`` (a ``stages:`` entry of run config ``cfg``) and return its
    criterion: the regressor (if the model has one) frozen when ``stage.freeze_regressor``, the loss
    weights those of ``cfg["loss"]`` updated by ``stage["losses"]``."""
    from algt import models

    core = getattr(model, "module", model)  # under DDP
    if getattr(core, "has_regressor", False):
        core.set_regressor_trainable(not stage["freeze_regressor"])
    return models.build_criterion({**cfg["loss"], **stage["losses"]})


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


# the record_function labels of one training step, in order (bench/profile_train.py tabulates them)
STEP_PHASES = ("data", "forward", "criterion", "backward", "clip", "optimizer")


def _phase(name: str):
    return torch.profiler.record_function(f"step.{name}")


def train_steps(model: torch.nn.Module, criterion: Callable, batches: Iterator, optimizer, scheduler,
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
        with _phase("data"):
            images, targets = next(batches)
            images, targets = _to_device(images, targets, device)
        with _phase("forward"), autocast(device, amp):
            outputs = model(images)
        with _phase("criterion"):
            losses = criterion(_float_outputs(outputs), targets)
            loss = losses["loss"]
            logs = dist_utils.all_reduce_mean(
                {k: float(v.detach()) for k, v in losses.items() if torch.is_tensor(v) and v.numel() == 1}, device)
        if not math.isfinite(logs["loss"]):
            terms = ", ".join(f"{k}={v:.4g}" for k, v in logs.items())
            raise NonFiniteLossError(f"non-finite loss at step {step + 1} ({terms})")
        with _phase("backward"):
            optimizer.zero_grad(set_to_none=True)
            if scaler is not None:
                scaler.scale(loss).backward()
                scaler.unscale_(optimizer)
            else:
                loss.backward()
        with _phase("clip"):
            params = [p for g in optimizer.param_groups for p in g["params"] if p.grad is not None]
            logs.update(_head_grad_norms(model))
            grad_norm = torch.nn.utils.clip_grad_norm_(params, grad_clip if grad_clip > 0 else float("inf"))
        with _phase("optimizer"):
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

@torch.inference_mode()  # no autograd bookkeeping at all (no_grad still tracks versions and views)
def predict_batch(model: torch.nn.Module, postprocess: Callable, images: torch.Tensor, amp: str = "none") -> list[dict]:
    """Images (B, 3, 512, 512) in [0, 1] -> per image ``{"points", "scores", "graph"}``
    (proposals in ROI pixels, their scores, the aggregated DiGraph), plus ``"lane_prob"`` where the
    model predicts lane masks (mask head or ego-lane regressor): the context-lane probability,
    an (s, s) float32 array over the model's view (its ``input_crop`` px square at the context's centre)."""
    model.eval()
    with autocast(images.device, amp):
        outputs = _float_outputs(model(images))
    results = list(postprocess(outputs))
    if "context_mask" in outputs:
        for result, prob in zip(results, outputs["context_mask"].detach().sigmoid()[:, 0].cpu().numpy()):
            result["lane_prob"] = prob
    return results


def pool_metrics(per_sample: Mapping[str, Mapping[str, float]]) -> dict[str, dict[str, float]]:
    """Per-sample metric dicts ``{sample_id: {...}}`` -> ``{"all": ..., city: ...}``, pooled like
    the benchmark: NaN-ignoring mean over each city's samples, then over the cities ("all")."""
    from algt.metrics import pool_cities, pool_samples

    by_city: dict[str, dict] = {}
    for sid, m in per_sample.items():
        by_city.setdefault(city_of(sid), {})[sid] = m
    per_city = {city: pool_samples(samples) for city, samples in by_city.items()}
    return {"all": pool_cities(per_city), **per_city}


def predict_loader(model: torch.nn.Module, postprocess: Callable, loader: Iterable, device: torch.device,
                   amp: str = "none", progress: str | None = None, console=None) -> Iterator[tuple[dict, dict]]:
    """``(target, prediction)`` for every item of ``loader`` (batches of ``(images, targets)``, as
    :func:`algt.data.dataset.collate_fn` makes them), in the loader's order; a prediction is
    :func:`predict_batch`'s. ``progress``: a progress-bar label (None: no bar)."""
    iterator = loader
    if progress:
        from rich.progress import track

        iterator = track(loader, description=progress, transient=True, console=console)
    for images, targets in iterator:
        yield from zip(targets, predict_batch(model, postprocess, images.to(device), amp))


def evaluate(model: torch.nn.Module, postprocess: Callable, loader: Iterable, device: torch.device,
             amp: str = "none", progress: bool = False) -> dict:
    """Predict every sample of ``loader`` (:func:`predict_loader`) and score it against its GT graph.

    Returns ``{"metrics": {"all": {...}, city: {...}}, "per_sample": {id: {...}},
    "predictions": {id: {"points", "scores", "graph"}}}``.
    """
    from algt.metrics import evaluate_graph

    per_sample, predictions = {}, {}
    for target, pred in predict_loader(model, postprocess, loader, device, amp, "validate" if progress else None):
        sid = target["sample_id"]
        predictions[sid] = pred
        per_sample[sid] = {k: float(v) for k, v in evaluate_graph(target["graph"], pred["graph"]).items()}
    return {"metrics": pool_metrics(per_sample), "per_sample": per_sample, "predictions": predictions}
