"""The plan of ``algt paper-tables``: the rows resolved into distinct trainings and their evaluations,
with what is already done and the time the rest would take."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping

from algt.config import load_config
from algt.paper.rows import ABLATION_ROWS, CITY, TEST_ROWS, Row

__all__ = ["PREPARED", "Training", "Evaluation", "Plan", "paper_configs_dir", "build_plan", "format_plan"]

PREPARED = ".prepared.json"  # written into a split's directory once it is completely prepared


def paper_configs_dir() -> Path:
    """The repository's ``configs/paper/`` (algt is installed from its checkout)."""
    path = Path(__file__).resolve().parents[2] / "configs" / "paper"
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
    cfg = load_config(configs_dir / row.config, [f"data.train_dir={split_dirs['train']}",
                                                 f"data.val_dir={split_dirs['eval']}", *overrides])
    for stage in cfg["stages"]:
        stage["steps"] = max(1, int(round(int(stage["steps"]) * steps_scale)))
    return cfg


def _done_steps(run_dir: Path, cfg: Mapping) -> int:
    """Steps of ``run_dir/checkpoint-last.pt`` (0 if none); another config there is a ValueError."""
    from algt.checkpoint import load_checkpoint  # imports torch: not needed for a plan without runs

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
