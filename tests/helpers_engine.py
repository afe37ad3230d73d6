"""Small generated samples for the training tests (no synthetic generator needed)."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

from algt.data.extract import draw_graph_mask, sdf_from_graph
from algt.data.sample import Sample, write_sample

TINY_MODEL = [
    "model.backbone=efficientnet_lite0", "model.pretrained=false", "model.input_size=64", "model.hidden_dim=32",
    "model.enc_layers=1", "model.dec_layers=1", "model.nheads=2", "model.dim_feedforward=64",
    "model.num_queries=4", "model.dropout=0.0", "model.points=8",
    "train.threads=1",  # tests run torch on one thread (conftest): fit() must not raise it to the core count
]


def line_graph(y: float = 200.0) -> nx.DiGraph:
    """A straight 8-node chain across the ROI at row ``y`` (ROI px, 30 px spacing)."""
    g = nx.DiGraph()
    for i in range(8):
        g.add_node(i, pos=np.array([20.0 + 30 * i, y]))
    for i in range(7):
        g.add_edge(i, i + 1)
    return g


def fork_graph(variant: int) -> nx.DiGraph:
    """A successor tree in ROI px: straight from the ego, then (variant-dependent) a split."""
    g = nx.DiGraph()
    trunk = [(128.0, 255.0 - 16 * i) for i in range(8)]  # up to y = 143
    for i, p in enumerate(trunk):
        g.add_node(i, pos=np.array(p))
        if i:
            g.add_edge(i - 1, i)
    bend = (-1) ** variant * (4 + 3 * variant)
    left = [(128.0 + bend * k, 143.0 - 16 * k) for k in range(1, 8)]
    right = [(128.0, 143.0 - 16 * k) for k in range(1, 8)]
    n = len(trunk)
    for branch in (left, right) if variant % 3 else (right,):
        prev = len(trunk) - 1
        for p in branch:
            g.add_node(n, pos=np.array(p))
            g.add_edge(prev, n)
            prev, n = n, n + 1
    return g


def make_sample(sample_id: str, variant: int) -> Sample:
    """Road-like picture of the graph (grey lanes on green), with matching SDF targets."""
    g = fork_graph(variant)
    context = nx.relabel_nodes(g, lambda n: n)  # same topology, context px
    for n in context.nodes:
        context.nodes[n]["pos"] = context.nodes[n]["pos"] + 128.0
    lanes = draw_graph_mask(context, thickness=18)
    rgb = np.zeros((512, 512, 3), dtype=np.uint8)
    rgb[...] = (40, 90 + 10 * variant, 40)
    rgb[lanes > 0] = (120, 120, 125)
    rgb[draw_graph_mask(context, thickness=2) > 0] = (230, 230, 230)
    sdf = sdf_from_graph(context)
    return Sample(sample_id=sample_id, rgb_context=rgb, sdf_context=sdf, sdf_ego_context=sdf,
                  drivable=(lanes > 0).astype(np.uint8) * 128, graph=g)


def write_samples(root, n: int, city: str = "austin") -> list[str]:
    ids = []
    for i in range(n):
        sid = f"{city}_{i:03d}_000"
        write_sample(root, make_sample(sid, i))
        ids.append(sid)
    return ids


def sample_dir_fixture(n: int):
    """A module-scoped fixture: a directory of ``n`` samples from :func:`write_samples`."""

    @pytest.fixture(scope="module")
    def fixture(tmp_path_factory):
        root = tmp_path_factory.mktemp("samples")
        write_samples(root, n)
        return root

    return fixture
