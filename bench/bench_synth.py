"""Synthetic generation speed on one core: samples per second (world build + render amortised).

    .venv/bin/python bench/bench_synth.py [--samples 512] [--split train]

The default is two whole train worlds: streaming consumes whole worlds, so a partial world would
count its build + render cost against too few samples.
"""

from __future__ import annotations

import argparse
import time

import cv2


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=512)
    parser.add_argument("--split", default="train")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    from algt.data.synthetic import SAMPLES_PER_WORLD, generate_samples

    start, cpu_start = time.perf_counter(), time.process_time()
    first = None
    for i, _ in enumerate(generate_samples(args.samples, args.seed, args.split)):
        if i == 0:
            first = time.process_time() - cpu_start
    wall = time.perf_counter() - start
    cpu = time.process_time() - cpu_start
    per_world = SAMPLES_PER_WORLD[args.split]
    print(f"{args.samples} {args.split} samples ({per_world} per world), one thread: "
          f"{args.samples / cpu:.1f} samples/s of CPU time ({cpu:.2f} s), "
          f"{args.samples / wall:.1f} samples/s wall ({wall:.2f} s, includes other load on the machine); "
          f"world build + render {first:.2f} s CPU")


if __name__ == "__main__":
    main()
