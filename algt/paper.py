"""The method's two tables on the real UrbanLaneGraph data, with its own protocol (``algt paper-tables``).

Protocol (the method's): **Palo Alto only**. Every model trains on the Palo Alto train tiles; the
ablation table is scored on the Palo Alto eval (validation) tiles, the comparison table on the
Palo Alto test tiles. The public release withholds the test tiles: without
``<data>/paloalto/tiles/test/`` the test-set row is listed and skipped with that reason.

Rows (``ABLATION_ROWS``, ``TEST_ROWS``) name a config of ``configs/paper/``. Rows whose resolved
configs are equal share one training: "Polyline", "PSPNet" and "(4,4,128,10)" are the ablation
base model (``ablation.yaml``), and the test-set model (``default.yaml``, PSPNet + ResNet-50) is the
"PSPNet + ResNet-50" ablation row's training, so 9 + 1 rows need 7 trainings. Ablation rows are
scored with the final weights (``checkpoint-last.pt``: no selection on the split they are scored
on); the test row with ``checkpoint-best.pt``, chosen on the eval split during training.

Layout under ``out`` (every step resumable, row by row)::

    data/<city>/{train,eval,test}/     prepared samples (``.prepared.json`` once complete)
    runs/<training>/                   algt train output; eval-<split>.json, submission-<split>.pickle
    ablation.md, ablation.json         the ablation table, each row beside the published figures
    test.md, test.json                 the test-set table, likewise

:func:`build_plan` resolves the rows into trainings and evaluations (with their status and the
time they would take at given or measured step rates); :func:`run_plan` does what is left;
:func:`write_tables` writes both tables from what is done. :func:`mask_iou` scores the ego-lane
regressor's masks (the CPU-scale faithful check in ``tests/test_paper_faithful.py`` uses it).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping

__all__ = ["CITY", "Row", "ABLATION_ROWS", "TEST_ROWS", "PUBLISHED_ABLATION_BASE", "PUBLISHED_TEST",
           "Training", "Evaluation", "Plan", "paper_configs_dir", "build_plan", "measure_step_rates",
           "run_plan", "write_tables", "format_plan", "mask_iou"]

CITY = "paloalto"
PREPARED = ".prepared.json"

# Published figures of the method (Palo Alto), as recorded in this project (README, issue 12). The
# ablation rows "Polyline", "PSPNet" and "(4,4,128,10)" carry the same figures: they are one model.
# None: not recorded in algt (see the paper); the table then shows "n/a".
PUBLISHED_ABLATION_BASE = {"topo_precision": 0.479, "topo_recall": 0.420, "geo_precision": 0.639,
                           "geo_recall": 0.594, "apls": 0.664, "sda@20": 0.251, "sda@50": 0.479, "iou": 0.338}
PUBLISHED_TEST = {"topo_precision": 0.481, "topo_recall": 0.437, "geo_precision": 0.645, "geo_recall": 0.606,
                  "apls": 0.714, "sda@20": 0.224, "sda@50": 0.497, "iou": 0.343}


@dataclass(frozen=True)
class Row:
    """One row of a table: ``config`` is a file of ``configs/paper/``; ``split`` the one it is scored on."""

    table: str  # "ablation" | "test"
    group: str
    label: str
    config: str
    split: str
    published: Mapping[str, float] | None = None


ABLATION_ROWS = (
    Row("ablation", "Representation", "Polyline", "polyline.yaml", "eval", PUBLISHED_ABLATION_BASE),
    Row("ablation", "Representation", "Bezier", "bezier.yaml", "eval"),
    Row("ablation", "Backbone", "ResNet-50", "backbone-resnet50.yaml", "eval"),
    Row("ablation", "Backbone", "ViT", "backbone-vit_b_16.yaml", "eval"),
    Row("ablation", "Backbone", "PSPNet", "backbone-pspnet.yaml", "eval", PUBLISHED_ABLATION_BASE),
    Row("ablation", "Backbone", "PSPNet + ResNet-50", "backbone-pspnet+resnet50.yaml", "eval"),
    Row("ablation", "Architecture", "(1,1,64,10)", "arch-1-1-64-10.yaml", "eval"),
    Row("ablation", "Architecture", "(2,2,128,20)", "arch-2-2-128-20.yaml", "eval"),
    Row("ablation", "Architecture", "(4,4,128,10)", "arch-4-4-128-10.yaml", "eval", PUBLISHED_ABLATION_BASE),
)
TEST_ROWS = (Row("test", "Palo Alto test", "ALGT (PSPNet + ResNet-50)", "default.yaml", "test", PUBLISHED_TEST),)


def paper_configs_dir() -> Path:
    """The repository's ``configs/paper/`` (algt is installed from its checkout)."""
    path = Path(__file__).resolve().parents[1] / "configs" / "paper"
    if not path.is_dir():
        raise FileNotFoundError(f"{path}: configs/paper folder not found; pass --configs DIR")
    return path


