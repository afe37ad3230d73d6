"""Where an `algt map` run loses, stage by stage: seeds, each pose's prediction, merging, the output.

Reads a finished run (``DIR/map-state.pkl``: seeds, driven poses, the evidence of every merged
prediction, the fused graph) and the tile's GT, and prints one row per stage:

- **seeds / driven poses**: the share that starts off every GT lane (no GT lane point within 10 px
  whose direction is within 45 degrees of the pose's);
- **per pose** (with ``--checkpoint``): ``--poses`` of the driven poses predicted again and scored
  with the successor-LGP metrics against the GT successor graph of the same pose (what the oracle
  driver answers there): the model's own GEO/TOPO/APLS where it drives;
- **merge** and **field**: the run's lane graph by each aggregation (the fused graph; lanes traced
  along the evidence, :mod:`algt.mapping.trace`), with the Full-LGP metrics (APLS searched over
  all edges) and :func:`algt.mapping.quality.map_quality` (off-lane, wrong-way, duplicated,
  cross-links, jitter, junctions);
- **border**: for the field graph, the GT lane found (within 8 px, same direction) by distance to
  the image border, for the lane entering the image, leaving it and running along it;
- **field START/STOP** (with ``--trace START/STOP``, repeatable): the field re-traced with other
  start / stop thresholds (votes), the same evidence: where the tracer sits on the precision / recall frontier;
- **TOPO walk** (with ``--topo-walk``): where the field graph's TOPO precision goes, by an approximate
  replay of the benchmark's walk (points every 2 px, undirected, 400 px from every 10th GEO match,
  matched within 8 px): of the mapped points the walk reaches, the share on a GT lane the GT walk
  reaches too (ok), on a GT lane it does not reach (topology: a link the GT lacks) and on no GT
  lane (geometry: off-lane or a duplicate); and the mapped junctions (degree >= 3) against the GT's,
  with the share of the topology losses that enter the walk within 20 px of a junction that lies
  more than 30 px from every GT junction.

    .venv/bin/python bench/map_attribution.py runs/map DATA/annotations_full_lgp.pickle austin_0_39178_3232 \\
        [--checkpoint CKPT] [--poses 64] [--trace 2.5/0.5 ...] [--topo-walk]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from algt.data.extract import array_reader, ego_affine, warp_window  # noqa: E402
from algt.graph import wrap_angle  # noqa: E402
from algt.graph.io import safe_load_pickle  # noqa: E402
from algt.mapping import MapConfig, ModelDriver, OracleDriver  # noqa: E402
from algt.mapping.drive import MapRun  # noqa: E402
from algt.mapping.gt import gt_in_image_pixels, lane_points, load_tile_gt  # noqa: E402
from algt.mapping.io import load_aerial_image  # noqa: E402
from algt.mapping.quality import map_quality  # noqa: E402
from algt.metrics import graph_arrays  # noqa: E402
from algt.metrics.core import evaluate_arrays  # noqa: E402
from algt.metrics.full import evaluate_full_arrays, parse_tile_id  # noqa: E402

QUALITY = ("off_lane", "wrong_way", "duplicated", "cross_links", "jitter_deg_per_10px", "splits_per_km",
           "merges_per_km")


def off_lane_share(poses, tree: cKDTree, lane_heading: np.ndarray, radius: float = 10.0) -> float:
    """Share of ``poses`` (x, y, heading) with no GT lane point within ``radius`` px heading within 45 degrees."""
    if not len(poses):
        return float("nan")
    off = 0
    for (x, y, h), found in zip(poses, tree.query_ball_point([p[:2] for p in poses], radius)):
        diff = np.abs(wrap_angle(lane_heading[found] - h)) if found else np.zeros(0)
        off += not bool(np.any(diff < math.pi / 4))
    return off / len(poses)


BORDER_BANDS = (0, 16, 48, 96, math.inf)  # px from the image border


def border_found(graph, gt_xy: np.ndarray, gt_heading: np.ndarray, width: int, height: int) -> list[dict]:
    """Per band of distance to the image border: the GT lane's share there and the share of its points
    (every 2 px) found (a lane point of ``graph`` within 8 px heading within 45 degrees), overall and for
    the GT lane entering the image (heading away from the nearest border by more than 60 degrees),
    leaving it (towards it) and running along it."""
    xy, heading = lane_points(graph, 2.0)
    found = np.zeros(len(gt_xy), dtype=bool)
    if len(xy):
        for i, near in enumerate(cKDTree(xy).query_ball_point(gt_xy, 8.0)):
            found[i] = bool(near) and bool(np.any(np.abs(wrap_angle(heading[near] - gt_heading[i])) < math.pi / 4))
    sides = np.stack([gt_xy[:, 0], gt_xy[:, 1], width - gt_xy[:, 0], height - gt_xy[:, 1]], axis=1)
    inward = np.array([[1, 0], [0, 1], [-1, 0], [0, -1]], dtype=np.float64)[sides.argmin(axis=1)]
    along_inward = np.cos(gt_heading) * inward[:, 0] + np.sin(gt_heading) * inward[:, 1]
    to_border = sides.min(axis=1)
    rows = []
    for low, high in zip(BORDER_BANDS[:-1], BORDER_BANDS[1:]):
        band = (to_border >= low) & (to_border < high)
        row = {"band": f"{low}-{high} px", "share": float(band.mean()), "found": float(found[band].mean())}
        for name, kind in (("entering", along_inward > 0.5), ("leaving", along_inward < -0.5),
                           ("along", np.abs(along_inward) <= 0.5)):
            row[name] = float(found[band & kind].mean()) if (band & kind).any() else float("nan")
        rows.append(row)
    return rows


def point_graph(graph, step: float = 2.0):
    """``graph`` as the TOPO walk sees it: points every ``step`` px along each edge, linked
    undirected. Returns ``(xy (P, 2) px, adjacency (P, P) csr of lengths px)``."""
    pos = {n: np.asarray(graph.nodes[n]["pos"][:2], dtype=np.float64) for n in graph.nodes}
    index, xy, links = {}, [], []

    def point(key, p):
        if key not in index:
            index[key] = len(xy)
            xy.append(p)
        return index[key]

    for u, v in graph.edges:
        a, b = pos[u], pos[v]
        count = max(2, int(np.hypot(*(b - a)) // step) + 1)
        previous = point(("node", u), a)
        for i in range(1, count):
            current = point(("node", v), b) if i == count - 1 else point((u, v, i), a + (b - a) * i / (count - 1))
            links.append((previous, current))
            previous = current
    xy, links = np.array(xy, dtype=np.float64).reshape(-1, 2), np.array(links, dtype=np.int64).reshape(-1, 2)
    length = np.hypot(*(xy[links[:, 0]] - xy[links[:, 1]]).T) + 1e-6
    rows, cols = np.r_[links[:, 0], links[:, 1]], np.r_[links[:, 1], links[:, 0]]
    return xy, csr_matrix((np.r_[length, length], (rows, cols)), shape=(len(xy), len(xy)))


def greedy_match(a_xy: np.ndarray, b_xy: np.ndarray, radius: float = 8.0) -> np.ndarray:
    """One-to-one matches, nearest pairs first, within ``radius`` px: for each point of ``a``
    its point of ``b`` or -1."""
    pairs = cKDTree(a_xy).sparse_distance_matrix(cKDTree(b_xy), radius, output_type="ndarray")
    match_a, match_b = np.full(len(a_xy), -1), np.full(len(b_xy), -1)
    order = np.argsort(pairs["v"], kind="stable")
    for i, j in zip(pairs["i"][order], pairs["j"][order]):
        if match_a[i] < 0 and match_b[j] < 0:
            match_a[i], match_b[j] = j, i
    return match_a


def topo_walk_losses(pred, gt, radius: float = 400.0, every: int = 10) -> dict[str, float]:
    """Where TOPO precision is lost (module docstring, TOPO walk); an approximation of the
    benchmark's walk (its point order and set matching are not replayed)."""
    pred_xy, pred_adj = point_graph(pred)
    gt_xy, gt_adj = point_graph(gt)
    match = greedy_match(pred_xy, gt_xy)
    sources = np.flatnonzero(match >= 0)[::every]
    gt_tree = cKDTree(gt_xy)
    counts = np.zeros(3)  # ok, topology, geometry
    leaks: dict[int, float] = {}  # the mapped point where the walk first leaves the GT's reach, and what it reaches
    for start in range(0, len(sources), 128):
        batch = sources[start:start + 128]
        pred_d, pred_before = dijkstra(pred_adj, indices=batch, limit=radius, return_predecessors=True)
        gt_d = dijkstra(gt_adj, indices=match[batch], limit=radius)
        for k in range(len(batch)):
            reached = np.flatnonzero(np.isfinite(pred_d[k]))
            gt_reached = np.isfinite(gt_d[k])
            ok = np.array([any(gt_reached[j] for j in near) for near in gt_tree.query_ball_point(pred_xy[reached], 8.0)])
            topology = ~ok & (match[reached] >= 0)
            counts += [ok.sum(), topology.sum(), (match[reached] < 0).sum()]
            lost = np.zeros(len(pred_xy), dtype=bool)
            lost[reached[topology]] = True
            entry: dict[int, int] = {}
            for q in sorted(reached[topology], key=lambda q: pred_d[k, q]):
                before = pred_before[k, q]
                entry[q] = before if before >= 0 and not lost[before] else entry.get(before, -1)
                if entry[q] >= 0:
                    leaks[entry[q]] = leaks.get(entry[q], 0.0) + 1.0
    junctions = [n for n in pred.nodes if pred.in_degree(n) + pred.out_degree(n) >= 3]
    gt_junctions = [n for n in gt.nodes if gt.in_degree(n) + gt.out_degree(n) >= 3]
    result = {"ok": counts[0] / counts.sum(), "topology": counts[1] / counts.sum(), "geometry": counts[2] / counts.sum(),
              "junctions": len(junctions), "gt_junctions": len(gt_junctions)}
    if junctions and gt_junctions and leaks:
        junction_xy = np.array([pred.nodes[n]["pos"][:2] for n in junctions])
        off_gt, _ = cKDTree(np.array([gt.nodes[n]["pos"][:2] for n in gt_junctions])).query(junction_xy)
        points, weight = np.array(list(leaks)), np.array(list(leaks.values()))
        to_junction, nearest = cKDTree(junction_xy).query(pred_xy[points])
        result["junctions_off_gt"] = float(np.mean(off_gt > 30.0))
        result["leaks_at_junctions"] = float(weight[to_junction < 20.0].sum() / weight.sum())
        result["leaks_at_junctions_off_gt"] = float(weight[(to_junction < 20.0) & (off_gt[nearest] > 30.0)].sum() / weight.sum())
    return result


