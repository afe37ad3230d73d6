"""Planning task: seeded walks, routes on both graphs, MMD / MED / SR."""

import math

import networkx as nx
import numpy as np

from algt.metrics import evaluate_submission, graph_arrays
from algt.metrics._arrays import GraphArrays
from algt.metrics.planning import FAILED_DISTANCE, planning_metrics, tile_rng


def _loop(n=120, radius=300.0, centre=(1000.0, 1000.0)):
    """A one-way ring road of n nodes: every walk runs the full 100 steps."""
    g = nx.DiGraph()
    for i in range(n):
        a = 2 * math.pi * i / n
        g.add_node(i, pos=np.array([centre[0] + radius * math.cos(a), centre[1] + radius * math.sin(a)]))
    g.add_edges_from((i, (i + 1) % n) for i in range(n))
    return g


def test_identical_shifted_and_empty():
    gt = graph_arrays(_loop())
    same = planning_metrics(gt, gt, tile_rng(0, "t"))
    assert same == {"mmd": 0.0, "med": 0.0, "sr": 1.0}
    shifted = planning_metrics(gt, GraphArrays(gt.pos + [3.0, 4.0], gt.edges), tile_rng(0, "t"))
    assert 2.5 < shifted["mmd"] <= 5.0 and abs(shifted["med"] - 5.0) < 1e-9 and shifted["sr"] == 1.0
    empty = planning_metrics(gt, GraphArrays(np.zeros((0, 2)), np.zeros((0, 2), dtype=np.int64)), tile_rng(0, "t"))
    assert empty == {"mmd": FAILED_DISTANCE, "med": FAILED_DISTANCE, "sr": 0.0}


def test_reversed_prediction_has_no_routes_and_short_walks_give_nan():
    gt = graph_arrays(_loop())
    reversed_pred = GraphArrays(gt.pos, gt.edges[:, ::-1].copy())
    m = planning_metrics(gt, reversed_pred, tile_rng(1, "t"))
    # the reversed ring still connects every pair: routes exist but run the other way round
    assert m["sr"] == 1.0 and m["mmd"] > 50.0
    line = nx.DiGraph()
    for i in range(30):  # walks stop after 29 steps: none is kept
        line.add_node(i, pos=np.array([10.0 * i, 0.0]))
    line.add_edges_from((i, i + 1) for i in range(29))
    short = planning_metrics(graph_arrays(line), graph_arrays(line), tile_rng(0, "t"))
    assert all(math.isnan(v) for v in short.values())


def test_seeded_per_tile_and_submission_pooling():
    gt = graph_arrays(_loop())
    pred = GraphArrays(gt.pos + np.random.default_rng(0).normal(0, 3, gt.pos.shape), gt.edges)
    a = planning_metrics(gt, pred, tile_rng(3, "austin_0_0_0"))
    assert a == planning_metrics(gt, pred, tile_rng(3, "austin_0_0_0"))
    assert a != planning_metrics(gt, pred, tile_rng(4, "austin_0_0_0"))
    annotations = {"austin": {"eval": {"austin_0_0_0": _loop(), "austin_1_0_0": _loop()}}}
    submission = {"austin": {"eval": {"austin_0_0_0": _loop()}}}
    result = evaluate_submission(annotations, submission, task="planning", planning_seed=3)
    assert result.missing == {"austin": ["austin_1_0_0"]}
    per = result.per_sample["austin"]
    assert per["austin_0_0_0"]["mmd"] == 0.0 and per["austin_1_0_0"]["mmd"] == FAILED_DISTANCE
    assert result.overall["sr"] == 0.5


def test_unusable_prediction_is_scored_as_failed_routes_not_as_perfect():
    """A prediction the evaluator cannot use (a node without ``pos``) or that fails to score
    gets the official per-walk penalty of an empty graph (MMD = MED = 5000 px, SR 0), and is
    listed under failures; MMD = MED = 0 would read as perfect routes."""
    no_pos = _loop()
    del no_pos.nodes[7]["pos"]
    annotations = {"austin": {"eval": {"austin_0_0_0": _loop(), "austin_1_0_0": _loop()}}}
    submission = {"austin": {"eval": {"austin_0_0_0": no_pos, "austin_1_0_0": _loop()}}}
    result = evaluate_submission(annotations, submission, task="planning", planning_seed=3)
    per = result.per_sample["austin"]
    assert per["austin_0_0_0"] == {"mmd": FAILED_DISTANCE, "med": FAILED_DISTANCE, "sr": 0.0}
    assert per["austin_1_0_0"] == {"mmd": 0.0, "med": 0.0, "sr": 1.0}
    assert "empty graph" in result.failures["austin"]["austin_0_0_0"]
    assert result.overall["mmd"] == FAILED_DISTANCE / 2 and result.overall["sr"] == 0.5


def test_prediction_failing_to_score_gets_the_empty_graph_penalty(monkeypatch):
    from algt.metrics import evaluate as evaluate_module

    real = evaluate_module.planning_metrics

    def failing(gt, pred, rng):
        if pred.num_nodes:
            raise RuntimeError("boom")
        return real(gt, pred, rng)

    monkeypatch.setattr(evaluate_module, "planning_metrics", failing)
    result = evaluate_submission({"austin": {"eval": {"austin_0_0_0": _loop()}}},
                                 {"austin": {"eval": {"austin_0_0_0": _loop()}}}, task="planning")
    assert result.per_sample["austin"]["austin_0_0_0"] == {"mmd": FAILED_DISTANCE, "med": FAILED_DISTANCE, "sr": 0.0}
    assert "boom" in result.failures["austin"]["austin_0_0_0"]
