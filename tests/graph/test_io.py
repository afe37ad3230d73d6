import json
import os
import pickle

import networkx as nx
import numpy as np
import pytest

from algt.graph.io import (
    GraphFileError,
    graph_from_json,
    graph_to_json,
    load_benchmark_pickle,
    load_graph_pickle,
    save_benchmark_pickle,
    save_graph_pickle,
)


class _Exploit:
    def __reduce__(self):
        return (os.system, ("touch /tmp/algt-pwned",))


def _sample_graph():
    g = nx.DiGraph()
    g.add_node(0, pos=np.array([128.0, 255.0]))
    g.add_node(1, pos=np.array([128.0, 240.0]))
    g.add_edge(0, 1)
    return g


def test_malicious_pickle_is_refused_without_running(tmp_path):
    marker = "/tmp/algt-pwned"
    if os.path.exists(marker):
        os.unlink(marker)
    path = tmp_path / "evil.pickle"
    path.write_bytes(pickle.dumps({"austin": {"eval": {"x": _Exploit()}}}))
    with pytest.raises(GraphFileError, match=r"evil\.pickle.*refused.*(posix|os)\.system"):
        load_benchmark_pickle(path)
    assert not os.path.exists(marker)


def test_truncated_and_wrong_shaped_files(tmp_path):
    good = tmp_path / "good.pickle"
    save_benchmark_pickle({"austin": {"eval": {"a": _sample_graph()}}}, good)
    cut = tmp_path / "cut.pickle"
    cut.write_bytes(good.read_bytes()[:-40])
    with pytest.raises(GraphFileError, match="cut.pickle.*not a readable pickle"):
        load_benchmark_pickle(cut)
    flat = tmp_path / "flat.pickle"
    flat.write_bytes(pickle.dumps([1, 2]))
    with pytest.raises(GraphFileError, match="flat.pickle: expected a dict"):
        load_benchmark_pickle(flat)
    with pytest.raises(GraphFileError, match="missing.pickle: cannot read"):
        load_benchmark_pickle(tmp_path / "missing.pickle")
    with pytest.raises(GraphFileError, match="expected a networkx graph"):
        load_graph_pickle(flat)


def test_real_files_load(shared):
    for name in ("annotations_successor_lgp_eval.pickle", "example_submission_succ_lgp_eval.pickle"):
        r = load_benchmark_pickle(shared / "urbanlanegraph" / name)
        assert sum(len(s["eval"]) for s in r.values()) == 561


def test_submission_and_gpickle_round_trip(tmp_path):
    sub = {"paloalto": {"eval": {"a": _sample_graph()}}}
    save_benchmark_pickle(sub, tmp_path / "s.pickle")
    back = load_benchmark_pickle(tmp_path / "s.pickle")
    assert list(back["paloalto"]["eval"]["a"].edges) == [(0, 1)]
    np.testing.assert_array_equal(back["paloalto"]["eval"]["a"].nodes[1]["pos"], [128.0, 240.0])
    save_graph_pickle(_sample_graph(), tmp_path / "g.gpickle")
    assert list(load_graph_pickle(tmp_path / "g.gpickle").edges) == [(0, 1)]
    assert not list(tmp_path.glob(".*tmp"))


def test_json_form_keeps_list_order(shared):
    cases = json.loads((shared / "golden" / "public.json").read_text())
    gt = cases[0]["gt"]
    g = graph_from_json(gt)
    assert list(g.nodes) == list(range(len(gt["nodes"])))
    assert sorted(g.edges) == sorted(map(tuple, gt["edges"]))
    assert g.nodes[0]["pos"].dtype == np.float64
    assert graph_to_json(g)["nodes"] == [[float(x), float(y)] for x, y in gt["nodes"]]
