"""What tells an on-lane start pose from an off-lane one, for ``algt map``'s seeding (issue 14).

For every pose of a grid (``--spacing`` px, 8 headings) over a synthetic Full-LGP tile, the
model's successor prediction is computed, and the pose is labelled with the tile's GT graph:
*on lane* when a GT lane point within 8 px runs within 30 degrees of the pose's heading. The
bench prints the ROC AUC (0.5: no better than chance) of what the outputs offer to tell them
apart: the best existence score, the number of paths >= p_min, the summed scores, the gap
between the two best scores, the angle of the best path's first segment to the pose heading,
its start's distance from the ego, the best score at a second pose 48 px along the best path,
and how far that second pose's best path runs from the first one's continuation. It then
prints, for every predicted point, the AUC of the lane support (:mod:`algt.mapping.support`,
from the same grid poses' predictions) for the point lying on a GT lane in its direction, and,
for a model with lane masks, of the lane probability (the poses' stitched context-lane masks).

    OMP_NUM_THREADS=1 python bench/map_seeding.py IMAGE ANNOTATIONS TILE_ID --checkpoint CKPT [--spacing 48]
"""

from __future__ import annotations

import argparse
import math
import time

import cv2
import networkx as nx
import numpy as np
import torch
from scipy.spatial import cKDTree
from benchlib import roc_auc

from algt.data.extract import array_reader, ego_affine, warp_window
from algt.graph import wrap_angle
from algt.inference import load_predictor
from algt.mapping.drive import ModelDriver, _roi_affine, seed_poses
from algt.mapping.gt import gt_in_image_pixels, lane_points, load_tile_gt
from algt.mapping.io import load_aerial_image
from algt.mapping.support import LaneSupport

EGO = np.array([128.0, 255.0])  # ROI px


class LaneIndex:
    """GT lane points every px with their directions: distance to the nearest same-direction lane."""

    def __init__(self, gt: nx.DiGraph):
        self.xy, self.heading = lane_points(gt)
        self.tree = cKDTree(self.xy)

    def distance(self, xy: np.ndarray, heading: np.ndarray, max_angle=math.radians(30), cap=60.0) -> np.ndarray:
        dist, idx = self.tree.query(xy, k=32, distance_upper_bound=cap)
        out = np.full(len(xy), cap)
        for i in range(len(xy)):
            ok = np.isfinite(dist[i])
            good = np.abs(wrap_angle(self.heading[idx[i][ok]] - heading[i])) < max_angle
            if good.any():
                out[i] = dist[i][ok][good].min()
        return out


def predict(driver: ModelDriver, reader, poses, batch=16):
    """``algt map``'s predictions at ``poses``: (N, P) path scores, (N, P, K, 2) path points (ROI
    px) and the N successor graphs (ROI px)."""
    graphs = []
    for k in range(0, len(poses), batch):
        chunk = poses[k:k + batch]
        graphs += driver.predict(np.stack([warp_window(reader, ego_affine(*p)) for p in chunk]), chunk)
    return np.stack([g.graph["scores"] for g in graphs]), np.stack([g.graph["points"] for g in graphs]), graphs


def to_image(pose, pts):
    inv = cv2.invertAffineTransform(_roi_affine(tuple(pose)))
    return pts @ inv[:, :2].T + inv[:, 2]


