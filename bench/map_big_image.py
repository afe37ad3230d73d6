"""Mapping big images in tiles: peak memory and km² per CPU-hour as the image grows.

    .venv/bin/python bench/map_big_image.py [--sizes 4000 8000 16000] [--fill 1 1 0.25]
        [--processes 1 2] [--tile-size 2048] [--seed-spacing 96 --seed-headings 8]
        [--checkpoint CKPT --model-size 1536 --amp auto] [--workdir runs/bench-map-big]

For each size it writes a synthetic mosaic GeoTIFF (``mosaic-<size>.tif``, 0.15 m/px, EPSG:32617)
by windows: cells of 2304 px worlds (``algt synth --task full`` tiles, seed 0; four distinct
worlds repeated), a ``fill`` fraction of the cells holding a world and the rest bare ground, and
its GT (``mosaic-<size>-gt.gpickle``). Making it is bounded too: four worlds in memory, one cell
written at a time. Then it maps the mosaic with the oracle driver (``grid`` seeding) through
:func:`algt.mapping.tiling.map_tiled` in a child process (``torchrun --standalone`` for more than
one process, gloo) and prints per size and process count: tiles, nodes, wall and CPU seconds
(all processes), km² per CPU-hour and per wall-hour, the peak RSS of each process, and the
tiles / CPU seconds of each rank. With ``--checkpoint`` a ``--model-size`` px mosaic is also
mapped with the model (consensus seeding, the ``algt map`` defaults, ``--amp`` as ``algt map``'s:
auto is bf16 where the CPU runs it natively) on each of ``--processes``.

The child runs with OMP_NUM_THREADS=1 (one core per process); on a shared machine the wall
times include other load, the CPU times do not.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

WORLD_PX = 2304
DISTINCT_WORLDS = 4


def filled(col: int, row: int, fill: float) -> bool:
    """Whether mosaic cell ``(col, row)`` holds a world: a fixed low-discrepancy pattern with
    about ``fill`` of the cells filled (1: all)."""
    return fill >= 1 or ((col * 0.618034 + row * 0.414214) % 1.0) < fill


def make_mosaic(out_dir: Path, size: int, fill: float, seed: int = 0) -> tuple[Path, Path, int]:
    """``(image, gt, gt_nodes)`` of a ``size`` px mosaic (written once, reused)."""
    import networkx as nx
    import rasterio
    from rasterio.transform import from_origin
    from rasterio.windows import Window

    from algt.data.synthetic.full import full_tile
    from algt.graph.io import load_graph_pickle, save_graph_pickle

    image = out_dir / f"mosaic-{size}-fill{fill:g}.tif"
    gt_path = out_dir / f"mosaic-{size}-fill{fill:g}-gt.gpickle"
    if image.is_file() and gt_path.is_file():
        return image, gt_path, load_graph_pickle(gt_path).number_of_nodes()
    out_dir.mkdir(parents=True, exist_ok=True)
    worlds = {}
    gt = nx.DiGraph()
    profile = {"driver": "GTiff", "width": size, "height": size, "count": 3, "dtype": "uint8",
               "crs": "EPSG:32617", "transform": from_origin(500000.0, 4000000.0, 0.15, 0.15),
               "tiled": True, "blockxsize": 512, "blockysize": 512}
    tmp = image.with_suffix(".tmp.tif")
    cells = -(-size // WORLD_PX)
    with rasterio.open(tmp, "w", **profile) as dst:
        for row in range(cells):
            for col in range(cells):
                x0, y0 = col * WORLD_PX, row * WORLD_PX
                w, h = min(WORLD_PX, size - x0), min(WORLD_PX, size - y0)
                if not filled(col, row, fill):
                    dst.write(np.full((3, h, w), 96, dtype=np.uint8), window=Window(x0, y0, w, h))
                    continue
                k = (row * cells + col) % DISTINCT_WORLDS
                if k not in worlds:
                    worlds[k] = full_tile(seed, k, WORLD_PX)
                world = worlds[k]
                dst.write(np.moveaxis(world.rgb[:h, :w], -1, 0), window=Window(x0, y0, w, h))
                offset = np.array(world.offset, dtype=np.float64)
                base = gt.number_of_nodes()
                index = {}
                for n, pos in world.graph.nodes(data="pos"):
                    p = np.asarray(pos[:2], dtype=np.float64) - offset
                    if p[0] < w and p[1] < h:
                        index[n] = base + len(index)
                        gt.add_node(index[n], pos=p + (x0, y0))
                gt.add_edges_from((index[u], index[v]) for u, v in world.graph.edges if u in index and v in index)
    save_graph_pickle(gt, gt_path)
    os.replace(tmp, image)
    return image, gt_path, gt.number_of_nodes()


def map_one(args) -> None:
    """The child: map one image, print a JSON line (rank 0)."""
    from algt.graph.io import load_graph_pickle
    from algt.mapping import MapConfig, OracleDriver
    from algt.mapping.tiling import map_tiled

    t0 = time.perf_counter()
    if args.checkpoint:
        import torch

        from algt.device import resolve_amp
        from algt.inference import load_predictor
        from algt.mapping import ModelDriver

        torch.set_num_threads(1)
        cpu = torch.device("cpu")
        model, postprocess, _ = load_predictor(args.checkpoint, cpu, None, None)
        driver, config = ModelDriver(model, postprocess, cpu, resolve_amp(args.amp, cpu)), MapConfig()
    else:
        spacing = args.seed_spacing
        driver = OracleDriver(load_graph_pickle(args.gt), snap_radius=spacing / np.sqrt(2))
        config = MapConfig(seeding="grid", seed_spacing=spacing, seed_headings=args.seed_headings)
    summary = map_tiled(args.map_one, args.out, driver, config=config, tile_size=args.tile_size, progress=False)
    if summary is None:
        return
    usage = resource.getrusage(resource.RUSAGE_SELF)
    ranks = summary["tiling"]["per_rank"]
    print(json.dumps({"nodes": summary["nodes"], "edges": summary["edges"], "tiles": summary["tiling"]["tiles"],
                      "stitch": summary["tiling"]["stitch"], "area_km2": summary["area_km2"],
                      "wall_s": time.perf_counter() - t0,
                      "rank0_cpu_s": usage.ru_utime + usage.ru_stime, "rank0_peak_rss_mb": usage.ru_maxrss / 1024,
                      "per_rank": [{k: r[k] for k in ("rank", "cpu_seconds", "peak_rss_mb", "seconds")} |
                                   {"tiles": len(r["tiles"]) + len(r["resumed"])} for r in ranks]}))


def run_child(image: Path, gt: Path | None, out: Path, processes: int, args, checkpoint: str | None = None) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    script = [str(Path(__file__).resolve()), "--map-one", str(image), "--out", str(out),
              "--tile-size", str(args.tile_size), "--seed-spacing", str(args.seed_spacing),
              "--seed-headings", str(args.seed_headings), "--amp", args.amp]
    script += ["--gt", str(gt)] if gt else ["--checkpoint", checkpoint]
    if processes == 1:
        cmd = [sys.executable, *script]
    else:
        torchrun = str(Path(sys.executable).with_name("torchrun"))
        cmd = [torchrun, "--standalone", "--nproc_per_node", str(processes), *script]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{done.stderr[-3000:]}")
    result = json.loads(done.stdout.strip().splitlines()[-1])
    result["wall_s"] = time.perf_counter() - t0  # the processes' start included
    result["cpu_s"] = result["rank0_cpu_s"] + sum(r["cpu_seconds"] for r in result["per_rank"][1:])
    result["peak_rss_mb"] = max([result["rank0_peak_rss_mb"]] + [r["peak_rss_mb"] for r in result["per_rank"]])
    result["km2_per_cpu_hour"] = result["area_km2"] / (result["cpu_s"] / 3600)
    result["km2_per_wall_hour"] = result["area_km2"] / (result["wall_s"] / 3600)
    return result


def main() -> None:
    from algt.device import AMP_MODES  # torch-free

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[4000, 8000, 16000])
    parser.add_argument("--fill", type=float, nargs="+", default=None,
                        help="fraction of world cells per size (default 1 for every size)")
    parser.add_argument("--processes", type=int, nargs="+", default=[1])
    parser.add_argument("--tile-size", type=int, default=2048)
    parser.add_argument("--seed-spacing", type=int, default=96)
    parser.add_argument("--seed-headings", type=int, default=8)
    parser.add_argument("--checkpoint", default=None)
    parser.add_argument("--model-size", type=int, default=1536)
    parser.add_argument("--amp", default="auto", choices=AMP_MODES, help="the model's precision (as algt map's)")
    parser.add_argument("--workdir", default="runs/bench-map-big")
    parser.add_argument("--map-one", default=None, help=argparse.SUPPRESS)  # the child
    parser.add_argument("--gt", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--out", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.map_one:
        map_one(args)
        return
    fills = args.fill or [1.0] * len(args.sizes)
    if len(fills) != len(args.sizes):
        raise SystemExit("give one --fill per --sizes")
    work = Path(args.workdir)
    rows, started = [], time.strftime("%Y%m%d-%H%M%S")
    header = ("| driver | size px | fill | km² | GT nodes | processes | tiles | nodes | wall s | CPU s | "
              "km²/CPU-h | km²/wall-h | peak RSS MB | per rank (tiles, CPU s, peak MB) |")
    print(header)
    print("|" + "---|" * (header.count("|") - 1))

    def report(driver: str, size: int, fill: float, gt_nodes, processes: int, r: dict) -> None:
        split = "; ".join(f"{p['tiles']}, {p['cpu_seconds']:.0f}, {p['peak_rss_mb']:.0f}" for p in r["per_rank"])
        print(f"| {driver} | {size} | {fill:g} | {r['area_km2']:.2f} | {gt_nodes} | {processes} | {r['tiles']} | "
              f"{r['nodes']} | {r['wall_s']:.0f} | {r['cpu_s']:.0f} | {r['km2_per_cpu_hour']:.2f} | "
              f"{r['km2_per_wall_hour']:.2f} | {r['peak_rss_mb']:.0f} | {split} |", flush=True)
        rows.append({"driver": driver, "size": size, "fill": fill, "gt_nodes": gt_nodes,
                     "processes": processes, **r})
        (work / f"results-{started}.json").write_text(json.dumps(rows, indent=1))

    for size, fill in zip(args.sizes, fills):
        image, gt, gt_nodes = make_mosaic(work, size, fill)
        for processes in args.processes:
            out = work / f"map-{size}-fill{fill:g}-p{processes}-{int(time.time())}"
            report("oracle", size, fill, gt_nodes, processes, run_child(image, gt, out, processes, args))
    if args.checkpoint:
        image, _, gt_nodes = make_mosaic(work, args.model_size, 1.0)
        for processes in args.processes:
            out = work / f"map-model-{args.model_size}-p{processes}-{int(time.time())}"
            report(f"model ({args.amp})", args.model_size, 1.0, gt_nodes, processes,
                   run_child(image, None, out, processes, args, args.checkpoint))


if __name__ == "__main__":
    main()
