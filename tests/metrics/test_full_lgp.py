"""Full-LGP task: the official preparation and parity with ``../shared/golden/full_public.json``.

The official APLS is not a deterministic function of its input on graphs with geometrically
identical edges (see :mod:`algt.metrics.apls`): its edge order comes from Python set iteration
over node names with random digits (``uuid4``, from ``os.urandom``: no seed controls it). For
those cases the golden value must be one of the values :func:`apls_values` enumerates (every
value the reference can produce); for all other cases that set is the golden value alone, and
algt's default APLS equals it.
"""

import json
import math
import os
from pathlib import Path

import networkx as nx
import numpy as np
import pytest

from algt.cli import main
from algt.graph.io import graph_from_json, save_benchmark_pickle
from algt.metrics import evaluate_submission
from algt.metrics._arrays import GraphArrays, graph_arrays
from algt.metrics.apls import apls, apls_values, order_sensitive
from algt.metrics.full import FULL_METRIC_NAMES, evaluate_full_arrays, parse_tile_id, prepare_full_lgp

ORDER_SEEDS = range(6)


def _golden_path() -> Path:
    root = Path(os.environ.get("ALGT_SHARED", Path(__file__).resolve().parents[3] / "shared"))
    return root / "golden" / "full_public.json"


def _cases():
    path = _golden_path()
    if not path.is_file():
        if os.environ.get("CI") == "true":
            return [pytest.param(None, id="golden-missing")]
        return [pytest.param(None, marks=pytest.mark.skip(reason=f"no golden Full-LGP cases at {path}"))]
    return [pytest.param(c, id=c["id"]) for c in json.loads(path.read_text())]


def _require(case):
    if case is None:  # only reached under CI=true: missing golden data is a failure there
        pytest.fail(f"golden Full-LGP cases missing at {_golden_path()} (CI=true)")


@pytest.fixture(scope="module")
def golden_submission():
    """The golden cases as benchmark dicts ``{city: {"eval": {tile_id: DiGraph}}}`` (city pixels)."""
    path = _golden_path()
    if not path.is_file():
        if os.environ.get("CI") == "true":
            pytest.fail(f"golden Full-LGP cases missing at {path} (CI=true)")
        pytest.skip(f"no golden Full-LGP cases at {path}")
    cases = json.loads(path.read_text())
    gt, pred = {}, {}
    for c in cases:
        gt.setdefault(c["city"], {"eval": {}})["eval"][c["sample_id"]] = graph_from_json(c["gt"])
        pred.setdefault(c["city"], {"eval": {}})["eval"][c["sample_id"]] = graph_from_json(c["pred"])
    return cases, gt, pred


#: Number of APLS values the reference can give on the order-sensitive golden cases (the same
#: counts were seen on reruns of the official code path under 20 ``PYTHONHASHSEED``s).
POSSIBLE_APLS_VALUES = {"full-01": 2, "full-04": 4, "full-06": 2, "full-11": 3, "full-12": 4}


@pytest.mark.parametrize("case", _cases())
def test_golden_full_case(case):
    """Every Full-LGP metric exact; APLS exact where the reference is deterministic, else one
    of the values the reference can produce (all enumerated)."""
    _require(case)
    gt_city, pred_city = graph_arrays(graph_from_json(case["gt"])), graph_arrays(graph_from_json(case["pred"]))
    metrics = evaluate_full_arrays(gt_city, pred_city, case["sample_id"])
    assert set(metrics) == set(FULL_METRIC_NAMES)  # no SDA in the Full-LGP task
    gt, pred = prepare_full_lgp(gt_city, pred_city, case["sample_id"])
    values = apls_values(gt, pred)
    expected_count = POSSIBLE_APLS_VALUES.get(case["id"][:7], 1)
    assert len(values) == expected_count, values
    for name in FULL_METRIC_NAMES:
        ref = case["metrics"][name]
        if ref is None:
            assert math.isnan(metrics[name]), name
        elif name != "apls" or expected_count == 1:
            assert abs(metrics[name] - ref) <= 1e-9, (name, metrics[name], ref)
    ref = case["metrics"]["apls"]
    assert any(abs(v - ref) <= 1e-9 for v in values), (ref, values)
    # the default order and random orders give values of the enumerated set
    for seed in (None, *ORDER_SEEDS):
        value = apls(gt, pred, order_seed=seed)
        assert min(abs(v - value) for v in values) <= 1e-12, (seed, value, values)


