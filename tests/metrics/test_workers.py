"""``evaluate_submission`` with a process pool gives exactly the single-process result."""

import networkx as nx
import numpy as np

from algt.metrics import evaluate_submission


def _graph(rng, n=12):
    g = nx.DiGraph()
    xy = np.cumsum(rng.uniform(5, 25, (n, 2)), axis=0) % 250
    for i, p in enumerate(xy):
        g.add_node(i, pos=p)
    for i in range(1, n):
        g.add_edge(int(rng.integers(0, i)), i)
    return g


def test_workers_match_single_process():
    rng = np.random.default_rng(0)
    gt = {c: {"eval": {f"s{k}": _graph(rng) for k in range(9)}} for c in ("austin", "miami")}
    pred = {c: {"eval": {s: _graph(rng) for s in gt[c]["eval"]}} for c in gt}
    pred["austin"]["eval"]["s1"] = "not a graph"
    pred["miami"]["eval"]["s2"] = nx.DiGraph()
    del pred["miami"]["eval"]["s3"]
    single = evaluate_submission(gt, pred, workers=1).to_json()
    done = []
    pooled = evaluate_submission(gt, pred, workers=2, progress=done.append).to_json()
    assert sum(done) == 18
    assert pooled["failures"] == single["failures"] and list(pooled["failures"]["austin"]) == ["s1"]
    assert pooled["missing"] == single["missing"] == {"miami": ["s3"]}
    for city in gt:
        assert list(pooled["per_sample"][city]) == list(gt[city]["eval"])
        for sid, metrics in single["per_sample"][city].items():
            for name, value in metrics.items():
                other = pooled["per_sample"][city][sid][name]
                assert (value is None and other is None) or value == other, (city, sid, name)
    assert pooled["overall"] == single["overall"]