@dataclass
class Training:
    """One distinct training: ``name`` = its run directory under ``out/runs/``."""

    name: str
    config: dict
    rows: list[Row]
    run_dir: Path
    step: int = 0  # steps already done (checkpoint-last.pt)
    rates: dict[str, float] | None = None  # stage name -> steps/s (per process)
    needed: bool = True  # False when every row of it is skipped (e.g. no test tiles)

    @property
    def total_steps(self) -> int:
        return sum(int(s["steps"]) for s in self.config["stages"])

    @property
    def done(self) -> bool:
        return self.step >= self.total_steps

    def seconds_left(self) -> float | None:
        """Training time still to go at ``rates`` (None: no rate known)."""
        if self.rates is None:
            return None
        left, start = 0.0, 0
        for stage in self.config["stages"]:
            n = int(stage["steps"])
            todo = max(0, min(n, start + n - self.step))
            start += n
            if todo:
                rate = self.rates.get(stage["name"])
                if not rate:
                    return None
                left += todo / rate
        return left


@dataclass
class Evaluation:
    """A training scored on one split with one checkpoint; ``result`` once done."""

    training: Training
    split: str
    checkpoint: str  # "checkpoint-last.pt" | "checkpoint-best.pt"
    skip_reason: str | None = None

    @property
    def path(self) -> Path:
        return self.training.run_dir / f"eval-{self.split}.json"

    @property
    def done(self) -> bool:
        return self.path.is_file()

    def result(self) -> dict | None:
        return json.loads(self.path.read_text()) if self.done else None


@dataclass
class Plan:
    data_root: Path
    out_dir: Path
    city: str
    split_dirs: dict[str, Path]
    split_status: dict[str, str]  # "prepared" | "to prepare" | "absent: <why>"
    trainings: list[Training]
    evaluations: dict[tuple[str, str], Evaluation]  # (row config, split) -> evaluation
    rows: list[Row]
    gpus: int = 1
    steps_scale: float = 1.0
    notes: list[str] = field(default_factory=list)

    def evaluation_of(self, row: Row) -> Evaluation:
        return self.evaluations[(row.config, row.split)]


def _split_status(data_root: Path, city: str, split: str, split_dir: Path) -> str:
    if (split_dir / PREPARED).is_file():
        return "prepared"
    tiles = data_root / city / "tiles" / split
    if not tiles.is_dir():
        why = "the public release withholds the test tiles" if split == "test" else "no tile directory"
        return f"absent: {tiles} ({why})"
    return "to prepare"


def _row_config(configs_dir: Path, row: Row, split_dirs: Mapping[str, Path], overrides: Iterable[str],
                steps_scale: float) -> dict:
    from algt.config import load_config

    cfg = load_config(configs_dir / row.config, [f"data.train_dir={split_dirs['train']}",
                                                 f"data.val_dir={split_dirs['eval']}", *overrides])
    for stage in cfg["stages"]:
        stage["steps"] = max(1, int(round(int(stage["steps"]) * steps_scale)))
    return cfg


def _done_steps(run_dir: Path, cfg: Mapping) -> int:
    """Steps of ``run_dir/checkpoint-last.pt`` (0 if none); another config there is a ValueError."""
    from algt.checkpoint import load_checkpoint

    path = run_dir / "checkpoint-last.pt"
    if not path.is_file():
        return 0
    ckpt = load_checkpoint(path)
    saved = ckpt["config"]
    if any(saved.get(k) != cfg[k] for k in ("model", "loss", "stages", "train")):
        raise ValueError(f"{path}: trained with another config than this plan's {run_dir.name} "
                         "(other overrides or --steps-scale?); use another --out or remove that run")
    return int(ckpt["step"])


