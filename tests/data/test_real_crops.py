"""Recovering a successor graph from a viz overlay, and scoring against it."""

import cv2
import networkx as nx
import numpy as np
import pytest

from algt.data.real_crops import OVERLAY_RGB, lane_pixel_scores, list_crops, recover_graph, score_crop
from tests.conftest import shared_dir, skip_or_fail


def _tree() -> nx.DiGraph:
    """A trunk from the start pose, then a right turn and a straight-on branch (ROI pixels)."""
    g = nx.DiGraph()
    trunk = [(128, 255), (126, 220), (122, 185), (118, 150)]
    straight = [(118, 150), (112, 100), (106, 50), (102, 0)]
    turn = [(118, 150), (132, 118), (160, 100), (200, 92), (255, 90)]
    k = 0
    for chain in (trunk, straight[1:], turn[1:]):
        prev = 3 if chain is not trunk else None
        for p in chain:
            g.add_node(k, pos=np.array(p, float))
            if prev is not None:
                g.add_edge(prev, k)
            prev, k = k, k + 1
    return g


def _draw_overlay(rgb: np.ndarray, graph: nx.DiGraph) -> np.ndarray:
    """``rgb`` with ``graph`` drawn like the benchmark's viz files: anti-aliased 2 px lines and an
    arrowhead at every 13 px along each edge."""
    viz = rgb.copy()
    colour = tuple(int(c) for c in OVERLAY_RGB)
    for u, v in graph.edges:
        a, b = graph.nodes[u]["pos"], graph.nodes[v]["pos"]
        cv2.line(viz, tuple(int(round(c)) for c in a), tuple(int(round(c)) for c in b), colour, 2, cv2.LINE_AA)
        d = (b - a) / max(np.linalg.norm(b - a), 1e-9)
        for t in np.arange(6.0, np.linalg.norm(b - a), 13.0):
            tip = a + d * t
            n = np.array([-d[1], d[0]])
            wings = [tip - 4 * d + 3 * n, tip, tip - 4 * d - 3 * n]
            cv2.polylines(viz, [np.round(np.array(wings)).astype(np.int32)], False, colour, 1, cv2.LINE_AA)
    return viz


def _distances(points: np.ndarray, graph: nx.DiGraph) -> np.ndarray:
    """Distance of each point (N, 2) to the nearest edge of ``graph``."""
    segs = np.array([(graph.nodes[u]["pos"], graph.nodes[v]["pos"]) for u, v in graph.edges])
    a, b = segs[:, 0][None], segs[:, 1][None]
    p = points[:, None]
    t = np.clip(((p - a) * (b - a)).sum(-1) / np.maximum(((b - a) ** 2).sum(-1), 1e-9), 0, 1)
    return np.linalg.norm(p - (a + t[..., None] * (b - a)), axis=-1).min(1)


def _dense(graph: nx.DiGraph, step: float = 1.0) -> np.ndarray:
    pts = []
    for u, v in graph.edges:
        a, b = graph.nodes[u]["pos"], graph.nodes[v]["pos"]
        n = max(2, int(np.linalg.norm(b - a) / step) + 1)
        pts.append(a + np.linspace(0, 1, n)[:, None] * (b - a))
    return np.concatenate(pts)


@pytest.fixture()
def drawn():
    rng = np.random.default_rng(0)
    rgb = (rng.normal(90, 25, (256, 256, 3))).clip(0, 255).astype(np.uint8)
    rgb = cv2.GaussianBlur(rgb, (5, 5), 0)
    truth = _tree()
    return rgb, _draw_overlay(rgb, truth), truth


def test_drawn_graph_recovered_within_2px(drawn):
    rgb, viz, truth = drawn
    got = recover_graph(rgb, viz)
    assert nx.is_arborescence(got)  # one tree, directed away from its root
    root = next(n for n in got if got.in_degree(n) == 0)
    assert np.linalg.norm(got.nodes[root]["pos"] - [128, 255]) <= 2.0
    assert sum(1 for n in got if got.out_degree(n) == 2) == 1  # the one split
    assert sum(1 for n in got if got.out_degree(n) == 0) == 2  # two ends, no arrowhead spurs
    # both ways: every recovered point lies within 2 px of the drawn graph and vice versa
    assert _distances(_dense(got), truth).max() <= 2.0
    assert _distances(_dense(truth), got).max() <= 2.0
    # the direction: each edge points away from the start, as the drawn one nearest it
    for u, v in got.edges:
        assert got.nodes[v]["pos"][1] <= got.nodes[u]["pos"][1] + 1.0 or got.nodes[v]["pos"][0] > got.nodes[u]["pos"][0]


def test_scores_of_the_recovered_graph(drawn):
    rgb, viz, truth = drawn
    got = recover_graph(rgb, viz)
    scores = score_crop(truth, got)
    assert scores["apls"] > 0.9 and scores["geo_precision"] > 0.9 and scores["geo_recall"] > 0.9
    assert scores["pix_p@8"] == 1.0 and scores["pix_r@8"] == 1.0
    # a straight lane and its prediction 12 px to the side: outside 8 px, inside 16 px
    lane, shifted = nx.DiGraph(), nx.DiGraph()
    for g, x in ((lane, 128.0), (shifted, 140.0)):
        g.add_node(0, pos=np.array([x, 255.0]))
        g.add_node(1, pos=np.array([x, 0.0]))
        g.add_edge(0, 1)
    pix = lane_pixel_scores(lane, shifted)
    assert pix["pix_p@8"] == 0.0 and pix["pix_r@8"] == 0.0 and pix["pix_p@16"] == 1.0
    assert lane_pixel_scores(truth, nx.DiGraph())["pix_p@8"] == 0.0


def test_the_seven_real_crops_recover_as_trees():
    img = shared_dir() / "urbanlanegraph" / "img"
    if not img.is_dir():
        skip_or_fail(f"{img} is absent (set ALGT_SHARED)")
    from PIL import Image

    crops = list_crops(img)
    assert len(crops) == 7
    for sid, rgb_path, viz_path in crops:
        rgb = np.asarray(Image.open(rgb_path).convert("RGB"))
        got = recover_graph(rgb, np.asarray(Image.open(viz_path).convert("RGB")))
        assert nx.is_arborescence(got), sid
        assert 20 <= got.number_of_nodes() <= 60, sid
        assert 1 <= sum(1 for n in got if got.out_degree(n) >= 2) <= 2, sid
