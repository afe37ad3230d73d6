"""``algt predict`` against a checkpoint whose prediction is known (``helpers_predict``): the written
graphs must be exactly the aggregated known paths, and ``--p-min`` / ``--d-max`` must act as
documented (proposals below p_min dropped; points within d_max px of an earlier path join it)."""

import json

import cv2
import numpy as np
import pytest

from algt.cli import main
from algt.graph.io import load_benchmark_pickle
from helpers_engine import make_sample, write_samples
from helpers_predict import known_prediction_checkpoint

YS = np.arange(250.0, 39.0, -30.0)  # 8 rows, the ego's row first
A = np.stack([np.full(8, 128.0), YS], axis=1)  # straight up from the ego, score 0.9
B = np.concatenate([A[:4] + [6.0, 0.0], A[3] + [6.0, 0.0] + 30.0 * np.arange(1, 5)[:, None] * [1.0, -1.0]])  # 0.7
C = np.stack([np.full(8, 40.0), YS], axis=1)  # far left, score 0.3
D = np.stack([np.full(8, 220.0), YS], axis=1)  # far right, score 0.1
PATHS, SCORES = [A, B, C, D], [0.9, 0.7, 0.3, 0.1]


def _key(xy):
    return tuple(np.round(np.asarray(xy, dtype=np.float64), 2))


def _chain(points):
    return {(_key(a), _key(b)) for a, b in zip(points[:-1], points[1:])}


def _layout(g):
    """A graph as (node positions, edges between positions), rounded to 0.01 px."""
    return {_key(p) for _, p in g.nodes(data="pos")}, {(_key(g.nodes[u]["pos"]), _key(g.nodes[v]["pos"]))
                                                        for u, v in g.edges}


# A and B share their first four points (B 6 px to the side, within d_max = 8); B's branch hangs off A[3]
FORK = ({_key(p) for p in A} | {_key(p) for p in B[4:]}, _chain(A) | _chain(np.concatenate([A[3:4], B[4:]])))


@pytest.fixture(scope="module")
def known(tmp_path_factory):
    d = tmp_path_factory.mktemp("known")
    known_prediction_checkpoint(d / "ckpt.pt", PATHS, SCORES)  # config: p_min 0.5, d_max 8 (the defaults)
    ids = write_samples(d / "samples", 2, city="miami")
    return d, ids


def _predict(known, tmp_path, *flags):
    d, ids = known
    out = tmp_path / "sub.pickle"
    assert main(["predict", str(d / "ckpt.pt"), str(d / "samples"), "--out", str(out), *flags]) == 0
    graphs = load_benchmark_pickle(out)["miami"]["eval"]
    assert sorted(graphs) == ids
    return [graphs[sid] for sid in ids]


def test_predict_writes_the_known_graph_for_every_sample(known, tmp_path):
    for g in _predict(known, tmp_path):
        assert _layout(g) == FORK
        np.testing.assert_allclose(sorted(map(tuple, (p for _, p in g.nodes(data="pos")))),
                                   sorted(map(tuple, np.concatenate([A, B[4:]]))), atol=1e-3)


def test_predict_one_image_writes_the_same_graph(known, tmp_path):
    crop = tmp_path / "crop.png"
    cv2.imwrite(str(crop), cv2.cvtColor(make_sample("x_0", 2).rgb_context, cv2.COLOR_RGB2BGR))
    out = tmp_path / "graph.json"
    assert main(["predict", str(known[0] / "ckpt.pt"), "--image", str(crop), "--out", str(out)]) == 0
    graph = json.loads(out.read_text())  # {"nodes": [[x, y], ...], "edges": [[i, j], ...]}, pixels of the image
    nodes = [_key(np.asarray(xy) - 128) for xy in graph["nodes"]]  # the 512 crop's ROI starts at (128, 128)
    assert (set(nodes), {(nodes[i], nodes[j]) for i, j in graph["edges"]}) == FORK


@pytest.mark.parametrize("p_min, kept", [("0.8", [A]), ("0.2", [A, B, C]), ("0.6", [A, B])])
def test_p_min_drops_the_proposals_below_it(known, tmp_path, p_min, kept):
    nodes = {_key(p) for path in kept for p in path} - {_key(p) for p in B[:4]}  # B's trunk joins A's
    for g in _predict(known, tmp_path, "--p-min", p_min):
        assert _layout(g)[0] == nodes


def test_d_max_is_the_merge_radius(known, tmp_path):
    """B's trunk runs 6 px beside A's: merged at d_max 8 (the config's) and 6, separate at 5."""
    for d_max in ("8", "6"):
        assert all(_layout(g) == FORK for g in _predict(known, tmp_path, "--d-max", d_max))
    for g in _predict(known, tmp_path, "--d-max", "5.9"):
        assert _layout(g) == ({_key(p) for p in np.concatenate([A, B])}, _chain(A) | _chain(B))
