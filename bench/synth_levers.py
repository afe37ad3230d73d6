"""Write a synthetic split with a chosen set of the renderer's realism levers (the lever table's data).

Same seed and split as ``algt synth`` (same worlds, same sample poses: the levers draw from their
own generator and change pixels only), e.g.

  .venv/bin/python bench/synth_levers.py runs/r25/train-levers --samples 1536 --seed 0 --levers canopy,camera
  .venv/bin/python bench/synth_levers.py runs/r25/heldout-levers --samples 200 --seed 7777 --split eval --levers canopy,camera
"""

from __future__ import annotations

import argparse

from algt.data.synthetic import write_split
from algt.data.synthetic.render import LEVERS, check_levers


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out_dir")
    parser.add_argument("--samples", type=int, default=1536)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--split", choices=("train", "eval"), default="train")
    parser.add_argument("--levers", default=",".join(LEVERS), help=f"comma-separated, of {','.join(LEVERS)} ('' = none)")
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()
    levers = check_levers([x for x in args.levers.split(",") if x])
    write_split(args.out_dir, args.samples, args.seed, args.split, workers=args.workers, levers=levers)
    print(f"{args.samples} {args.split} samples (seed {args.seed}, levers: {', '.join(levers) or 'none'}) -> {args.out_dir}")


if __name__ == "__main__":
    main()
