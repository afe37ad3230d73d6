"""Reports of a run: metric tables (markdown), learning curves and qualitative grids (PNG)."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from algt.fileio import save_figure
from algt.graph import ROI_OFFSET, ROI_SIZE
from algt.metrics.core import METRIC_LABELS, METRIC_NAMES

__all__ = ["metrics_table", "plot_learning_curve", "qualitative_grid", "write_demo_report"]


def _fmt(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    return f"{value:.3f}"


def metrics_table(columns: Mapping[str, Mapping[str, float]], first: str = "metric") -> str:
    """Markdown table: one row per metric, one column per entry of ``columns`` (name -> metrics)."""
    names = list(columns)
    lines = [f"| {first} | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for key in METRIC_NAMES:  # the successor-LGP metrics (METRIC_LABELS also names other tasks')
        lines.append(f"| {METRIC_LABELS[key]} | " + " | ".join(_fmt(columns[n].get(key)) for n in names) + " |")
    return "\n".join(lines) + "\n"


def plot_learning_curve(metrics_jsonl: str | os.PathLike, out_png: str | os.PathLike) -> None:
    """Training losses per step (log scale; with the existence prior) and, where logged, validation metrics."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    train: dict[str, list[tuple[int, float]]] = {}
    val: dict[str, list[tuple[int, float]]] = {}
    for line in Path(metrics_jsonl).read_text().splitlines():
        rec = json.loads(line)
        target = {"train": train, "val": val}.get(rec.get("kind"))
        if target is None:
            continue
        for k, v in rec.items():
            if k in ("kind", "step", "stage", "lr") or not isinstance(v, (int, float)) or not math.isfinite(v):
                continue
            if rec["kind"] == "val" and k not in METRIC_NAMES:
                continue
            target.setdefault(k, []).append((rec["step"], float(v)))
    fig, axes = plt.subplots(1, 2 if val else 1, figsize=(11 if val else 6, 4), dpi=100, squeeze=False)
    ax = axes[0, 0]
    for k, pts in sorted(train.items()):
        # the last decoder layer's terms (aux layers' "_i" terms left out), and the existence BCE of
        # the best constant prediction: a loss_exist on that line means the head learnt nothing
        if not (k.startswith("loss") and not k[-1].isdigit()) and k != "exist_prior":
            continue
        steps, values = zip(*pts)
        ax.plot(steps, values, "--" if k == "exist_prior" else "-",
                label="exist_prior (constant BCE)" if k == "exist_prior" else k, lw=1.5 if k == "loss" else 1.0)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_title("training losses")
    ax.legend(fontsize=8)
    if val:
        ax = axes[0, 1]
        for k, pts in val.items():
            steps, values = zip(*pts)
            ax.plot(steps, values, "o-", label=METRIC_LABELS[k])
        ax.set_xlabel("step")
        ax.set_ylim(0, 1)
        ax.set_title("validation (official metrics)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, out_png)
    plt.close(fig)


def qualitative_grid(items: Sequence[Mapping], out_png: str | os.PathLike, title: str = "") -> None:
    """Grid in the style of the method's figure: one column per sample; rows = ground truth,
    aggregated prediction, raw proposals (opacity = score). Each item has ``rgb_context``
    (512, 512, 3), ``gt`` and ``graph`` (DiGraphs in ROI px), ``proposals`` [(L, 2) ROI px],
    ``scores`` and optionally ``label`` and ``gt_image`` (an ROI-sized picture of the ground
    truth, drawn instead of ``gt`` when the GT exists only as an overlay). Panels show the context
    with the ROI outlined and the region outside it darkened."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from algt.viz import darken_context, draw_graph

    o = ROI_OFFSET
    cols = len(items)
    fig, axes = plt.subplots(3, cols, figsize=(2.6 * cols, 8.0), dpi=100, squeeze=False)
    for c, item in enumerate(items):
        image = darken_context(np.asarray(item["rgb_context"]))
        for r, name in enumerate(("ground truth", "prediction", "proposals")):
            ax = axes[r, c]
            ax.imshow(image)
            ax.set_xlim(o - 64, o + ROI_SIZE + 64)
            ax.set_ylim(o + ROI_SIZE + 64, o - 64)
            ax.add_patch(matplotlib.patches.Rectangle((o, o), ROI_SIZE, ROI_SIZE, fill=False, ec="white", lw=0.6))
            ax.set_xticks([])
            ax.set_yticks([])
            if c == 0:
                ax.set_ylabel(name, fontsize=10)
        if item.get("gt_image") is not None:
            axes[0, c].imshow(np.asarray(item["gt_image"]), extent=(o, o + ROI_SIZE, o + ROI_SIZE, o))
        else:
            draw_graph(axes[0, c], item["gt"], "lime")
        draw_graph(axes[1, c], item["graph"], "deepskyblue")
        for pts, score in zip(item["proposals"], item["scores"]):
            pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2) + o
            axes[2, c].plot(pts[:, 0], pts[:, 1], "-", color="orange", lw=1.8, alpha=float(np.clip(score, 0, 1)))
        if item.get("label"):
            axes[0, c].set_title(item["label"], fontsize=7)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    save_figure(fig, out_png)
    plt.close(fig)


def write_demo_report(out_dir: Path, run: Mapping, oracle, eval_dir: Path) -> None:
    """The demo's report.md, learning curve, qualitative grid and failure cases.

    ``run``: :func:`algt.pipeline.train_and_evaluate`'s result; ``oracle``: the polyline-20
    oracle's SubmissionResult on the same eval split; ``eval_dir``: its sample directory."""
    from algt.data.sample import read_sample
    from algt.fileio import atomic_write, make_directory
    from algt.viz import render_prediction

    result, predictions = run["result"], run["predictions"]
    plot_learning_curve(out_dir / "train" / "metrics.jsonl", out_dir / "learning_curve.png")

    per_sample = {sid: (city, m) for city, samples in result.per_sample.items() for sid, m in samples.items()}
    ids = sorted(per_sample)
    shown = ids[:: max(1, len(ids) // 6)][:6]
    items = []
    for sid in shown:
        sample = read_sample(eval_dir, sid, with_masks=False)
        pred = predictions[sid]
        items.append({"rgb_context": sample.rgb_context, "gt": sample.graph, "graph": pred["graph"],
                      "proposals": pred["points"], "scores": pred["scores"],
                      "label": f"{sid}\nAPLS {per_sample[sid][1]['apls']:.2f}"})
    qualitative_grid(items, out_dir / "qualitative.png", title="synthetic eval split")

    worst = sorted(ids, key=lambda s: np.nan_to_num(per_sample[s][1]["apls"], nan=0.0))[:4]
    make_directory(out_dir / "failures")
    for sid in worst:
        sample = read_sample(eval_dir, sid, with_masks=False)
        pred = predictions[sid]
        m = per_sample[sid][1]
        render_prediction(out_dir / "failures" / f"{sid}.png", sample.rgb_context, pred["points"], pred["scores"],
                          pred["graph"], sample.graph,
                          title=f"{sid}: APLS {m['apls']:.2f}, GEO P/R {m['geo_precision']:.2f}/{m['geo_recall']:.2f}")

    lines = ["# algt demo report", "",
             f"Synthetic eval split: {len(ids)} samples in {len(result.per_city)} style 'cities'; "
             "official UrbanLaneGraph metrics, mean over samples per city, then over cities.", "",
             metrics_table({"ALGT (demo)": result.overall, "oracle polyline-20 (upper bound)": oracle.overall}), "",
             "Per city (model):", "",
             metrics_table({c: v for c, v in result.per_city.items()}, first="metric"), "",
             "![learning curve](learning_curve.png)", "", "![qualitative](qualitative.png)", "",
             "Lowest APLS: " + ", ".join(f"[{s}](failures/{s}.png)" for s in worst), ""]
    atomic_write(out_dir / "report.md", "\n".join(lines))
