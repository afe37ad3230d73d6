"""Scoring a whole submission ``R[city][split][sample_id] -> DiGraph`` against the annotations."""

from __future__ import annotations

import math
import multiprocessing
from dataclasses import dataclass, field
from typing import Callable, Mapping

import networkx as nx
import numpy as np

from ._arrays import GraphArrays, graph_arrays
from .core import METRIC_NAMES, degenerate_reason, evaluate_arrays
from .apls import TooManyOrders, apls_values, order_sensitive
from .full import FULL_METRIC_NAMES, MAX_TILE_NODES, evaluate_full_arrays, prepare_full_lgp
from .planning import PLANNING_METRIC_NAMES, planning_metrics, tile_rng
from .pooling import nan_counts, pool_cities, pool_samples

__all__ = ["TASKS", "SubmissionResult", "evaluate_submission"]

#: metric names per task: the successor-LGP task and the whole-tile Full-LGP task
_EMPTY = GraphArrays(np.zeros((0, 2)), np.zeros((0, 2), dtype=np.int64))  # a missing prediction (Planning)
TASKS = {"successor": METRIC_NAMES, "full": FULL_METRIC_NAMES, "planning": PLANNING_METRIC_NAMES}


@dataclass
class SubmissionResult:
    """Per-sample, per-city and overall metrics of one submission (see :meth:`to_json`)."""

    per_sample: dict = field(default_factory=dict)  # city -> sample_id -> metric -> value
    per_city: dict = field(default_factory=dict)  # city -> metric -> value
    overall: dict = field(default_factory=dict)  # metric -> value
    nan_counts: dict = field(default_factory=dict)  # metric -> number of NaN samples
    missing: dict = field(default_factory=dict)  # city -> [sample ids without prediction]
    failures: dict = field(default_factory=dict)  # city -> sample_id -> reason
    extra: dict = field(default_factory=dict)  # city -> [predicted ids the annotations do not have]
    empty_gt: dict = field(default_factory=dict)  # city -> [annotated ids whose graph has no node]
    warnings: list = field(default_factory=list)  # one line each: what was ignored or looks wrong
    # city -> [sample ids] whose official APLS depends on the reference's random edge order
    # (geometrically identical edges, see algt.metrics.apls): it may differ from run to run there
    apls_order_sensitive: dict = field(default_factory=dict)
    # city -> sample_id -> every APLS value the official evaluator can give there (sorted), for
    # the order-sensitive samples small enough to enumerate (see algt.metrics.apls.apls_values)
    apls_possible: dict = field(default_factory=dict)

    @property
    def counts(self) -> dict:
        """Number of samples per kind of trouble (``missing``, ``failures``, ``extra``, ``empty_gt``)."""
        return {name: sum(len(v) for v in getattr(self, name).values())
                for name in ("missing", "failures", "extra", "empty_gt")}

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
            "extra": self.extra, "empty_gt": self.empty_gt, "counts": self.counts, "warnings": self.warnings,
            "apls_order_sensitive": self.apls_order_sensitive, "apls_possible": self.apls_possible,
        })


def _prepare(gt_graph, pred_graph, where: str, task: str):
    """``(gt, pred, None)`` as arrays, or ``(None, metrics, reason)`` for an unusable sample."""
    names = TASKS[task]
    try:
        gt = gt_graph if isinstance(gt_graph, GraphArrays) else graph_arrays(gt_graph, f"annotation {where}")
    except ValueError as exc:
        return None, {m: float("nan") for m in names}, f"invalid ground truth: {exc}"
    if task == "planning" and isinstance(pred_graph, nx.Graph) and not pred_graph.is_directed():
        # as the official evaluator, whose nx.shortest_path on an undirected graph goes both ways
        pred_graph = nx.DiGraph(pred_graph)  # each edge in both directions
    try:
        pred = pred_graph if isinstance(pred_graph, GraphArrays) else \
            graph_arrays(pred_graph, f"prediction {where}")
    except ValueError as exc:
        if task == "planning":  # unusable: routes on it fail, as on a missing prediction
            return gt, _EMPTY, f"invalid prediction, {_UNUSABLE_PLANNING}: {exc}"
        return None, {m: 0.0 for m in names}, f"invalid prediction, scored 0: {exc}"
    return gt, pred, None


