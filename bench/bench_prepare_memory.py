"""Peak memory of ``algt prepare`` on a generated city of 40000x40000 pixels.

Writes a raw-layout city (RGB, centre-line and drivable PNGs of SIZE x SIZE pixels, streamed row
by row so the benchmark itself stays small; mostly constant content with a few lanes) and one
tile graph, runs ``algt prepare`` in a child process and prints the child's peak RSS, the wall
time of the image decoding and of the samples, and the size of the image cache.

Needs about 1.6 GB of disk per 10000^2 pixels (at 40000: ~10 GB cache, deleted afterwards) and
a few minutes.

    python bench/bench_prepare_memory.py                 # 40000 x 40000, 200 sample attempts
    python bench/bench_prepare_memory.py --size 10000 --max-samples 50 --workers 2
"""

from __future__ import annotations

import argparse
import pickle
import resource
import shutil
import struct
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

import networkx as nx
import numpy as np

CITY = "benchville"
LANE_SPACING = 2000  # px between vertical lanes drawn into the images


def write_png(path: Path, size: int, channels: int, row_for) -> None:
    """Stream a size x size 8-bit PNG (grey or RGB) whose row y is ``row_for(y)`` (bytes)."""
    def chunk(fh, kind: bytes, data: bytes) -> None:
        fh.write(struct.pack(">I", len(data)) + kind + data)
        fh.write(struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    colour_type = {1: 0, 3: 2}[channels]
    with open(path, "wb") as fh:
        fh.write(b"\x89PNG\r\n\x1a\n")
        chunk(fh, b"IHDR", struct.pack(">IIBBBBB", size, size, 8, colour_type, 0, 0, 0))
        z = zlib.compressobj(1)
        pending = []
        for y in range(size):
            pending.append(z.compress(b"\x00" + row_for(y)))  # filter type 0 (None)
            if sum(map(len, pending)) > 1 << 20:
                chunk(fh, b"IDAT", b"".join(pending))
                pending = []
        pending.append(z.flush())
        chunk(fh, b"IDAT", b"".join(pending))
        chunk(fh, b"IEND", b"")


def lane_rows(size: int, channels: int, background: int, lane: int, width: int):
    """Row factory: vertical lanes every LANE_SPACING px plus their bypasses (see lane_graph)."""
    base = np.full((size, channels), background, np.uint8)
    for x in range(LANE_SPACING // 2, size, LANE_SPACING):
        base[x - width // 2:x + width // 2 + 1] = lane
    plain = base.tobytes()
    bypass = base.copy()
    for x in range(LANE_SPACING // 2, size, LANE_SPACING):
        bypass[x + 60 - width // 2:x + 60 + width // 2 + 1] = lane
    shifted = bypass.tobytes()
    # bypass lanes run 60 px right of each lane between rows s+80 and s+220 of every 400 rows
    return lambda y: shifted if 80 <= (y % 400) <= 220 else plain


def lane_graph(size: int, x: float, spacing: float = 13.0) -> nx.DiGraph:
    """One lane driving up at column ``x`` with a bypass every 400 px (split right, merge back)."""
    g = nx.DiGraph()
    ys = np.arange(size - 100.0, 100.0, -spacing)
    for i, y in enumerate(ys):
        g.add_node(i, pos=np.array([x, y]))
    g.add_edges_from((i, i + 1) for i in range(len(ys) - 1))
    for i, y in enumerate(ys):
        if i % 30 == 0 and i + 24 < len(ys):
            chain = [i]
            for k, (dx, dy) in enumerate([(20, -20), (40, -40), (60, -60), (60, -120), (60, -180),
                                          (60, -220), (40, -250), (20, -280)]):
                chain.append(("bypass", i, k))
                g.add_node(chain[-1], pos=np.array([x + dx, y + dy]))
            chain.append(i + 23)
            g.add_edges_from(zip(chain[:-1], chain[1:]))
    return g


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=40000, help="city side in pixels (default 40000)")
    parser.add_argument("--max-samples", type=int, default=200)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--dir", default=None, help="work directory (default: a temporary one, deleted)")
    args = parser.parse_args()

    work = Path(args.dir) if args.dir else Path(tempfile.mkdtemp(prefix="bench-prepare-"))
    try:
        city_dir = work / "raw" / CITY
        tiles = city_dir / "tiles" / "train"
        tiles.mkdir(parents=True, exist_ok=True)
        t0 = time.time()
        s = args.size
        write_png(city_dir / f"{CITY}.png", s, 3, lane_rows(s, 3, 60, 230, 9))
        write_png(city_dir / f"{CITY}_centerlines.png", s, 1, lane_rows(s, 1, 0, 255, 1))
        write_png(city_dir / f"{CITY}_drivable.png", s, 1, lane_rows(s, 1, 0, 128, 15))
        x = LANE_SPACING // 2 + LANE_SPACING * ((s // 2) // LANE_SPACING)
        (tiles / f"{CITY}_0_{x - 2500}_0.gpickle").write_bytes(pickle.dumps(lane_graph(s, float(x)), protocol=4))
        png_mb = sum(p.stat().st_size for p in city_dir.glob("*.png")) / 1e6
        print(f"generated {s}x{s} city ({png_mb:.0f} MB of PNG) in {time.time() - t0:.0f} s")

        out = work / "out"
        cmd = [sys.executable, "-m", "algt", "prepare", str(work / "raw"), str(out), "--city", CITY,
               "--split", "train", "--max-samples", str(args.max_samples), "--workers", str(args.workers)]
        for label in ("cold (decode + samples)", "warm (cache reused, samples skipped)"):
            t0 = time.time()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            print(f"{label}: {time.time() - t0:.0f} s")
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024  # KiB on Linux
        cache_gb = sum(p.stat().st_size for p in (out / ".cache").glob("*.npy")) / 1e9
        samples = len(list(out.glob("*-graph.gpickle")))
        print(f"samples: {samples}; image cache {cache_gb:.1f} GB")
        print(f"peak RSS of algt prepare (largest process): {peak_mb:.0f} MiB "
              f"({'under' if peak_mb < 4096 else 'OVER'} the 4 GiB bound)")
    finally:
        if not args.dir:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