def densify(pts, step=1.0):
    cum = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    s = np.arange(0, cum[-1] + 1e-9, step)
    return np.stack([np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])], 1), cum


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("image")
    ap.add_argument("annotations")
    ap.add_argument("tile")
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--spacing", type=int, default=48)
    ap.add_argument("--second", type=float, default=48.0, help="px along the best path of the second pose")
    args = ap.parse_args()
    torch.set_num_threads(1)
    image = load_aerial_image(args.image).rgb
    h, w = image.shape[:2]
    lanes = LaneIndex(gt_in_image_pixels(load_tile_gt(args.annotations, args.tile), args.tile))
    model, post, _ = load_predictor(args.checkpoint, torch.device("cpu"))
    driver = ModelDriver(model, post, torch.device("cpu"))
    reader = array_reader(image)
    poses = np.array(seed_poses(w, h, args.spacing, 8, 8))
    t0 = time.perf_counter()
    scores, points, graphs = predict(driver, reader, [tuple(p) for p in poses])
    on_lane = lanes.distance(poses[:, :2], poses[:, 2]) <= 8.0
    best = scores.argmax(1)
    bp = points[np.arange(len(points)), best]
    first = bp[:, 3] - bp[:, 0]
    sorted_scores = np.sort(scores, 1)
    features = {
        "best existence score": scores.max(1),
        "paths >= p_min": (scores >= post.p_min).sum(1).astype(float),
        "summed scores": scores.sum(1),
        "best - second best score": sorted_scores[:, -1] - sorted_scores[:, -2],
        "-|first segment angle|": -np.abs(np.arctan2(first[:, 0], -first[:, 1])),
        "-best path start to ego": -np.linalg.norm(bp[:, 0] - EGO, axis=1),
    }
    second, ahead = [], []
    for pose, path in zip(poses, bp):
        dense, cum = densify(to_image(pose, path), 2.0)
        i = min(int(args.second / 2), len(dense) // 2)
        d = dense[min(i + 4, len(dense) - 1)] - dense[i]
        second.append((float(dense[i, 0]), float(dense[i, 1]), math.atan2(d[1], d[0])))
        ahead.append(dense[i:i + 50])
    s2, p2, _ = predict(driver, reader, second)
    gap = []
    for pose, sc, pts, part in zip(second, s2, p2, ahead):
        if len(part) < 3:
            gap.append(99.0)
            continue
        gap.append(float(cKDTree(densify(to_image(pose, pts[sc.argmax()]))[0]).query(part)[0].mean()))
    features["second pose best score"] = s2.max(1)
    features["-second pose path gap (px)"] = -np.array(gap)
    print(f"{len(poses)} grid poses ({args.spacing} px, 8 headings), {on_lane.sum()} on a lane; "
          f"{time.perf_counter() - t0:.0f} s of prediction")
    print(f"{'feature':32s} {'ROC AUC':>8s} {'median on':>10s} {'median off':>10s}")
    for name, f in features.items():
        print(f"{name:32s} {roc_auc(on_lane, f):8.3f} {np.median(f[on_lane]):10.3f} {np.median(f[~on_lane]):10.3f}")
    support = LaneSupport(w, h)
    for pose, g in zip(poses, graphs):
        m = cv2.invertAffineTransform(_roi_affine(tuple(pose)))
        for n in g.nodes:
            g.nodes[n]["pos"] = np.asarray(g.nodes[n]["pos"][:2], float) @ m[:, :2].T + m[:, 2]
        support.add(m, g)
        if "lane_prob" in g.graph:
            support.add_lanes(m, g.graph["lane_prob"], g.graph["lane_extent"])
    support.finalize()
    xy, heading = [], []
    for g in graphs:
        for u, v in g.edges:
            p, q = g.nodes[u]["pos"], g.nodes[v]["pos"]
            xy.append((p + q) / 2)
            heading.append(math.atan2(q[1] - p[1], q[0] - p[0]))
    xy, heading = np.array(xy), np.array(heading)
    right = lanes.distance(xy, heading) <= 8.0
    values = support.values(xy, heading)
    print(f"predicted edge midpoints: {len(xy)}, {right.mean():.3f} on a GT lane in their direction; "
          f"ROC AUC of the lane support {roc_auc(right, values):.3f}")
    for q in (0.5, 0.8, 0.9):
        t = np.quantile(values, q)
        keep = values >= t
        print(f"  support >= {t:.3f} (top {1 - q:.0%}): precision {right[keep].mean():.3f}, "
              f"keeps {right[keep].sum() / max(right.sum(), 1):.3f} of the right ones")
    if support.has_lanes:  # the stitched context-lane masks of the same grid poses (algt map --lane-min-prob)
        lanes_at = support.lane_values(xy)
        on_any = lanes.distance(xy, heading, max_angle=math.pi + 0.1) <= 8.0  # on a GT lane, either direction
        print(f"lane probability: ROC AUC {roc_auc(right, lanes_at):.3f} (on a lane in their direction), "
              f"{roc_auc(on_any, lanes_at):.3f} (on a lane either way; {on_any.mean():.3f} are); "
              f"support x lane probability {roc_auc(right, values * lanes_at):.3f}")
        for t in (0.3, 0.5):
            keep = lanes_at >= t
            print(f"  lane probability >= {t}: keeps {keep.mean():.3f} of the points, precision {right[keep].mean():.3f}, "
                  f"keeps {right[keep].sum() / max(right.sum(), 1):.3f} of the right ones")


if __name__ == "__main__":
    main()