#: How the Planning task scores a prediction it cannot use (invalid, or failing to score): as an
#: empty graph, so that every walk fails (the official per-walk penalty), never MMD = MED = 0,
#: which would read as perfect routes.
_UNUSABLE_PLANNING = "scored as an empty graph (MMD = MED = 5000 px, SR 0)"


#: Order-sensitive samples are enumerated (:func:`apls_values`) up to this many nodes per graph
#: and this many initial edge orders per direction; larger ones are only listed.
_APLS_VALUES_MAX_NODES = 1000
_APLS_VALUES_MAX_ORDERS = 32


def _apls_possible(gt: GraphArrays, pred: GraphArrays, search: str):
    """False where the official APLS is deterministic here, else the list of its possible values
    (empty where too large to enumerate)."""
    if not order_sensitive(gt, pred):
        return False
    if max(gt.num_nodes, pred.num_nodes) > _APLS_VALUES_MAX_NODES:
        return []
    try:
        return apls_values(gt, pred, search=search, max_orders=_APLS_VALUES_MAX_ORDERS)
    except TooManyOrders:
        return []


def _score(gt_graph, pred_graph, where: str, task: str = "successor", sample_id: str = "",
           apls_search: str = "reference", planning_seed: int = 0):
    """``(metrics, reason, apls_possible)`` of one sample (:func:`_apls_possible`); ``reason`` says why it is
    listed under failures."""
    gt, pred, reason = _prepare(gt_graph, pred_graph, where, task)
    if gt is None:
        return pred, reason, False
    if task == "planning":
        try:
            gt, prepared = prepare_full_lgp(gt, pred, sample_id)
            return planning_metrics(gt, prepared, tile_rng(planning_seed, sample_id)), reason, False
        except Exception as exc:  # noqa: BLE001 -- one sample never takes the run down
            return (planning_metrics(gt, _EMPTY, tile_rng(planning_seed, sample_id)),
                    f"prediction {where} could not be scored, {_UNUSABLE_PLANNING} "
                    f"({type(exc).__name__}: {exc})", False)
    try:
        if task == "full":
            metrics = evaluate_full_arrays(gt, pred, sample_id, apls_search=apls_search)
            return metrics, degenerate_reason(pred), _apls_possible(*prepare_full_lgp(gt, pred, sample_id),
                                                                    apls_search)
        return (evaluate_arrays(gt, pred, apls_search=apls_search), degenerate_reason(pred),
                _apls_possible(gt, pred, apls_search))
    except Exception as exc:  # noqa: BLE001 -- one sample never takes the run down
        return ({m: 0.0 for m in TASKS[task]},
                f"prediction {where} could not be scored, scored 0 ({type(exc).__name__}: {exc})", False)


# (gt_results, pred_results, split) for forked workers: inherited, never pickled
_FORKED_INPUT = None


def _score_forked(key):
    city, sample_id = key
    gt_results, pred_results, split, task, search, seed = _FORKED_INPUT
    pred_graph = pred_results.get(city, {}).get(split, {}).get(sample_id, _EMPTY)
    return key, _score(gt_results[city][split][sample_id], pred_graph,
                       f"{city}/{split}/{sample_id}", task, sample_id, search, seed)


def _score_arrays(job):
    key, gt, pred, where, task, search, seed = job
    return key, _score(gt, pred, where, task, key[1], search, seed)


