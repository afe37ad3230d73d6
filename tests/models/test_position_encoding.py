import math

import pytest
import torch

from algt.models.position_encoding import PositionEncodingSine


def test_shape_dtype_and_formula():
    dim, h, w = 16, 5, 7
    pos = PositionEncodingSine(dim)(torch.zeros(2, 3, h, w))
    assert pos.shape == (1, dim, h, w) and pos.dtype == torch.float32
    # every channel of every cell by the formula: y half (rows), then x half (columns);
    # channel 2k / 2k+1 of a half = sin / cos of coordinate / 10000^(2k/half), coordinate (i+1)/h * 2 pi
    half = dim // 2
    for i in range(h):
        for j in range(w):
            for c in range(dim):
                coord = (i + 1) / h if c < half else (j + 1) / w
                k = (c % half) // 2
                angle = coord * 2 * math.pi / 10000 ** (2 * k / half)
                value = math.sin(angle) if c % 2 == 0 else math.cos(angle)
                assert pos[0, c, i, j].item() == pytest.approx(value, abs=1e-5), (c, i, j)
    i, j = 3, 4
    y, x = (i + 1) / h * 2 * math.pi, (j + 1) / w * 2 * math.pi
    half = dim // 2
    assert pos[0, 0, i, j] == pytest.approx(math.sin(y), abs=1e-5)
    assert pos[0, 1, i, j] == pytest.approx(math.cos(y), abs=1e-5)
    assert pos[0, 2, i, j] == pytest.approx(math.sin(y / 10000 ** (2 / half)), abs=1e-5)
    assert pos[0, half, i, j] == pytest.approx(math.sin(x), abs=1e-5)
    assert pos[0, half + 1, i, j] == pytest.approx(math.cos(x), abs=1e-5)
    # y half depends only on the row, x half only on the column
    assert torch.allclose(pos[0, :half, :, 0:1].expand(-1, -1, w), pos[0, :half])
    assert torch.allclose(pos[0, half:, 0:1, :].expand(-1, h, -1), pos[0, half:])


def test_every_cell_is_distinct_and_dtype_follows_features():
    pos = PositionEncodingSine(32)(torch.zeros(1, 1, 8, 8, dtype=torch.bfloat16))
    assert pos.dtype == torch.bfloat16
    flat = pos.float().flatten(2)[0].T  # (64, 32)
    assert torch.cdist(flat, flat).add(torch.eye(64) * 10).min() > 1e-2


def test_dim_must_divide_by_four():
    with pytest.raises(ValueError, match="divisible by 4"):
        PositionEncodingSine(6)
