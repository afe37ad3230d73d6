import math

import networkx as nx
import numpy as np
import pytest

from algt.data.extract import EGO_CONTEXT_XY, SampleRejected, SplitQuota, array_reader, ego_affine, extract_sample
from algt.data.sample import list_samples, read_sample, sample_exists, write_sample


def _world():
    """A lane along +x at y=500 with a branch turning down (+y) at x=360; a 9 px bright road."""
    g = nx.DiGraph()
    for i in range(80):
        g.add_node(i, pos=np.array([100.0 + 13 * i, 500.0]))
    g.add_edges_from((i, i + 1) for i in range(79))
    for k in range(40):
        g.add_node(100 + k, pos=np.array([360.0 + 9 * k, 500.0 + 9 * (k + 1)]))
    g.add_edge(20, 100)
    g.add_edges_from((100 + k, 101 + k) for k in range(39))
    image = np.zeros((1500, 2000, 3), np.uint8)
    image[496:505, :] = 200
    return g, image


def test_ego_affine_puts_the_ego_at_the_bottom_centre_facing_up():
    for heading in np.linspace(-math.pi, math.pi, 9):
        m = ego_affine(300.0, 400.0, heading)
        ego = m[:, :2] @ [300.0, 400.0] + m[:, 2]
        ahead = m[:, :2] @ [300.0 + 10 * math.cos(heading), 400.0 + 10 * math.sin(heading)] + m[:, 2]
        np.testing.assert_allclose(ego, EGO_CONTEXT_XY, atol=1e-9)
        np.testing.assert_allclose(ahead - ego, [0.0, -10.0], atol=1e-9)


def test_extracted_sample_geometry_and_files(tmp_path):
    g, image = _world()
    sample = extract_sample("s1", g, 5, (165.0, 500.0, 0.0), array_reader(image), array_reader(image[..., 0]))
    pos = np.array([p for _, p in sample.graph.nodes(data="pos")])
    np.testing.assert_allclose(sample.graph.nodes[0]["pos"], [128.0, 255.0], atol=1e-9)
    assert np.all((pos >= 0) & (pos < 256))
    assert [n for n in sample.graph if sample.graph.out_degree(n) >= 2] == [15]
    # the lane runs up the context's centre column, and the targets are high on it
    assert sample.rgb_context[383, 256].tolist() == [200, 200, 200]
    assert sample.rgb_context[383, 236].tolist() == [0, 0, 0]
    assert sample.sdf_ego_context[300, 256] == 255 and sample.sdf_context[383, 216] == 0
    write_sample(tmp_path, sample)
    assert sample_exists(tmp_path, "s1") and list_samples(tmp_path) == ["s1"]
    back = read_sample(tmp_path, "s1")
    np.testing.assert_array_equal(back.rgb_context, sample.rgb_context)
    np.testing.assert_array_equal(back.rgb, sample.rgb_context[128:384, 128:384])
    assert list(back.graph.edges) == list(sample.graph.edges)


def test_rejection_and_bad_files(tmp_path):
    g, image = _world()
    with pytest.raises(SampleRejected, match="successor nodes in the ROI"):
        extract_sample("s2", g, 78, (1114.0, 500.0, 0.0), array_reader(image), array_reader(image[..., 0]))
    g2, _ = _world()
    sample = extract_sample("s3", g2, 5, (165.0, 500.0, 0.0), array_reader(image), array_reader(image[..., 0]))
    write_sample(tmp_path, sample)
    (tmp_path / "s3-drivable.png").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="s3-drivable.png: not a readable PNG"):
        read_sample(tmp_path, "s3")
    (tmp_path / "s3-rgb-context.png").unlink()
    with pytest.raises(FileNotFoundError, match="s3-rgb-context.png: missing"):
        read_sample(tmp_path, "s3")


def test_split_quota_keeps_the_share():
    split = nx.DiGraph([(0, 1), (0, 2)])
    chain = nx.DiGraph([(0, 1), (1, 2)])
    quota = SplitQuota(0.12)
    accepted = [quota.accept(chain if i % 3 else split) for i in range(300)]
    assert quota.without_split / quota.total <= 0.12 + 1e-9
    assert quota.without_split > 0 and sum(accepted) == quota.total