def _check_ids(gt_results: Mapping, pred_results: Mapping, split: str, result: SubmissionResult) -> None:
    """Fill ``extra``, ``empty_gt`` and ``warnings``: what the scores alone would hide."""
    non_str = {"annotation": 0, "prediction": 0}
    undirected = {}
    for city, splits in gt_results.items():
        annotated = splits[split]
        predicted = pred_results.get(city, {}).get(split, {})
        extra = [sid for sid in predicted if sid not in annotated]
        if extra:
            result.extra[city] = extra
        empty = [sid for sid, g in annotated.items() if hasattr(g, "number_of_nodes") and g.number_of_nodes() == 0]
        if empty:
            result.empty_gt[city] = empty
        non_str["annotation"] += sum(not isinstance(sid, str) for sid in annotated)
        non_str["prediction"] += sum(not isinstance(sid, str) for sid in predicted)
        ids = [sid for sid, g in predicted.items() if sid in annotated and isinstance(g, nx.Graph)
               and not g.is_directed()]
        if ids:
            undirected[city] = ids
    for city, ids in result.extra.items():
        result.warnings.append(f"{len(ids)} prediction(s) of {city} have no annotation and are ignored "
                               f"(e.g. {ids[0]!r})")
    for city, ids in result.empty_gt.items():
        result.warnings.append(f"{len(ids)} annotation(s) of {city} are empty graphs (e.g. {ids[0]!r}): "
                               "scored as the official evaluator does, but they measure nothing")
    for city, ids in undirected.items():
        result.warnings.append(f"{len(ids)} prediction(s) of {city} are undirected graphs (e.g. {ids[0]!r}), the "
                               "benchmark's format is DiGraph: scored as the official evaluator does (the "
                               "successor and Full-LGP metrics ignore direction, Planning routes along every "
                               "edge both ways)")
    for side, n in non_str.items():
        if n:
            result.warnings.append(f"{n} {side} sample id(s) are not strings (the benchmark's ids are str; "
                                   "an int id never matches a str one)")


def _check_whole_tiles(gt_results: Mapping, pred_results: Mapping, split: str) -> None:
    """The whole-tile tasks refuse, before any scoring, an annotation that cannot be scored (no
    or non-finite ``pos``, undirected: the reference of every metric) and a graph of more than
    :data:`~algt.metrics.full.MAX_TILE_NODES` nodes (the bound on one call's time and memory)."""
    def check_size(graph, where):
        n = graph.number_of_nodes() if isinstance(graph, nx.Graph) else 0
        if n > MAX_TILE_NODES:
            raise ValueError(f"{where}: {n} nodes, more than algt scores on one tile ({MAX_TILE_NODES}; "
                             "docs/reliability.md)")

    for city, splits in gt_results.items():
        for sample_id, graph in splits[split].items():
            where = f"annotation {city}/{split}/{sample_id}"
            check_size(graph, where)
            graph_arrays(graph, where)  # ValueError naming the node: no pos, NaN, beyond 2^31
            if not graph.is_directed():
                raise ValueError(f"{where}: undirected graph: lane graph annotations are directed (DiGraph)")
    for city, splits in pred_results.items():
        for sample_id, graph in splits.get(split, {}).items():
            check_size(graph, f"prediction {city}/{split}/{sample_id}")


