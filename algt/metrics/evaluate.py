"""Scoring a whole submission ``R[city][split][sample_id] -> DiGraph`` against the annotations."""

from __future__ import annotations

import math
import multiprocessing
import os
from dataclasses import dataclass, field
from typing import Callable, Mapping

from ._arrays import GraphArrays, graph_arrays
from .core import METRIC_NAMES, degenerate_reason, evaluate_arrays
from .pooling import nan_counts, pool_cities, pool_samples

__all__ = ["SubmissionResult", "evaluate_submission"]

_ZERO = {m: 0.0 for m in METRIC_NAMES}
_NAN = {m: float("nan") for m in METRIC_NAMES}


@dataclass
class SubmissionResult:
    """Per-sample, per-city and overall metrics of one submission (see :meth:`to_json`)."""

    per_sample: dict = field(default_factory=dict)  # city -> sample_id -> metric -> value
    per_city: dict = field(default_factory=dict)  # city -> metric -> value
    overall: dict = field(default_factory=dict)  # metric -> value
    nan_counts: dict = field(default_factory=dict)  # metric -> number of NaN samples
    missing: dict = field(default_factory=dict)  # city -> [sample ids without prediction]
    failures: dict = field(default_factory=dict)  # city -> sample_id -> reason

    def to_json(self) -> dict:
        """Plain JSON-ready dict; NaN becomes None (``null``)."""
        def clean(obj):
            if isinstance(obj, float):
                return None if math.isnan(obj) else obj
            if isinstance(obj, dict):
                return {str(k): clean(v) for k, v in obj.items()}
            if isinstance(obj, (list, tuple)):
                return [clean(v) for v in obj]
            return obj

        return clean({
            "per_sample": self.per_sample, "per_city": self.per_city, "overall": self.overall,
            "nan_counts": self.nan_counts, "missing": self.missing, "failures": self.failures,
        })


def _score(task):
    key, gt, pred = task
    return key, evaluate_arrays(gt, pred)


def evaluate_submission(gt_results: Mapping, pred_results: Mapping, split: str = "eval",
                        workers: int = 1, progress: Callable[[int], None] | None = None) -> SubmissionResult:
    """Score every annotated sample of ``split`` and pool like the benchmark.

    Args:
        gt_results, pred_results: ``R[city][split][sample_id] -> graph`` (from the safe loader).
        split: the split to score; every GT city must have it.
        workers: processes (1 = in this process).
        progress: called with the number of samples just finished.

    A sample without prediction scores 0 everywhere (``missing``). A prediction that is not a
    usable graph (no ``pos``, NaN coordinates, not a graph) scores 0 and an unusable GT sample
    NaN; both are listed under ``failures`` with the reason, as are degenerate predictions
    (empty, no edges) that the official semantics score 0.

    Raises:
        ValueError: unknown split, or prediction cities/splits the annotations do not have.
    """
    unknown_cities = sorted(set(pred_results) - set(gt_results))
    if unknown_cities:
        raise ValueError(f"prediction has unknown cities {unknown_cities}; annotations have "
                         f"{sorted(gt_results)}")
    for city, splits in gt_results.items():
        if split not in splits:
            raise ValueError(f"annotations have no split {split!r} for city {city!r} "
                             f"(available: {sorted(splits)})")
    for city, splits in pred_results.items():
        if split not in splits:
            raise ValueError(f"prediction has no split {split!r} for city {city!r} "
                             f"(available: {sorted(splits)})")

    result = SubmissionResult()
    tasks = []
    for city, splits in gt_results.items():
        preds = pred_results.get(city, {}).get(split, {})
        result.per_sample[city] = {}
        for sample_id, gt_graph in splits[split].items():
            key = (city, sample_id)
            if sample_id not in preds:
                result.missing.setdefault(city, []).append(sample_id)
                result.per_sample[city][sample_id] = dict(_ZERO)
                if progress:
                    progress(1)
                continue
            try:
                gt = graph_arrays(gt_graph, f"annotation {city}/{split}/{sample_id}")
            except ValueError as exc:
                result.failures.setdefault(city, {})[sample_id] = f"invalid ground truth: {exc}"
                result.per_sample[city][sample_id] = dict(_NAN)
                if progress:
                    progress(1)
                continue
            try:
                pred = graph_arrays(preds[sample_id], f"prediction {city}/{split}/{sample_id}")
            except ValueError as exc:
                result.failures.setdefault(city, {})[sample_id] = f"invalid prediction, scored 0: {exc}"
                result.per_sample[city][sample_id] = dict(_ZERO)
                if progress:
                    progress(1)
                continue
            reason = degenerate_reason(pred)
            if reason:
                result.failures.setdefault(city, {})[sample_id] = reason
            result.per_sample[city][sample_id] = None  # keeps the annotation order
            tasks.append((key, gt, pred))

    def store(item):
        (city, sample_id), metrics = item
        result.per_sample[city][sample_id] = metrics
        if progress:
            progress(1)

    workers = max(1, int(workers))
    if workers == 1 or len(tasks) < 2:
        for task in tasks:
            store(_score(task))
    else:
        ctx = multiprocessing.get_context("fork" if os.name == "posix" else "spawn")
        chunk = max(1, min(32, len(tasks) // (workers * 4)))
        with ctx.Pool(workers) as pool:
            for item in pool.imap_unordered(_score, tasks, chunksize=chunk):
                store(item)

    result.per_city = {city: pool_samples(samples) for city, samples in result.per_sample.items()}
    result.overall = pool_cities(result.per_city)
    result.nan_counts = nan_counts(result.per_sample)
    return result