def build_plan(data_root, out_dir, *, configs_dir=None, overrides: Iterable[str] = (), steps_scale: float = 1.0,
               step_rate: float | None = None, gpus: int = 1, city: str = CITY,
               rows: Iterable[Row] | None = None) -> Plan:
    """Resolve the rows into distinct trainings and their evaluations, with what is already done.

    ``overrides``: ``key=value`` for every config (e.g. ``train.amp=bf16``); ``steps_scale``
    multiplies every stage's steps (at least 1: a quick look); ``step_rate``: steps/s per process
    for every training, for the time estimate (or :func:`measure_step_rates`); ``gpus``: processes
    of the planned run (each with the config's per-process batch).
    """
    data_root, out_dir = Path(data_root), Path(out_dir)
    if not data_root.is_dir():
        raise FileNotFoundError(f"{data_root}: no such directory (the raw UrbanLaneGraph root, holding {city}/)")
    configs_dir = Path(configs_dir) if configs_dir is not None else paper_configs_dir()
    if steps_scale <= 0:
        raise ValueError(f"--steps-scale must be positive, got {steps_scale}")
    rows = list(rows) if rows is not None else [*ABLATION_ROWS, *TEST_ROWS]
    split_dirs = {s: out_dir / "data" / city / s for s in ("train", "eval", "test")}
    status = {s: _split_status(data_root, city, s, d) for s, d in split_dirs.items()}
    overrides = list(overrides)

    trainings: dict[str, Training] = {}
    evaluations: dict[tuple[str, str], Evaluation] = {}
    for row in rows:
        cfg = _row_config(configs_dir, row, split_dirs, overrides, steps_scale)
        key = json.dumps(cfg, sort_keys=True, default=str)
        if key not in trainings:
            name = Path(row.config).stem
            trainings[key] = Training(name, cfg, [], out_dir / "runs" / name)
        training = trainings[key]
        training.rows.append(row)
        checkpoint = "checkpoint-best.pt" if row.table == "test" else "checkpoint-last.pt"
        skip = status[row.split][len("absent: "):] if status[row.split].startswith("absent") else None
        evaluations.setdefault((row.config, row.split), Evaluation(training, row.split, checkpoint, skip))
    for training in trainings.values():
        training.needed = any(e.skip_reason is None for e in evaluations.values() if e.training is training)
        training.step = _done_steps(training.run_dir, training.config)
        if step_rate is not None:
            training.rates = {s["name"]: float(step_rate) for s in training.config["stages"]}
    notes = []
    if status["train"].startswith("absent") or status["eval"].startswith("absent"):
        notes.append(f"{data_root / city}: needs tiles/train and tiles/eval (the raw UrbanLaneGraph layout)")
    return Plan(data_root, out_dir, city, split_dirs, status, list(trainings.values()), evaluations, rows,
                gpus=gpus, steps_scale=steps_scale, notes=notes)


# ----------------------------------------------------------------------------- step rates

def measure_step_rates(training: Training, steps: int = 5, device=None) -> dict[str, float]:
    """Steps/s of each stage of ``training`` on ``device`` (forward, loss, backward, AdamW step,
    under the config's autocast), on random inputs of the config's batch size and view; one
    warm-up step first. Pretrained weights are not loaded (they do not change the speed)."""
    import torch

    from algt import models
    from algt.engine import autocast, build_optimizer
    from algt.data.view import view_side

    cfg = training.config
    device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
    model = models.build_model({**cfg["model"], "pretrained": False, "weights_path": None}).to(device)
    optimizer = build_optimizer(model, cfg["train"])
    batch = int(cfg["data"]["batch_size"])
    side = view_side(512, cfg["model"]["input_crop"], cfg["model"]["input_size"])
    n_cp = models.num_control_points(dict(cfg["model"]))
    g = torch.Generator().manual_seed(0)
    images = torch.rand(batch, 3, side, side, generator=g).to(device)
    targets = [{"points": torch.rand(2, n_cp, 2, generator=g).to(device),
                "sdf_context": torch.rand(side, side, generator=g).to(device),
                "sdf_ego_context": torch.rand(side, side, generator=g).to(device)} for _ in range(batch)]
    rates = {}
    for stage in cfg["stages"]:
        if model.has_regressor:
            model.set_regressor_trainable(not stage["freeze_regressor"])
        criterion = models.build_criterion({**cfg["loss"], **stage["losses"]})
        model.train()

        def step():
            with autocast(device, cfg["train"]["amp"]):
                outputs = model(images)
            outputs = {k: v.float() if torch.is_tensor(v) and v.is_floating_point() else v for k, v in outputs.items()}
            loss = criterion(outputs, targets)["loss"]
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()

        step()
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        start = time.perf_counter()
        for _ in range(steps):
            step()
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        rates[stage["name"]] = steps / (time.perf_counter() - start)
    return rates