def per_pose_scores(run_image, poses, gt, checkpoint: str) -> dict[str, float]:
    """Mean successor-LGP metrics of the model's prediction at each pose against the GT's successor graph there."""
    import torch

    from algt.inference import load_predictor

    model, postprocess, _ = load_predictor(checkpoint, torch.device("cpu"))
    driver, oracle = ModelDriver(model, postprocess, torch.device("cpu")), OracleDriver(gt)
    reader = array_reader(run_image)
    totals: dict[str, list[float]] = {}
    for start in range(0, len(poses), 16):
        batch = poses[start:start + 16]
        contexts = np.stack([warp_window(reader, ego_affine(*p)) for p in batch])
        for pred, target in zip(driver.predict(contexts, batch), oracle.predict(contexts, batch)):
            if target.number_of_edges() == 0:
                continue  # the pose is off every lane: the seeds row counts those
            scores = evaluate_arrays(graph_arrays(target), graph_arrays(pred)) if pred.number_of_edges() else \
                {"geo_precision": 0.0, "geo_recall": 0.0, "topo_precision": 0.0, "topo_recall": 0.0, "apls": 0.0}
            for key in ("geo_precision", "geo_recall", "topo_precision", "topo_recall", "apls"):
                totals.setdefault(key, []).append(float(scores[key]))
    return {k: float(np.nanmean(v)) for k, v in totals.items()} | {"poses": len(totals.get("apls", []))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", help="an algt map output directory (with map-state.pkl)")
    parser.add_argument("gt", help="annotations_full_lgp.pickle or the tile's .gpickle")
    parser.add_argument("tile", help="tile id city_i_X_Y")
    parser.add_argument("--image", default=None, help="the mapped image (default: from the run's state)")
    parser.add_argument("--checkpoint", default=None, help="re-predict driven poses with this model")
    parser.add_argument("--poses", type=int, default=64, help="driven poses re-predicted (default 64)")
    parser.add_argument("--trace", action="append", default=[], metavar="START/STOP",
                        help="also re-trace the field with these tracer thresholds (votes; repeatable), "
                             "e.g. --trace 2.5/0.5")
    parser.add_argument("--topo-walk", action="store_true",
                        help="also split the field graph's TOPO precision loss (an approximate replay, about a minute)")
    args = parser.parse_args()
    state = safe_load_pickle(Path(args.run) / "map-state.pkl")
    gt_city = load_tile_gt(args.gt, args.tile)
    gt = gt_in_image_pixels(gt_city, args.tile)
    lane_xy, lane_heading = lane_points(gt, 2.0)
    tree = cKDTree(lane_xy)
    image = load_aerial_image(args.image or state["identity"]["image"]).rgb
    # the run's own settings (its tracer included): the field graph is traced again from the evidence
    saved = {k: v for k, v in state["config"].items() if k in {f.name for f in dataclasses.fields(MapConfig)}}
    config = MapConfig(**saved)
    seeds = [tuple(p) for p in state["seeds"]] or [tuple(p) for p in state["driven"]]
    driven = [tuple(p) for p in state["driven"]]
    print(f"{args.tile}: {len(seeds)} seeds, {len(driven)} driven poses, GT {gt.number_of_nodes()} nodes")
    print(f"  seeds off every lane {off_lane_share(seeds, tree, lane_heading):.1%}, "
          f"driven poses off every lane {off_lane_share(driven, tree, lane_heading):.1%}")
    if args.checkpoint:
        rng = np.random.default_rng(0)
        sample = [driven[i] for i in sorted(rng.choice(len(driven), min(args.poses, len(driven)), replace=False))]
        s = per_pose_scores(image, sample, gt, args.checkpoint)
        print(f"  per pose ({s['poses']} on a lane): GEO {s['geo_precision']:.3f} / {s['geo_recall']:.3f}, "
              f"TOPO {s['topo_precision']:.3f} / {s['topo_recall']:.3f}, APLS {s['apls']:.3f}")
    # the saved run resumed (nothing left to drive): its fused graph, evidence and support
    run = MapRun(image, OracleDriver(gt), config, Path(args.run) / "map-state.pkl", state["identity"])
    _, _, ox, oy = parse_tile_id(args.tile)
    resolved = run.config  # the run's settings with the driver's defaults filled in (its tracer included)
    variants = [(rule, dataclasses.replace(resolved, aggregation=rule)) for rule in ("merge", "field")]
    for spec in args.trace:
        try:
            start, stop = (float(v) for v in spec.split("/"))
            trace = dataclasses.replace(resolved.trace, seed_strength=start, stop_strength=stop)
        except ValueError as exc:
            parser.error(f"--trace {spec!r}: give START/STOP votes, e.g. 2.5/0.5 ({exc})")
        variants.append((f"field {spec}", dataclasses.replace(resolved, aggregation="field", trace=trace)))
    for rule, variant in variants:
        run.config = variant
        graph = run.lane_graph()
        city = graph.copy()
        for n in city.nodes:
            city.nodes[n]["pos"] = city.nodes[n]["pos"] + np.array([ox, oy], dtype=np.float64)
        m = evaluate_full_arrays(graph_arrays(gt_city), graph_arrays(city), args.tile, apls_search="all")
        q = map_quality(graph, gt)
        print(f"  {rule:5s}: {graph.number_of_nodes()} nodes, GEO {m['geo_precision']:.3f} / {m['geo_recall']:.3f}, "
              f"TOPO {m['topo_precision']:.3f} / {m['topo_recall']:.3f}, APLS {m['apls']:.3f}, IoU {m['iou']:.3f}; "
              + ", ".join(f"{k} {q[k]:.3f}" for k in QUALITY)
              + f" (GT jitter {q['gt_jitter_deg_per_10px']:.2f}, splits/km {q['gt_splits_per_km']:.1f})")
        if rule == "field":
            h, w = image.shape[:2]
            print("    GT lane found by distance to the border: " + "; ".join(
                f"{r['band']} ({r['share']:.1%} of it) {r['found']:.2f} (entering {r['entering']:.2f}, "
                f"leaving {r['leaving']:.2f}, along {r['along']:.2f})"
                for r in border_found(graph, lane_xy, lane_heading, w, h)))
            if args.topo_walk:
                t = topo_walk_losses(graph, gt)
                print(f"    TOPO walk: mapped points reached ok {t['ok']:.3f}, on a GT lane the GT walk does not reach "
                      f"{t['topology']:.3f}, on no GT lane {t['geometry']:.3f}; junctions {t['junctions']} (GT "
                      f"{t['gt_junctions']}), {t.get('junctions_off_gt', float('nan')):.2f} of them > 30 px from every GT "
                      f"junction; topology losses entering within 20 px of a junction "
                      f"{t.get('leaks_at_junctions', float('nan')):.2f}, of one off every GT junction "
                      f"{t.get('leaks_at_junctions_off_gt', float('nan')):.2f}")


if __name__ == "__main__":
    main()
