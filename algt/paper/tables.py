"""The two tables of ``algt paper-tables`` (Markdown and JSON), each row beside the published figures."""

from __future__ import annotations

import json
import math
from pathlib import Path

from algt.fileio import atomic_write
from algt.metrics import METRIC_LABELS, METRIC_NAMES
from algt.paper.plan import Plan

__all__ = ["write_tables"]


def _fmt(value) -> str:
    return "–" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.3f}"


def write_tables(plan: Plan) -> dict[str, Path]:
    """``ablation.md/.json`` and ``test.md/.json`` in ``plan.out_dir``: every row with its figures
    (or its status) beside the published ones."""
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