# ----------------------------------------------------------------------------- running

def _prepare_split(plan: Plan, split: str, workers: int, max_samples: int | None, console) -> None:
    from algt.data.urbanlanegraph import prepare_city
    from algt.fileio import atomic_write

    out = plan.split_dirs[split]
    stats = prepare_city(plan.data_root, out, plan.city, split, workers=workers, max_samples=max_samples,
                         cache_dir=out.parent / ".cache", console=console)
    summary = {"city": plan.city, "split": split, "tiles": stats.tiles, "attempts": stats.attempts,
               "samples": stats.written + stats.existing}
    atomic_write(out / PREPARED, json.dumps(summary, indent=1).encode())
    plan.split_status[split] = "prepared"


def _load_trained(path: Path, device):
    """A checkpoint -> (model in eval mode on ``device``, postprocess, its config)."""
    from algt import models
    from algt.checkpoint import load_checkpoint

    ckpt = load_checkpoint(path, map_location=device)
    cfg = ckpt["config"]
    model = models.build_model({**cfg["model"], "pretrained": False, "weights_path": None})
    model.load_state_dict(ckpt["model"])
    model.to(device).eval()
    postprocess = models.build_postprocess(cfg)
    return model, postprocess, cfg, int(ckpt["step"])


def evaluate_checkpoint(path: Path, split_dir: Path, city: str, split: str, device) -> dict:
    """Score a checkpoint on a prepared split with the official metrics (pooled like the benchmark);
    also returns the predicted graphs as a submission ``R[city][split][sample_id]``."""
    from algt.data.loaders import sample_dir_loader
    from algt.engine import evaluate
    from algt.graph.representation import Representation

    model, postprocess, cfg, step = _load_trained(path, device)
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
    from rich.console import Console

    from algt import distributed as dist_utils
    from algt.training import fit
    from algt.fileio import atomic_write
    from algt.graph.io import save_benchmark_pickle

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
                _prepare_split(plan, split, workers, max_samples, console)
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
        if torch.cuda.is_available():
            torch.cuda.empty_cache()
    if main:
        write_tables(plan)
    return plan


# ----------------------------------------------------------------------------- tables

def _fmt(value) -> str:
    return "–" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.3f}"


def write_tables(plan: Plan) -> dict[str, Path]:
    """``ablation.md/.json`` and ``test.md/.json`` in ``plan.out_dir``: every row with its figures
    (or its status) beside the published ones."""
    from algt.fileio import atomic_write
    from algt.metrics import METRIC_LABELS, METRIC_NAMES

    written = {}
    for table, title in (("ablation", f"Ablation ({plan.city} eval split)"),
                         ("test", f"Test-set comparison ({plan.city} test split)")):
        rows = [r for r in plan.rows if r.table == table]
        if not rows:
            continue
        header = "| group | variant | source | " + " | ".join(METRIC_LABELS[k] for k in METRIC_NAMES) + " |"
        lines = [f"# {title}", "", f"algt paper-tables; configs/paper/, steps x {plan.steps_scale:g}. "
                 "\"published\": the method's figures as recorded in algt (n/a: not recorded).", "",
                 header, "|---|---|---|" + "---:|" * len(METRIC_NAMES)]
        records = []
        for row in rows:
            evaluation = plan.evaluation_of(row)
            result = evaluation.result()
            ours = result["metrics"]["all"] if result else None
            if result:
                source = f"algt ({evaluation.training.name}, step {result['step']})"
            elif evaluation.skip_reason:
                source = f"skipped: {evaluation.skip_reason}"
            else:
                source = f"pending ({evaluation.training.name})"
            lines.append(f"| {row.group} | {row.label} | {source} | "
                         + " | ".join(_fmt(ours.get(k) if ours else None) for k in METRIC_NAMES) + " |")
            published = row.published
            lines.append(f"| | | published | " + " | ".join(
                _fmt(published[k]) if published else "n/a" for k in METRIC_NAMES) + " |")
            records.append({"group": row.group, "variant": row.label, "config": row.config, "split": row.split,
                            "training": evaluation.training.name, "checkpoint": evaluation.checkpoint,
                            "status": "done" if result else ("skipped" if evaluation.skip_reason else "pending"),
                            "skip_reason": evaluation.skip_reason, "step": result["step"] if result else None,
                            "algt": ours, "published": dict(published) if published else None})
        md, js = plan.out_dir / f"{table}.md", plan.out_dir / f"{table}.json"
        atomic_write(md, ("\n".join(lines) + "\n").encode())
        atomic_write(js, json.dumps({"table": table, "city": plan.city, "steps_scale": plan.steps_scale,
                                           "rows": records}, indent=1).encode())
        written[table] = md
    return written