def evaluate_submission(gt_results: Mapping, pred_results: Mapping, split: str = "eval",
                        workers: int = 1, progress: Callable[[int], None] | None = None,
                        task: str = "successor", apls_search: str = "reference",
                        planning_seed: int = 0) -> SubmissionResult:
    """Score every annotated sample of ``split`` and pool like the benchmark.

    Args:
        gt_results, pred_results: ``R[city][split][sample_id] -> graph`` (from the safe loader).
        split: the split to score; every GT city must have it.
        workers: processes (1 = in this process). Forked workers inherit the loaded pickles and
            take samples in small chunks; the values are identical to ``workers=1``.
        progress: called with the number of samples just finished.
        task: ``"successor"`` (successor-LGP samples, 256x256 crops) or ``"full"`` (Full-LGP:
            sample ids are tile ids ``city_i_X_Y``, graphs in city pixels, prepared and scored as
            :mod:`algt.metrics.full` describes; metrics without SDA).
        apls_search: ``"reference"`` or ``"all"`` (see :func:`algt.metrics.apls.apls`).
        planning_seed: seed of the Planning task's walks (see :mod:`algt.metrics.planning`);
            Planning scores a missing prediction as an empty graph (every route fails).

    Predictions without annotation (``extra``), empty annotated graphs (``empty_gt``) and sample
    ids that are not strings are reported in ``warnings``.
    A sample without prediction scores 0 everywhere (``missing``). A prediction that is not a
    usable graph (no ``pos``, NaN coordinates, not a graph) scores 0 and an unusable GT sample
    NaN (the successor task; the whole-tile tasks refuse it); both are listed under ``failures``
    with the reason, as are degenerate predictions (empty, no edges) that the official semantics
    score 0. An undirected prediction is scored as the official evaluator does and warned about.

    Raises:
        ValueError: unknown split or task, prediction cities/splits the annotations do not have,
            or (Full-LGP, Planning) a sample id that is not a tile id, an annotation that cannot
            be scored or a graph too large (:func:`_check_whole_tiles`).
    """
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}: expected one of {sorted(TASKS)}")
    names = TASKS[task]
    if task in ("full", "planning"):
        from .full import parse_tile_id

        for city, splits in gt_results.items():
            for sample_id in splits.get(split, {}):
                try:
                    parse_tile_id(sample_id)
                except ValueError as exc:
                    raise ValueError(f"annotations of {city!r}: {exc}; --task {task} scores whole "
                                     "Full-LGP tiles") from None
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
    if task in ("full", "planning"):
        _check_whole_tiles(gt_results, pred_results, split)

    result = SubmissionResult()
    _check_ids(gt_results, pred_results, split, result)
    keys = []
    for city, splits in gt_results.items():
        preds = pred_results.get(city, {}).get(split, {})
        result.per_sample[city] = {}
        for sample_id in splits[split]:
            if sample_id in preds or task == "planning":
                result.per_sample[city][sample_id] = None  # keeps the annotation order
                keys.append((city, sample_id))
                if sample_id not in preds:  # Planning: scored as an empty graph
                    result.missing.setdefault(city, []).append(sample_id)
            else:
                result.missing.setdefault(city, []).append(sample_id)
                result.per_sample[city][sample_id] = {m: 0.0 for m in names}
                if progress:
                    progress(1)

    reasons = {}

    def store(item):
        (city, sample_id), (metrics, reason, sensitive) = item
        result.per_sample[city][sample_id] = metrics
        reasons[city, sample_id] = reason
        if sensitive is not False:  # False, or the possible official APLS values
            result.apls_order_sensitive.setdefault(city, []).append(sample_id)
            if sensitive:
                result.apls_possible.setdefault(city, {})[sample_id] = list(sensitive)
        if progress:
            progress(1)

    def graphs(key):
        city, sample_id = key
        pred_graph = pred_results.get(city, {}).get(split, {}).get(sample_id, _EMPTY)
        return gt_results[city][split][sample_id], pred_graph, f"{city}/{split}/{sample_id}", task

    workers = max(1, min(int(workers), len(keys)))
    if workers == 1:
        for key in keys:
            store((key, _score(*graphs(key), key[1], apls_search, planning_seed)))
    else:
        # small chunks balance the uneven per-sample cost; each chunk is one round trip
        chunk = max(1, len(keys) // (workers * 16))
        if "fork" in multiprocessing.get_all_start_methods():
            # workers inherit the loaded pickles and convert their own samples: only keys and
            # metric dicts cross process boundaries
            global _FORKED_INPUT
            _FORKED_INPUT = (gt_results, pred_results, split, task, apls_search, planning_seed)
            try:
                with multiprocessing.get_context("fork").Pool(workers) as pool:
                    for item in pool.imap_unordered(_score_forked, keys, chunksize=chunk):
                        store(item)
            finally:
                _FORKED_INPUT = None
        else:
            # spawned workers: send compact arrays, not networkx graphs
            tasks = []
            for key in keys:
                gt, pred, reason = _prepare(*graphs(key))
                if gt is None:
                    store((key, (pred, reason, False)))
                elif reason is not None:  # Planning: an unusable prediction, scored here
                    store((key, _score(*graphs(key), key[1], apls_search, planning_seed)))
                else:
                    tasks.append((key, gt, pred, graphs(key)[2], task, apls_search, planning_seed))
            with multiprocessing.get_context("spawn").Pool(workers) as pool:
                for item in pool.imap_unordered(_score_arrays, tasks, chunksize=chunk):
                    store(item)

    for city, ids in result.apls_order_sensitive.items():  # annotation order, whatever the workers did
        order = {sid: k for k, sid in enumerate(gt_results[city][split])}
        ids.sort(key=order.__getitem__)
        if city in result.apls_possible:
            result.apls_possible[city] = {sid: result.apls_possible[city][sid] for sid in ids
                                          if sid in result.apls_possible[city]}
    for city, sample_id in keys:  # in annotation order, whatever order the workers finished in
        if reasons[city, sample_id]:
            result.failures.setdefault(city, {})[sample_id] = reasons[city, sample_id]
    result.per_city = {city: pool_samples(samples, names) for city, samples in result.per_sample.items()}
    result.overall = pool_cities(result.per_city, names)
    result.nan_counts = nan_counts(result.per_sample, names)
    return result
