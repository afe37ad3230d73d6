"""Bad input: clear messages naming the sample or file; one bad sample never stops the rest."""

import json
import math
import pickle

import networkx as nx
import numpy as np
import pytest

from algt.cli import main
from algt.graph.io import GraphFileError, load_benchmark_pickle
from algt.metrics import evaluate_graph, evaluate_submission


def _line(n=8, dx=30.0, y=200.0):
    g = nx.DiGraph()
    for i in range(n):
        g.add_node(i, pos=np.array([20.0 + dx * i, y]))
    for i in range(n - 1):
        g.add_edge(i, i + 1)
    return g


def test_identical_line_is_perfect():
    m = evaluate_graph(_line(), _line())
    assert m["geo_precision"] == m["topo_recall"] == m["apls"] == 1.0
    assert math.isnan(m["sda@20"])


def test_graph_without_pos_names_the_graph():
    bad = _line()
    del bad.nodes[2]["pos"]
    with pytest.raises(ValueError, match="predicted graph: node 2 has no 'pos'"):
        evaluate_graph(_line(), bad)


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite_coordinates(value):
    bad = _line()
    bad.nodes[1]["pos"] = np.array([value, 3.0])
    with pytest.raises(ValueError, match="non-finite"):
        evaluate_graph(bad, _line())


def test_non_graph_object():
    with pytest.raises(ValueError, match="expected a networkx graph"):
        evaluate_graph(_line(), [[1, 2]])


def _submission():
    gt = {"austin": {"eval": {"a": _line(), "b": _line(y=100.0), "c": _line(), "d": _line()}}}
    no_pos = _line()
    del no_pos.nodes[0]["pos"]
    nan = _line()
    nan.nodes[3]["pos"] = np.array([np.nan, 1.0])
    empty = nx.DiGraph()
    pred = {"austin": {"eval": {"a": _line(), "b": no_pos, "c": nan, "d": empty}}}
    return gt, pred


def test_bad_samples_are_reported_not_fatal():
    gt, pred = _submission()
    pred["austin"]["eval"]["e"] = "not a graph"
    gt["austin"]["eval"]["e"] = _line()
    gt["austin"]["eval"]["f"] = _line()  # no prediction
    res = evaluate_submission(gt, pred)
    fails = res.failures["austin"]
    assert "prediction austin/eval/b" in fails["b"] and "no 'pos'" in fails["b"]
    assert "prediction austin/eval/c" in fails["c"] and "non-finite" in fails["c"]
    assert "empty prediction" in fails["d"]
    assert "expected a networkx graph" in fails["e"]
    assert res.missing == {"austin": ["f"]}
    assert res.per_sample["austin"]["a"]["apls"] == 1.0
    for sid in "bcdef":
        assert res.per_sample["austin"][sid]["geo_precision"] == 0.0
    assert res.per_city["austin"]["geo_precision"] == pytest.approx(1 / 6)


def test_unknown_city_and_split():
    gt, pred = _submission()
    with pytest.raises(ValueError, match="no split 'test'"):
        evaluate_submission(gt, pred, split="test")
    pred["atlantis"] = {"eval": {}}
    with pytest.raises(ValueError, match="unknown cities \\['atlantis'\\]"):
        evaluate_submission(gt, pred)


def test_truncated_pickle(tmp_path):
    gt, _ = _submission()
    path = tmp_path / "trunc.pickle"
    path.write_bytes(pickle.dumps(gt)[:50])
    with pytest.raises(GraphFileError, match="trunc.pickle"):
        load_benchmark_pickle(path)


class _Evil:
    def __reduce__(self):
        return (print, ("pwned",))