def test_golden_full_submission(golden_submission):
    """The submission path (``evaluate_submission(task="full")``) on the quick golden cases gives
    the per-case values."""
    cases, gt, pred = golden_submission
    quick = {"full-00-identical", "full-06-bidirectional", "full-07-missing_region", "full-10-empty"}
    gt = {c: {"eval": {t: g for t, g in s["eval"].items()
                       if any(k["sample_id"] == t and k["id"] in quick for k in cases)}} for c, s in gt.items()}
    result = evaluate_submission(gt, pred, task="full")
    assert not result.missing
    for c in cases:
        if c["id"] not in quick:
            continue
        got = result.per_sample[c["city"]][c["sample_id"]]
        assert set(got) == set(FULL_METRIC_NAMES)
        for name in ("geo_precision", "geo_recall", "iou"):
            assert abs(got[name] - c["metrics"][name]) <= 1e-9, (c["id"], name)
    assert result.overall["geo_precision"] == pytest.approx(0.75, abs=1e-12)  # (1 + 1 + 1 + 0) / 4, one city


def test_order_sensitive_golden_cases(golden_submission):
    """The cases whose official APLS changes between reruns (measured with the reference under
    PYTHONHASHSEED 1, 2, 3, 5, 10..25: cases 01, 04, 06, 11, 12 took 2-4 values each)."""
    cases, _, _ = golden_submission
    sensitive = []
    for c in cases:
        g, p = prepare_full_lgp(graph_arrays(graph_from_json(c["gt"])),
                                graph_arrays(graph_from_json(c["pred"])), c["sample_id"])
        if order_sensitive(g, p):
            sensitive.append(c["id"][:7])
    assert sensitive == ["full-01", "full-04", "full-06", "full-10", "full-11", "full-12"]
    # full-10 has an empty prediction: APLS 0 whatever the order


def _line(n, x0=0.0, y=100.0, dx=13.0):
    g = nx.DiGraph()
    for i in range(n):
        g.add_node(i, pos=np.array([x0 + dx * i, y]))
    g.add_edges_from((i, i + 1) for i in range(n - 1))
    return g


def test_preparation_offset_and_filter():
    gt = graph_arrays(_line(5, x0=1000.0, y=2000.0))
    pred_graph = _line(5, x0=1000.0, y=2030.0)  # 30 px away: kept
    pred_graph.add_node(5, pos=np.array([1100.0, 2100.0]))  # 100 px away: removed
    pred_graph.add_node(6, pos=np.array([1000.0, 2049.999]))  # just under 50 px: kept
    pred_graph.add_edge(4, 5)
    pred_graph.add_edge(5, 6)
    g, p = prepare_full_lgp(gt, graph_arrays(pred_graph), "austin_3_1000_2000")
    assert np.allclose(g.pos[0], [0.0, 0.0])
    assert p.num_nodes == 6 and p.edges.tolist() == [[0, 1], [1, 2], [2, 3], [3, 4]]
    assert np.allclose(p.pos[5], [0.0, 49.999])


@pytest.mark.parametrize("bad", ["austin_3_1000", "austin_x_1_2", "3_1000_2000", "austin_3_1000_2000.png"])
def test_bad_tile_id(bad):
    with pytest.raises(ValueError, match="city_i_X_Y"):
        parse_tile_id(bad)


