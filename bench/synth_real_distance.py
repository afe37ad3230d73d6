"""How far synthetic imagery is from the real crops: KID on ImageNet backbone features of patches.

Every ROI (the real ``*-rgb.png`` crops of ../shared/urbanlanegraph/img/, and the ``*-rgb.png`` of
each synthetic sample directory) is seen as the demo model sees it (256 px ROI at 128 px), cut
into 64 px patches (stride 16, 25 per ROI), and each patch becomes the mean-pooled 1280-channel
feature of the ImageNet EfficientNet-Lite0 (the demo backbone, before any training). KID =
unbiased MMD^2 with the cubic polynomial kernel (Binkowski et al. 2018), mean over random subsets
of 100 patches per side; lower = closer to the real crops. The same-size split of the real
patches against themselves (first vs last 3 crops) gives the floor the estimate can reach.

  .venv/bin/python bench/synth_real_distance.py runs/r25/kid-none runs/r25/kid-canopy ... --max-images 48
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

REPO = Path(__file__).resolve().parents[1]
PATCH, STRIDE, VIEW = 64, 16, 128


def patch_features(backbone, images: list[np.ndarray]) -> np.ndarray:
    """(N * 25, 1280) features of the 64 px patches of 256 px RGB uint8 ROIs seen at 128 px."""
    from algt.models.backbone import IMAGENET_MEAN, IMAGENET_STD

    mean, std = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    feats = []
    for rgb in images:
        x = torch.from_numpy(np.array(rgb)).permute(2, 0, 1)[None].float() / 255.0
        x = F.interpolate(x, size=(VIEW, VIEW), mode="bilinear", antialias=True, align_corners=False)
        patches = x.unfold(2, PATCH, STRIDE).unfold(3, PATCH, STRIDE)  # (1, 3, 5, 5, 64, 64)
        patches = patches.permute(0, 2, 3, 1, 4, 5).reshape(-1, 3, PATCH, PATCH)
        with torch.no_grad():
            f = backbone((patches - mean) / std)["features"]
        feats.append(f.mean((2, 3)).numpy())
    return np.concatenate(feats)


def kid(a: np.ndarray, b: np.ndarray, subset: int = 100, rounds: int = 50, seed: int = 0) -> float:
    """Unbiased MMD^2 (cubic polynomial kernel) between feature sets a (N, d) and b (M, d)."""
    rng = np.random.default_rng(seed)
    d = a.shape[1]
    m = min(subset, len(a), len(b))
    vals = []
    for _ in range(rounds):
        x = a[rng.choice(len(a), m, replace=False)]
        y = b[rng.choice(len(b), m, replace=False)]
        kxx, kyy, kxy = ((x @ x.T) / d + 1) ** 3, ((y @ y.T) / d + 1) ** 3, ((x @ y.T) / d + 1) ** 3
        off = ~np.eye(m, dtype=bool)
        vals.append(kxx[off].mean() + kyy[off].mean() - 2 * kxy.mean())
    return float(np.mean(vals))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sample_dirs", nargs="+", help="synthetic sample directories (their *-rgb.png ROIs)")
    parser.add_argument("--max-images", type=int, default=48, help="ROIs per directory (default 48)")
    parser.add_argument("--shared", default=os.environ.get("ALGT_SHARED", str(REPO.parent / "shared")))
    args = parser.parse_args()
    torch.set_num_threads(1)
    from algt.models.backbone import efficientnet_lite0

    backbone = efficientnet_lite0(pretrained=True, output_stride=32).eval()
    read = lambda p: np.asarray(Image.open(p).convert("RGB"))  # noqa: E731
    real_paths = sorted((Path(args.shared) / "urbanlanegraph" / "img").glob("*-rgb.png"))
    if not real_paths:
        raise SystemExit(f"{args.shared}/urbanlanegraph/img: no *-rgb.png crops")
    real = patch_features(backbone, [read(p) for p in real_paths])
    per = len(real) // len(real_paths)
    floor = kid(real[:3 * per], real[-3 * per:], subset=min(75, 3 * per))
    print(f"real patches: {len(real)}; KID real(first 3 crops) vs real(last 3): {floor:.3f} (floor)")
    for d in args.sample_dirs:
        paths = sorted(Path(d).glob("*-rgb.png"))
        paths = paths[::max(1, len(paths) // args.max_images)][:args.max_images]  # every city (ids start with it)
        if not paths:
            raise SystemExit(f"{d}: no *-rgb.png samples")
        synth = patch_features(backbone, [read(p) for p in paths])
        print(f"{d:40s} {len(paths):3d} ROIs  KID vs real {kid(real, synth):7.3f}")


if __name__ == "__main__":
    main()
