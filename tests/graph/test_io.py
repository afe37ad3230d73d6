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
    # networkx lists edges by source node, each node's successors in insertion order: the JSON's
    # order, stably grouped by source (the order the reference's tie-breaking sees)
    assert list(g.edges) == sorted(map(tuple, gt["edges"]), key=lambda e: e[0])
    assert g.nodes[0]["pos"].dtype == np.float64
    assert graph_to_json(g)["nodes"] == [[float(x), float(y)] for x, y in gt["nodes"]]


def test_json_form_keeps_each_nodes_successor_order():
    g = graph_from_json({"nodes": [[0, 0], [1, 0], [2, 0], [3, 0]], "edges": [[0, 3], [2, 1], [0, 1], [0, 2]]})
    assert list(g.successors(0)) == [3, 1, 2] and list(g.edges) == [(0, 3), (0, 1), (0, 2), (2, 1)]
    assert graph_to_json(g)["edges"] == [[0, 3], [0, 1], [0, 2], [2, 1]]


@pytest.mark.parametrize("protocol", range(0, pickle.HIGHEST_PROTOCOL + 1))
def test_every_pickle_protocol_of_legitimate_data_loads(tmp_path, protocol):
    g = _sample_graph()
    g.add_node("x", pos=(3.5, 4.0), label=b"\x00\xff raw bytes")
    g.add_edge(1, "x", weight=np.float64(2.5), count=np.int64(3))
    path = tmp_path / f"p{protocol}.pickle"
    path.write_bytes(pickle.dumps({"austin": {"eval": {"a_0_0": g}}}, protocol=protocol))
    back = load_benchmark_pickle(path)["austin"]["eval"]["a_0_0"]
    assert isinstance(back, nx.DiGraph) and list(back.edges) == list(g.edges)
    assert np.array_equal(back.nodes[0]["pos"], g.nodes[0]["pos"]) and back.nodes[0]["pos"].dtype == np.float64
    assert back.nodes["x"]["label"] == b"\x00\xff raw bytes"
    assert back.edges[1, "x"] == {"weight": 2.5, "count": 3}


_OLD_PROTOCOL_EXPLOITS = {
    # the reconstructor with a base class whose __new__/__init__ would run on attacker data
    "reconstructor-base": (b"ccopy_reg\n_reconstructor\n(c__builtin__\ndict\nc__builtin__\nlist\n"
                           b"(lp0\nI1\natR.", r"copy_reg\._reconstructor\(builtins\.dict, list\)' \(only allow-listed"),
    # the reconstructor of a class outside the allow-list never gets that far
    "reconstructor-class": (b"ccopy_reg\n_reconstructor\n(cos\n_wrap_close\nc__builtin__\nobject\nNtR.",
                            r"os\._wrap_close'"),
    # _codecs.encode as a codec gadget (not latin1 text to bytes)
    "codecs-rot13": (b"c_codecs\nencode\n(Vabc\nVrot13\ntR.", r"_codecs\.encode\(str, 'rot13'\)' \(only latin1"),
    "codecs-bytes": (b"c_codecs\nencode\n(C\x03abcVlatin1\ntR.", r"_codecs\.encode\(bytes, 'latin1'\)'"),
    "os-system": (b"cposix\nsystem\n(Vtouch /tmp/algt-pwned\ntR.", r"posix\.system'"),
}


@pytest.mark.parametrize("name", sorted(_OLD_PROTOCOL_EXPLOITS))
def test_old_protocol_gadgets_stay_refused(tmp_path, name):
    data, message = _OLD_PROTOCOL_EXPLOITS[name]
    path = tmp_path / "evil.pickle"
    path.write_bytes(data)
    with pytest.raises(GraphFileError, match=rf"evil\.pickle: refused to unpickle '{message}"):
        load_benchmark_pickle(path)
    assert not os.path.exists("/tmp/algt-pwned")