def test_malicious_pickle_is_refused_by_cli(tmp_path, capsys):
    evil = tmp_path / "evil.pickle"
    evil.write_bytes(pickle.dumps({"austin": {"eval": {"a": _Evil()}}}))
    good = tmp_path / "gt.pickle"
    good.write_bytes(pickle.dumps(_submission()[0]))
    assert main(["evaluate", str(evil), str(good), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "evil.pickle" in err and "refused" in err and "pwned" not in err


def test_cli_json(tmp_path, capsys):
    gt, pred = _submission()
    del pred["austin"]["eval"]["b"]
    (tmp_path / "gt.pickle").write_bytes(pickle.dumps(gt))
    (tmp_path / "pred.pickle").write_bytes(pickle.dumps(pred))
    out = tmp_path / "scores.json"
    rc = main(["evaluate", str(tmp_path / "pred.pickle"), str(tmp_path / "gt.pickle"),
               "--json", str(out), "--no-progress"])
    assert rc == 0
    data = json.loads(out.read_text())
    assert set(data) == {"per_sample", "per_city", "overall", "nan_counts", "missing", "failures", "extra",
                         "empty_gt", "counts", "warnings", "apls_order_sensitive", "apls_possible"}
    assert data["counts"] == {"missing": 1, "failures": 2, "extra": 0, "empty_gt": 0} and data["warnings"] == []
    assert data["per_sample"]["austin"]["a"]["apls"] == 1.0
    assert data["per_sample"]["austin"]["a"]["sda@20"] is None  # NaN -> null
    assert data["missing"] == {"austin": ["b"]}
    assert set(data["failures"]["austin"]) == {"c", "d"}
    assert data["nan_counts"]["sda@20"] == 2  # a and d: GT without splits
    assert data["overall"]["geo_precision"] == pytest.approx(0.25)
    shown = capsys.readouterr().out
    assert "TOPO Precision" in shown and "GEO Precision" in shown and "Graph IoU" in shown


def test_graph_arrays_accepts_any_xy_form():
    from algt.metrics import graph_arrays

    g = nx.DiGraph()
    g.add_node("a", pos=[1.5, 2.0])
    g.add_node("b", pos=(3.0, 4.0))
    g.add_node("c", pos=np.array([5.0, 6.0, 7.0]))
    g.add_edge("a", "c")
    arrays = graph_arrays(g)
    assert arrays.pos.tolist() == [[1.5, 2.0], [3.0, 4.0], [5.0, 6.0]]
    assert arrays.edges.tolist() == [[0, 2]]
    g.nodes["b"]["pos"] = np.array([[3.0], [4.0]])  # mixed shapes: the per-node path
    assert graph_arrays(g).pos.tolist() == [[1.5, 2.0], [3.0, 4.0], [5.0, 6.0]]


def test_silent_cases_get_a_warning_and_a_count(tmp_path, capsys):
    gt = {"austin": {"eval": {"a": _line(), "b": _line(), "e": nx.DiGraph()}},
          "miami": {"eval": {7: _line(), "m": _line()}}}
    pred = {"austin": {"eval": {"a": _line(), "b": _line(), "e": _line(), "zz": _line(), "zy": _line()}},
            "miami": {"eval": {"7": _line(), "m": _line()}}}
    res = evaluate_submission(gt, pred)
    assert res.extra == {"austin": ["zz", "zy"], "miami": ["7"]}
    assert res.empty_gt == {"austin": ["e"]}
    assert res.counts == {"missing": 1, "failures": 0, "extra": 3, "empty_gt": 1}
    assert any("2 prediction(s) of austin have no annotation" in w for w in res.warnings)
    assert any("1 annotation(s) of austin are empty graphs" in w for w in res.warnings)
    assert any("1 annotation sample id(s) are not strings" in w for w in res.warnings)
    (tmp_path / "gt.pickle").write_bytes(pickle.dumps(gt))
    (tmp_path / "pred.pickle").write_bytes(pickle.dumps(pred))
    out = tmp_path / "scores.json"
    assert main(["evaluate", str(tmp_path / "pred.pickle"), str(tmp_path / "gt.pickle"), "--json", str(out),
                 "--no-progress"]) == 0
    data = json.loads(out.read_text())
    assert data["counts"]["extra"] == 3 and data["extra"]["miami"] == ["7"] and len(data["warnings"]) == 4
    assert "warning: 2 prediction(s) of austin have no annotation" in capsys.readouterr().err


def test_every_prediction_missing_is_an_error(tmp_path, capsys):
    gt = {"austin": {"eval": {"a": _line(), "b": _line()}}}
    pred = {"austin": {"eval": {0: _line(), 1: _line()}}}  # integer ids: never match
    (tmp_path / "gt.pickle").write_bytes(pickle.dumps(gt))
    (tmp_path / "pred.pickle").write_bytes(pickle.dumps(pred))
    out = tmp_path / "scores.json"
    assert main(["evaluate", str(tmp_path / "pred.pickle"), str(tmp_path / "gt.pickle"), "--json", str(out),
                 "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "pred.pickle: none of the 2 annotated samples of split 'eval' has a prediction" in err
    assert "have no annotation" in err and not out.exists()
