"""Point refinement: each predicted polyline point moved by a small offset read from fine features.

The decoder places the points through attention over the coarse feature grid (8x8 tokens for the
demo: 32 ROI px per token), so their error stays at a few pixels even when the query is right.
:class:`PointRefiner` looks at the image where each point already is: it fuses the backbone's
early feature maps (strides 4 and 8 of the model's view, e.g. 32x32 and 16x16 for a 128 px view)
into one map, samples it (bilinear) on a small window around every point, and predicts that
point's offset from the window, the query's decoder output and the point's index along the path.
The incoming points are detached (as Deformable DETR's box refinement): the refinement learns a
correction, the decoder keeps learning the path.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from torchvision.ops import MLP

__all__ = ["PointRefiner"]


class PointRefiner(nn.Module):
    """Fine feature maps + points -> refined points.

    ``fine_channels``: the channels of the backbone's fine maps, finest first (each map's side a
    whole multiple of the next one's). ``dim``: the decoder width c. ``window``: the sampling
    window is window x window points spaced one cell of the finest map apart. ``max_shift``: the
    largest offset, as a fraction of the model's view (the offset is ``max_shift * tanh(.)``).
    """

    def __init__(self, fine_channels: tuple[int, ...], dim: int, num_points: int, width: int = 32,
                 window: int = 3, max_shift: float = 0.0625):
        super().__init__()
        if not fine_channels:
            raise ValueError("model.refine_points needs a backbone with fine feature maps (efficientnet_lite0, resnet18/50)")
        self.project = nn.ModuleList(nn.Conv2d(c, width, 1) for c in fine_channels)
        self.fuse = nn.Sequential(nn.ReLU(inplace=True), nn.Conv2d(width, width, 3, padding=1), nn.ReLU(inplace=True))
        steps = torch.arange(window, dtype=torch.float32) - (window - 1) / 2
        self.register_buffer("window", torch.stack(torch.meshgrid(steps, steps, indexing="xy"), -1).view(-1, 2),
                             persistent=False)  # (window^2, 2) in cells of the finest map
        self.point_embed = nn.Embedding(num_points, dim)
        self.query_proj = nn.Linear(dim, dim)
        self.window_proj = nn.Linear(width * window * window, dim)
        self.offset_head = MLP(dim, [dim, 2])
        last = [m for m in self.offset_head if isinstance(m, nn.Linear)][-1]
        nn.init.zeros_(last.weight)  # starts as the identity: the refinement can only learn to help
        nn.init.zeros_(last.bias)
        self.max_shift = max_shift

    def fine_map(self, fine_features: list[torch.Tensor]) -> torch.Tensor:
        """[(B, C_i, h_i, w_i)] finest first -> (B, width, h_0, w_0)."""
        size = fine_features[0].shape[-2:]
        fused = sum(F.interpolate(proj(f), size=size, mode="bilinear", align_corners=False) if f.shape[-2:] != size
                    else proj(f) for proj, f in zip(self.project, fine_features))
        return self.fuse(fused)

    def forward(self, fine_features: list[torch.Tensor], queries: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
        """``queries`` (B, Q, c) decoder outputs; ``grid`` (B, Q, n, 2) the points in grid_sample's [-1, 1]
        coordinates of the model's view (align_corners=False) -> refined points (B, Q, n, 2), same coordinates."""
        fine = self.fine_map(fine_features)
        batch, queries_n, n, _ = grid.shape
        grid = grid.detach()
        cell = 2.0 / torch.tensor(fine.shape[-1:-3:-1], dtype=grid.dtype, device=grid.device)  # (x, y) per cell
        samples = grid.unsqueeze(3) + self.window.to(grid) * cell  # (B, Q, n, k, 2)
        sampled = F.grid_sample(fine, samples.view(batch, queries_n * n, -1, 2).to(fine.dtype), mode="bilinear",
                                padding_mode="zeros", align_corners=False)  # (B, width, Q*n, k)
        sampled = sampled.permute(0, 2, 1, 3).reshape(batch, queries_n, n, -1)
        hidden = (self.window_proj(sampled) + self.query_proj(queries).unsqueeze(2)
                  + self.point_embed.weight.to(sampled.dtype))
        offset = self.max_shift * 2 * torch.tanh(self.offset_head(F.relu(hidden)))  # view fraction -> [-1, 1] units
        return grid + offset
