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
  start / stop thresholds (votes), the same evidence: where the tracer sits on the precision / recall frontier.

    .venv/bin/python bench/map_attribution.py runs/map DATA/annotations_full_lgp.pickle austin_0_39178_3232 \\
        [--checkpoint CKPT] [--poses 64] [--trace 2.5/0.5 ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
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


if __name__ == "__main__":
    main()