def _hours(seconds: float | None) -> str:
    if seconds is None:
        return "?"
    return f"{seconds / 3600:.1f} h" if seconds >= 3600 else f"{seconds / 60:.1f} min"


def format_plan(plan: Plan) -> tuple[list[list[str]], list[str]]:
    """The plan as table rows (one per table row) and summary lines, for printing."""
    table = []
    for row in plan.rows:
        evaluation = plan.evaluation_of(row)
        t = evaluation.training
        first = t.rows[0] is row
        stages = " + ".join(f"{s['name']} {s['steps']}" for s in t.config["stages"])
        if evaluation.done:
            status = "done"
        elif evaluation.skip_reason:
            status = f"skipped: no {row.split} tiles"
        elif t.done:
            status = "trained, to evaluate"
        else:
            status = f"step {t.step}/{t.total_steps}" if t.step else "to do"
        table.append([row.table, row.group, row.label, row.config, t.config["model"]["backbone"],
                      t.name if first else f"= {t.name}", stages if first else "(shared)",
                      (_hours(t.seconds_left()) if t.needed else "not needed") if first else "", row.split, status])
    needed = [t for t in plan.trainings if t.needed]
    known = [t.seconds_left() for t in needed]
    total = None if any(s is None for s in known) else sum(known)
    batch = {int(t.config["data"]["batch_size"]) for t in plan.trainings}
    lines = [f"data: {plan.data_root / plan.city} -> {plan.out_dir / 'data' / plan.city}: "
             + ", ".join(f"{s} {plan.split_status[s]}" for s in ("train", "eval", "test")),
             f"{len([r for r in plan.rows if r.table == 'ablation'])} ablation rows + "
             f"{len([r for r in plan.rows if r.table == 'test'])} test-set row(s) = {len(plan.trainings)} distinct "
             f"trainings, {sum(t.total_steps for t in plan.trainings)} steps in all "
             f"({sum(t.total_steps - min(t.step, t.total_steps) for t in needed)} to go"
             + (f"; {len(plan.trainings) - len(needed)} not needed: all its rows skipped)" if len(needed) < len(plan.trainings)
                else ")"),
             f"GPUs: {plan.gpus} process(es), per-process batch {'/'.join(map(str, sorted(batch)))} "
             f"(global batch x {plan.gpus}); estimated training time left: {_hours(total)}"
             + ("" if total is not None else " (pass --step-rate STEPS_PER_S or --measure-steps N)"),
             *plan.notes]
    return table, lines


# ----------------------------------------------------------------------------- regressor masks

def mask_iou(logits, sdf, threshold: float = 0.5) -> float:
    """IoU of a regressor mask and its SDF target, both thresholded: logits (B, 1, s, s) with
    sigmoid > ``threshold`` against sdf (B, s, s) in [0, 1] > ``threshold`` (1 on the centre line,
    falling off over 20 px); pooled over the batch (NaN when both are empty)."""
    pred = logits.detach().float().sigmoid().squeeze(1) > threshold
    true = sdf.float() > threshold
    union = (pred | true).sum().item()
    return float("nan") if union == 0 else (pred & true).sum().item() / union
