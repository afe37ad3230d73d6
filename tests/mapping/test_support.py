"""Consensus seeding of ``algt map``: the lane support map, its seeds and the driving it gates."""

import math

import cv2
import networkx as nx
import numpy as np
import pytest

from algt.cli import main
from algt.data.extract import crop_to_roi, graph_to_frame
from algt.mapping import MapConfig
from algt.mapping.drive import MapRun, _roi_affine
from algt.mapping.support import LaneSupport

LANE_Y = 200.0  # a straight lane along y = 200 px, driven towards +x, through a 400 x 400 image


def _lane_graph(x0=0.0, x1=400.0, step=10.0, y=LANE_Y):
    g = nx.DiGraph()
    xs = np.arange(x0, x1 + 1e-9, step)
    for i, x in enumerate(xs):
        g.add_node(i, pos=np.array([x, y]))
    g.add_edges_from((i, i + 1) for i in range(len(xs) - 1))
    return g


class HallucinatingDriver:
    """Like a successor model trained only at lane starts: from every pose it predicts the part of
    the true lane its ROI shows (when it looks along the lane) and, always, a confident 60 px
    path veering 30 degrees to the left ahead of the pose, wherever the pose is."""

    def __init__(self):
        self.lane = _lane_graph()

    def predict(self, contexts, poses):
        out = []
        for pose in poses:
            roi = nx.DiGraph()
            if abs(math.remainder(pose[2], 2 * math.pi)) < math.pi / 3:  # looking along the lane
                roi = nx.convert_node_labels_to_integers(crop_to_roi(graph_to_frame(self.lane, _roi_affine(pose))))
            k = roi.number_of_nodes()
            for j, t in enumerate(np.arange(0.0, 61.0, 6.0)):  # from the ego at (128, 255)
                roi.add_node(k + j, pos=np.array([128.0 - 0.5 * t, 255.0 - 0.866 * t]))
                if j:
                    roi.add_edge(k + j - 1, k + j)
            out.append(roi)
        return out


def _on_lane_fraction(graph: nx.DiGraph) -> float:
    xy = np.array([p for _, p in graph.nodes(data="pos")])
    return float(np.mean(np.abs(xy[:, 1] - LANE_Y) <= 4.0))


def _vote(support, pose, graph):
    """``pose`` votes with the part of ``graph`` (image px) its ROI shows, as a prediction would."""
    to_roi = _roi_affine(pose)
    to_image = cv2.invertAffineTransform(to_roi)
    support.add(to_image, graph_to_frame(crop_to_roi(graph_to_frame(graph, to_roi)), to_image))


def test_support_is_high_where_poses_agree_and_seeds_lie_there():
    support = LaneSupport(400, 400, cell=8.0, bins=8, box=3)
    lane = _lane_graph()
    for k in range(12):  # 12 poses see the lane (and predict it); one more predicts a lone path
        _vote(support, (100.0 + 10 * k, LANE_Y, 0.0), lane)
    _vote(support, (250.0, 124.0, 0.0), _lane_graph(250, 400, y=124.0))
    support.finalize()
    # at x = 250 px all 13 poses see both lanes: 12 predict the lane, 1 the lone path
    on = support.values(np.array([[250.0, LANE_Y], [250.0, LANE_Y + 9]]), np.zeros(2))
    against = support.values(np.array([[250.0, LANE_Y]]), np.array([math.pi]))
    off = support.values(np.array([[250.0, 124.0], [250.0, 300.0]]), np.zeros(2))
    assert np.allclose(on, 12 / 13)  # one cell off the lane is forgiven (the window)
    assert against[0] == 0.0  # the other direction got no vote
    assert off[0] == pytest.approx(1 / 13) and off[1] == 0.0
    seeds = support.seeds(min_support=0.3, spacing=16.0, margin=8.0)
    assert seeds and all(abs(y - LANE_Y) <= 4 and h == 0.0 for _, y, h in seeds)  # on the lane's cells
    xs = sorted(x for x, _, _ in seeds)
    assert np.all(np.diff(xs) >= 16.0)  # one seed per 16 px along the lane
    with pytest.raises(RuntimeError, match="finalised"):
        support.add(np.eye(2, 3), lane)
    assert LaneSupport.from_state(support.state()).value(250.0, LANE_Y, 0.0) == pytest.approx(on[0])


def test_consensus_seeding_drops_what_only_one_pose_predicts():
    image = np.zeros((400, 400, 3), np.uint8)  # the driver does not look at the image
    grid = MapRun(image, HallucinatingDriver(), MapConfig(seeding="grid", seed_spacing=64))
    grid.run()
    consensus = MapRun(image, HallucinatingDriver(),
                       MapConfig(seed_spacing=64, seed_min_support=0.15, leaf_min_support=0.15))
    consensus.run()
    g, c = grid.graph.to_networkx(), consensus.graph.to_networkx()
    assert _on_lane_fraction(g) < 0.4  # every grid pose's hallucination is merged
    assert consensus.voted == 6 * 6 * 8 and consensus.seeds  # every grid pose voted
    assert _on_lane_fraction(c) > 0.9 and c.number_of_nodes() < g.number_of_nodes() / 3
    xs = [p[0] for _, p in c.nodes(data="pos") if abs(p[1] - LANE_Y) <= 4.0]
    assert min(xs) < 100 and max(xs) > 380  # the lane is mapped across most of the image
    pruned = MapRun(image, HallucinatingDriver(),
                    MapConfig(seed_spacing=64, seed_min_support=0.15, leaf_min_support=0.15, keep_min_support=0.15))
    pruned.run()
    assert _on_lane_fraction(pruned.graph.to_networkx()) == 1.0  # the seeds' own hallucinations dropped too


def test_leaves_are_driven_on_only_where_the_support_holds():
    image = np.zeros((400, 400, 3), np.uint8)
    runs = {}
    for leaf_min in (0.0, 0.15):  # merge every predicted node; only the leaf gate differs
        run = MapRun(image, HallucinatingDriver(),
                     MapConfig(seed_spacing=64, seed_min_support=0.15, leaf_min_support=leaf_min, keep_min_support=0.0))
        run.run()
        runs[leaf_min] = run
    free, gated = runs[0.0], runs[0.15]
    assert free.seeds == gated.seeds
    assert len(gated.driven) < len(free.driven) - 5  # the hallucinations' leaves are not driven on
    assert _on_lane_fraction(gated.graph.to_networkx()) > _on_lane_fraction(free.graph.to_networkx()) + 0.1


def test_bad_seeding_settings_are_refused(tmp_path, capsys):
    with pytest.raises(ValueError, match="unknown seeding rule 'mask'"):
        MapConfig(seeding="mask")
    with pytest.raises(ValueError, match="leaf_min_support must be >= 0"):
        MapConfig(leaf_min_support=float("nan"))
    with pytest.raises(ValueError, match="cell > 0"):
        LaneSupport(100, 100, cell=0.0)
    image = tmp_path / "a.png"
    cv2.imwrite(str(image), np.zeros((64, 64, 3), np.uint8))
    assert main(["map", str(image), "--oracle", "--gt", str(tmp_path / "none.pickle"), "--out", str(tmp_path / "o"),
                 "--seed-min-support", "-0.1"]) == 2
    assert "--seed-min-support must be >= 0" in capsys.readouterr().err