def test_cli_rejects_bad_tile_id_and_missing_pos(tmp_path, capsys):
    gt = {"austin": {"eval": {"austin_0_0_0": _line(6)}}}
    save_benchmark_pickle(gt, tmp_path / "gt.pickle")
    assert main(["evaluate", str(tmp_path / "gt.pickle"), str(tmp_path / "gt.pickle"), "--task", "full",
                 "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "Full-LGP" in out and "SDA" not in out and "1.000000" in out
    bad = {"austin": {"eval": {"austin_tile": _line(6)}}}
    save_benchmark_pickle(bad, tmp_path / "bad.pickle")
    assert main(["evaluate", str(tmp_path / "bad.pickle"), str(tmp_path / "bad.pickle"), "--task", "full",
                 "--no-progress"]) == 2
    assert "austin_tile" in capsys.readouterr().err
    no_pos = _line(6)
    del no_pos.nodes[3]["pos"]
    save_benchmark_pickle({"austin": {"eval": {"austin_0_0_0": no_pos}}}, tmp_path / "nopos.pickle")
    assert main(["evaluate", str(tmp_path / "nopos.pickle"), str(tmp_path / "gt.pickle"), "--task", "full",
                 "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "node 3 has no 'pos'" in err


def test_large_target_restricted_search_fails_like_the_reference():
    """On a target of more than 1000 nodes the reference searches only the edges touching the 20
    nodes nearest to the inserted point: a GT node whose 20 nearest predicted nodes are isolated
    makes it fail (APLS 0), although the graphs overlap elsewhere."""
    gt = _line(30)
    pred = _line(30)
    for k in range(1000):  # a cloud of isolated nodes around the GT node 15 px beside the line
        pred.add_node(30 + k, pos=np.array([200.0 + 0.01 * (k % 40), 300.0 + 0.01 * (k // 40)]))
    gt.add_node(30, pos=np.array([200.0, 300.0]))
    gt.add_node(31, pos=np.array([213.0, 300.0]))
    gt.add_edge(30, 31)
    g, p = graph_arrays(gt), graph_arrays(pred)
    assert apls(g, p) == 0.0
    small = graph_arrays(pred.subgraph(range(30 + 900)).copy())  # 930 nodes: the full search
    assert apls(g, small) > 0.5


def test_large_graph_apls_is_bounded_and_order_free():
    """A 1200-node graph (the restricted search) against a jittered copy: a value in (0, 1], the
    same for every order."""
    rng = np.random.default_rng(0)
    g = nx.DiGraph()
    k = 0
    for row in range(12):
        y = 50.0 + 60.0 * row
        for i in range(100):
            g.add_node(k + i, pos=np.array([13.0 * i + 5.0 * row, y]))
        g.add_edges_from((k + i, k + i + 1) for i in range(99))
        if row:
            g.add_edge(k - 50, k + 50)  # link rows
        k += 100
    pred = g.copy()
    for n in pred:
        pred.nodes[n]["pos"] = pred.nodes[n]["pos"] + rng.normal(0, 1.0, 2)
    a, b = graph_arrays(g), graph_arrays(pred)
    assert not order_sensitive(a, b)
    values = {apls(a, b, order_seed=s) for s in (None, 0)}
    assert len(values) == 1 and 0.8 < values.pop() <= 1.0
    assert apls(a, GraphArrays(a.pos, a.edges)) == 1.0


def test_submission_lists_order_sensitive_samples(golden_submission):
    cases, gt, pred = golden_submission
    keep = {"full-00-identical", "full-06-bidirectional"}
    gt = {c: {"eval": {t: g for t, g in s["eval"].items()
                       if any(k["sample_id"] == t and k["id"] in keep for k in cases)}} for c, s in gt.items()}
    result = evaluate_submission(gt, pred, task="full")
    sid = next(c["sample_id"] for c in cases if c["id"] == "full-06-bidirectional")
    assert result.apls_order_sensitive == {"paloalto": [sid]}
    assert result.to_json()["apls_order_sensitive"] == {"paloalto": [sid]}
    # the official evaluator's possible values there, the golden one among them
    possible = result.to_json()["apls_possible"]["paloalto"][sid]
    golden = next(c["metrics"]["apls"] for c in cases if c["id"] == "full-06-bidirectional")
    assert len(possible) == 2 and min(abs(v - golden) for v in possible) <= 1e-9
    assert result.per_sample["paloalto"][sid]["apls"] in possible
