"""Realism of synthetic successor graphs vs the real UrbanLaneGraph eval annotations.

Prints real and synthetic median (IQR) and the two-sample KS statistic (scipy.stats.ks_2samp) for
nodes, maximal paths and split nodes per graph, path length (px) and net heading change along a
path (degrees); aim: KS < 0.15 each.

    .venv/bin/python bench/synth_realism.py [--samples 480] [--seed 3] [--split eval]
"""

from __future__ import annotations

import argparse
import sys


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=480)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--split", default="eval", help="eval (default) draws 24 samples per world: more worlds per sample count")
    parser.add_argument("--real", default=None, help="annotations pickle (default ../shared/urbanlanegraph/...)")
    args = parser.parse_args()
    from algt.cli import main as cli

    return cli(["synth", "--stats", "--samples", str(args.samples), "--seed", str(args.seed),
                "--split", args.split] + (["--real", args.real] if args.real else []))


if __name__ == "__main__":
    sys.exit(main())
