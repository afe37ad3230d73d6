"""Running the plan of ``algt paper-tables``: prepare the Palo Alto splits, train, evaluate with the
official metrics, write the tables; every step resumable."""

from __future__ import annotations

import json
from pathlib import Path

from rich.console import Console

from algt.fileio import atomic_write
from algt.graph.io import save_benchmark_pickle
from algt.paper.plan import PREPARED, Evaluation, Plan
from algt.paper.tables import write_tables

__all__ = ["prepare_split", "evaluate_checkpoint", "run_plan"]

# torch, the data and the training are imported inside the functions: the plan and the dry run
# (algt paper-tables --dry-run) import this package and need none of them.


def prepare_split(plan: Plan, split: str, workers: int, max_samples: int | None, console) -> None:
    from algt.data.urbanlanegraph import prepare_city

    out = plan.split_dirs[split]
    stats = prepare_city(plan.data_root, out, plan.city, split, workers=workers, max_samples=max_samples,
                         cache_dir=out.parent / ".cache", console=console)
    summary = {"city": plan.city, "split": split, "tiles": stats.tiles, "attempts": stats.attempts,
               "samples": stats.written + stats.existing}
    atomic_write(out / PREPARED, json.dumps(summary, indent=1).encode())
    plan.split_status[split] = "prepared"


def evaluate_checkpoint(path: Path, split_dir: Path, city: str, split: str, device) -> dict:
    """Score a checkpoint on a prepared split with the official metrics (pooled like the benchmark);
    also returns the predicted graphs as a submission ``R[city][split][sample_id]``."""
    from algt.checkpoint import load_checkpoint
    from algt.data.loaders import sample_dir_loader
    from algt.engine import evaluate
    from algt.graph.representation import Representation
    from algt.inference import load_predictor

    model, postprocess, cfg = load_predictor(path, device)  # the weights verified, as every load
    step = int(load_checkpoint(path)["step"])
    m = cfg["model"]
    loader = sample_dir_loader(split_dir, view=(m["input_crop"], m["input_size"]),
                               batch_size=int(cfg["data"]["batch_size"]), representation=Representation.from_config(m))
    result = evaluate(model, postprocess, loader, device, cfg["train"]["amp"])
    submission = {city: {split: {sid: p["graph"] for sid, p in result["predictions"].items()}}}
    return {"checkpoint": str(path), "step": step, "split": split, "samples": len(loader.dataset),
            "metrics": result["metrics"], "per_sample": result["per_sample"], "submission": submission}


def run_plan(plan: Plan, *, workers: int = 1, max_samples: int | None = None, progress: bool = True,
             console=None) -> Plan:
    """Prepare the splits, train, evaluate and write the tables; what is done is skipped.

    ``workers``: processes for preparing a split; ``max_samples``: cap on the sample attempts of
    each split (None: the whole split, the method's protocol; a cap is for a quick look).

    Under ``torchrun`` every process runs this: rank 0 prepares and evaluates, all train (DDP).
    The tables are rewritten after every evaluation, so an interrupted run leaves valid tables.
    """
    import torch

    from algt import distributed as dist_utils
    from algt.training import fit

    console = console or Console()
    for split in ("train", "eval"):
        if plan.split_status[split].startswith("absent"):
            raise FileNotFoundError(plan.split_status[split][len("absent: "):])
    device = dist_utils.init_distributed(plan.trainings[0].config["train"]["device"] if plan.trainings else "auto")
    main = dist_utils.is_main_process()
    needed = {e.split for e in plan.evaluations.values() if e.skip_reason is None} | {"train", "eval"}
    for split in ("train", "eval", "test"):
        if split in needed and plan.split_status[split] == "to prepare":
            if main:
                console.rule(f"prepare {plan.city}/{split}")
                prepare_split(plan, split, workers, max_samples, console)
            dist_utils.barrier()
            plan.split_status[split] = "prepared"

    # decided once, identically on every rank (rank 0 writes results while the others wait)
    todo: dict[Path, Evaluation] = {}
    for evaluation in plan.evaluations.values():
        if not evaluation.done and evaluation.skip_reason is None:
            todo.setdefault(evaluation.path, evaluation)
    for training in plan.trainings:
        if not training.needed:
            continue
        if not training.done:
            if main:
                console.rule(f"train {training.name} ({', '.join(r.label for r in training.rows)})")
            last = training.run_dir / "checkpoint-last.pt"
            fit(training.config, training.run_dir, resume=last if training.step else None, progress=progress)
            training.step = training.total_steps
        for evaluation in [e for e in todo.values() if e.training is training]:
            if main:
                path = training.run_dir / evaluation.checkpoint
                if not path.is_file():  # no validation ever ran: the final weights
                    path = training.run_dir / "checkpoint-last.pt"
                console.rule(f"evaluate {training.name} on {plan.city}/{evaluation.split} ({path.name})")
                result = evaluate_checkpoint(path, plan.split_dirs[evaluation.split], plan.city, evaluation.split,
                                             device)
                save_benchmark_pickle(result.pop("submission"),
                                      training.run_dir / f"submission-{evaluation.split}.pickle")
                atomic_write(evaluation.path, json.dumps(result, indent=1).encode())
                write_tables(plan)
                overall = result["metrics"]["all"]
                console.print(" ".join(f"{k}={v:.3f}" for k, v in overall.items()))
            dist_utils.barrier()
        if device.type == "cuda":
            torch.cuda.empty_cache()
    if main:
        write_tables(plan)
    return plan
