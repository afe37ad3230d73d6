"""The rows of the method's two tables: which config each names, the split it is scored on, and the
published figures beside it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

__all__ = ["CITY", "Row", "ABLATION_ROWS", "TEST_ROWS", "PUBLISHED_ABLATION_BASE", "PUBLISHED_TEST"]

CITY = "paloalto"
# Published figures of the method (Palo Alto), as recorded in this project (issue 12). The
# ablation rows "Polyline", "PSPNet" and "(4,4,128,10)" carry the same figures: they are one model.
# None: not recorded in algt (see the paper); the table then shows "n/a".
PUBLISHED_ABLATION_BASE = {"topo_precision": 0.479, "topo_recall": 0.420, "geo_precision": 0.639,
                           "geo_recall": 0.594, "apls": 0.664, "sda@20": 0.251, "sda@50": 0.479, "iou": 0.338}
PUBLISHED_TEST = {"topo_precision": 0.481, "topo_recall": 0.437, "geo_precision": 0.645, "geo_recall": 0.606,
                  "apls": 0.714, "sda@20": 0.224, "sda@50": 0.497, "iou": 0.343}


@dataclass(frozen=True)
class Row:
    """One row of a table: ``config`` is a file of ``configs/paper/``; ``split`` the one it is scored on."""

    table: str  # "ablation" | "test"
    group: str
    label: str
    config: str
    split: str
    published: Mapping[str, float] | None = None


ABLATION_ROWS = (
    Row("ablation", "Representation", "Polyline", "polyline.yaml", "eval", PUBLISHED_ABLATION_BASE),
    Row("ablation", "Representation", "Bezier", "bezier.yaml", "eval"),
    Row("ablation", "Backbone", "ResNet-50", "backbone-resnet50.yaml", "eval"),
    Row("ablation", "Backbone", "ViT", "backbone-vit_b_16.yaml", "eval"),
    Row("ablation", "Backbone", "PSPNet", "backbone-pspnet.yaml", "eval", PUBLISHED_ABLATION_BASE),
    Row("ablation", "Backbone", "PSPNet + ResNet-50", "backbone-pspnet+resnet50.yaml", "eval"),
    Row("ablation", "Architecture", "(1,1,64,10)", "arch-1-1-64-10.yaml", "eval"),
    Row("ablation", "Architecture", "(2,2,128,20)", "arch-2-2-128-20.yaml", "eval"),
    Row("ablation", "Architecture", "(4,4,128,10)", "arch-4-4-128-10.yaml", "eval", PUBLISHED_ABLATION_BASE),
)
TEST_ROWS = (Row("test", "Palo Alto test", "ALGT (PSPNet + ResNet-50)", "default.yaml", "test", PUBLISHED_TEST),)
