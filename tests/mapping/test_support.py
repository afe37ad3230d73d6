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


class LaneMaskDriver(HallucinatingDriver):
    """The hallucinating driver plus a perfect context-lane mask (32 x 32 cells over its ROI):
    probability 1 where a cell's centre lies within 8 px of the lane, else 0."""

    def predict(self, contexts, poses):
        graphs = super().predict(contexts, poses)
        centres = (np.arange(32) + 0.5) * 8.0  # ROI px
        u, v = np.meshgrid(centres, centres)
        for pose, graph in zip(poses, graphs):
            to_image = cv2.invertAffineTransform(_roi_affine(pose))
            y = u * to_image[1, 0] + v * to_image[1, 1] + to_image[1, 2]
            graph.graph["lane_prob"] = (np.abs(y - LANE_Y) <= 8.0).astype(np.float32)
            graph.graph["lane_extent"] = 256.0
        return graphs


def _hot_column_mask(size: int = 32) -> np.ndarray:
    """A lane mask whose two middle columns (the lane straight ahead of the ego) are 1."""
    mask = np.zeros((size, size), np.float32)
    mask[:, size // 2 - 1:size // 2 + 1] = 1.0
    return mask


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
    assert consensus.voted == 6 * 6 * 8 and consensus.seeds  # every grid pose voted (no border poses by default)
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
    with pytest.raises(ValueError, match=r"leaf_min_support must be in \[0, 1\]"):
        MapConfig(leaf_min_support=float("nan"))
    for name in ("max_poses", "batch_size", "seed_spacing", "seed_headings"):
        with pytest.raises(ValueError, match=f"{name} must be an integer >= 1, got 0"):
            MapConfig(**{name: 0})
    with pytest.raises(ValueError, match="cell > 0"):
        LaneSupport(100, 100, cell=0.0)
    image = tmp_path / "a.png"
    cv2.imwrite(str(image), np.zeros((64, 64, 3), np.uint8))
    assert main(["map", str(image), "--oracle", "--gt", str(tmp_path / "none.pickle"), "--out", str(tmp_path / "o"),
                 "--seed-min-support", "-0.1"]) == 2
    assert "seed_min_support must be in [0, 1]" in capsys.readouterr().err


@pytest.mark.parametrize("heading", [-math.pi / 2, 0.0, 2.5])
def test_a_lane_mask_lands_where_the_pose_sees_it(heading):
    """The lane straight ahead of a pose, in its mask over the ROI (extent 256) or the whole
    context (512), is on the image line through the pose along its heading; beside it 0."""
    pose = (300.0, 300.0, heading)
    ahead, side = np.array([math.cos(heading), math.sin(heading)]), np.array([-math.sin(heading), math.cos(heading)])
    to_image = cv2.invertAffineTransform(_roi_affine(pose))
    for extent, behind in ((256.0, False), (512.0, True)):
        support = LaneSupport(600, 600, cell=4.0)
        support.add(to_image, nx.DiGraph())
        support.add_lanes(to_image, _hot_column_mask(64 if extent == 512 else 32), extent)
        support.finalize()
        assert support.has_lanes
        on_points = np.array(pose[:2]) + np.outer([40, 120, 200], ahead)
        on = support.lane_values(on_points)
        beside = support.lane_values(np.array(pose[:2]) + np.outer([120, 120], ahead) + np.outer([-40, 40], side))
        back = support.lane_values(np.array(pose[:2]) - 60 * ahead[None])
        assert np.all(on > 0.9) and np.all(beside == 0.0)
        assert (back[0] > 0.9) == behind  # the context reaches 128 px behind the ego, the ROI does not
        restored = LaneSupport.from_state(support.state())
        assert np.array_equal(restored.lane_values(on_points), on)


def test_lane_masks_are_averaged_and_checked():
    support = LaneSupport(400, 400, cell=8.0)
    pose = (200.0, 300.0, -math.pi / 2)
    to_image = cv2.invertAffineTransform(_roi_affine(pose))
    support.add_lanes(to_image, _hot_column_mask(), 256.0)
    support.add_lanes(to_image, np.zeros((32, 32), np.float32), 256.0)
    with pytest.raises(ValueError, match="square"):
        support.add_lanes(to_image, np.zeros((32, 16)), 256.0)
    support.finalize()
    assert support.lane_values(np.array([[200.0, 150.0]]))[0] == pytest.approx(0.5)  # the mean of 1 and 0
    assert support.lane_values(np.tile([[200.0, 150.0]], (40000, 1))) == pytest.approx(0.5)  # more than a short's range
    bare = LaneSupport(400, 400)
    bare.finalize()
    assert not bare.has_lanes
    with pytest.raises(RuntimeError, match="no lane masks"):
        bare.lane_values(np.zeros((1, 2)))


def test_the_lane_mask_cuts_what_the_votes_keep():
    """With the support cut off (keep_min_support 0), the seeds' own hallucinations are merged;
    a lane mask drops them (and the seeds off the lanes), and threshold 0 turns it off."""
    image = np.zeros((400, 400, 3), np.uint8)
    runs = {}
    for driver, lane_min in ((HallucinatingDriver(), 0.5), (LaneMaskDriver(), 0.0), (LaneMaskDriver(), 0.5)):
        run = MapRun(image, driver, MapConfig(seed_spacing=64, seed_min_support=0.15, leaf_min_support=0.15,
                                              keep_min_support=0.0, lane_min_prob=lane_min))
        run.run()
        runs[(type(driver).__name__, lane_min)] = run
    no_masks, off, gated = runs[("HallucinatingDriver", 0.5)], runs[("LaneMaskDriver", 0.0)], runs[("LaneMaskDriver", 0.5)]
    assert not no_masks.support.has_lanes and off.support.has_lanes
    assert no_masks.graph.to_networkx().number_of_nodes() == off.graph.to_networkx().number_of_nodes()
    def far_from_lane(graph):  # nodes beyond the mask's 8 px and a cell of interpolation
        return sum(abs(p[1] - LANE_Y) > 16.0 for _, p in graph.nodes(data="pos"))

    g = gated.graph.to_networkx()
    assert far_from_lane(off.graph.to_networkx()) > 20 and far_from_lane(g) == 0
    assert _on_lane_fraction(g) > _on_lane_fraction(off.graph.to_networkx()) + 0.2
    xs = [p[0] for _, p in g.nodes(data="pos") if abs(p[1] - LANE_Y) <= 4.0]
    assert min(xs) < 100 and max(xs) > 380  # the lane itself is still mapped
    assert all(abs(y - LANE_Y) <= 12 for _, y, _ in gated.seeds) and len(gated.seeds) <= len(off.seeds)
