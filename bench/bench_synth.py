"""Synthetic generation speed on one core: samples per second (world build + render amortised).

    .venv/bin/python bench/bench_synth.py [--samples 192] [--split train]
"""

from __future__ import annotations

import argparse
import time

import cv2


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=192)
    parser.add_argument("--split", default="train")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    from algt.data.synthetic import SAMPLES_PER_WORLD, generate_samples

    start = time.perf_counter()
    first = None
    for i, _ in enumerate(generate_samples(args.samples, args.seed, args.split)):
        if i == 0:
            first = time.perf_counter() - start
    total = time.perf_counter() - start
    per_world = SAMPLES_PER_WORLD[args.split]
    print(f"{args.samples} {args.split} samples ({per_world} per world) in {total:.2f} s on one core: "
          f"{args.samples / total:.1f} samples/s (first sample after {first:.2f} s: world build + render)")


if __name__ == "__main__":
    main()
