"""Realism of successor graphs: synthetic vs real statistics and two-sample KS distances.

Per graph: nodes, maximal paths, split nodes (out-degree >= 2). Per maximal path: length (px)
and net heading change (degrees, |sum of signed turns| along the path).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable

import networkx as nx
import numpy as np

from algt.graph.paths import maximal_paths, split_nodes

REAL_ANNOTATIONS = "urbanlanegraph/annotations_successor_lgp_eval.pickle"
STATISTICS = ("nodes", "paths", "splits", "path_length_px", "heading_change_deg")


def shared_dir() -> Path:
    """``$ALGT_SHARED``, else ``<repo>/../shared``."""
    env = os.environ.get("ALGT_SHARED")
    return Path(env) if env else Path(__file__).resolve().parents[3].parent / "shared"


def real_annotations_path() -> Path:
    return shared_dir() / REAL_ANNOTATIONS


def load_real_graphs(path: str | os.PathLike | None = None) -> list[nx.DiGraph]:
    """All graphs of a benchmark-format annotations pickle (default: the real eval split)."""
    from algt.graph.io import load_benchmark_pickle

    path = Path(path) if path is not None else real_annotations_path()
    if not path.exists():
        raise FileNotFoundError(f"{path}: real annotations not found (set ALGT_SHARED or pass a path)")
    return [g for splits in load_benchmark_pickle(path).values() for s in splits.values() for g in s.values()]


def graph_statistics(graphs: Iterable[nx.DiGraph]) -> dict[str, np.ndarray]:
    """The five statistics; per graph for nodes/paths/splits, per maximal path for the rest."""
    out: dict[str, list[float]] = {k: [] for k in STATISTICS}
    for g in graphs:
        paths = maximal_paths(g)
        out["nodes"].append(g.number_of_nodes())
        out["paths"].append(len(paths))
        out["splits"].append(len(split_nodes(g)))
        for p in paths:
            xy = np.array([g.nodes[n]["pos"][:2] for n in p], dtype=np.float64)
            d = np.diff(xy, axis=0)
            out["path_length_px"].append(float(np.linalg.norm(d, axis=1).sum()))
            if len(d) < 2:
                out["heading_change_deg"].append(0.0)
                continue
            turns = np.angle(np.exp(1j * np.diff(np.arctan2(d[:, 1], d[:, 0]))))
            out["heading_change_deg"].append(float(np.degrees(abs(turns.sum()))))
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}


def compare(real: dict[str, np.ndarray], synth: dict[str, np.ndarray]) -> list[dict]:
    """Rows: statistic, real and synthetic (median, q25, q75), KS statistic (scipy ks_2samp)."""
    from scipy.stats import ks_2samp

    rows = []
    for name in STATISTICS:
        a, b = real[name], synth[name]
        rows.append({"statistic": name, "real": tuple(np.percentile(a, [50, 25, 75])),
                     "synthetic": tuple(np.percentile(b, [50, 25, 75])),
                     "ks": float(ks_2samp(a, b).statistic)})
    return rows


def path_count_shares(stats: dict[str, np.ndarray]) -> dict[int, float]:
    paths = stats["paths"].astype(int)
    return {k: float(np.mean(paths == k)) for k in range(1, 5)} | {5: float(np.mean(paths >= 5))}


def format_report(real: dict[str, np.ndarray], synth: dict[str, np.ndarray]) -> str:
    """A plain-text table of :func:`compare` plus the share of graphs with 1..4, 5+ paths."""
    lines = [f"{'statistic':<20} {'real median (IQR)':>24} {'synthetic median (IQR)':>26} {'KS':>6}"]
    for r in compare(real, synth):
        fmt = lambda t: f"{t[0]:.1f} ({t[1]:.1f}-{t[2]:.1f})"  # noqa: E731
        flag = "" if r["ks"] < 0.15 else "  (>= 0.15)"
        lines.append(f"{r['statistic']:<20} {fmt(r['real']):>24} {fmt(r['synthetic']):>26} {r['ks']:6.3f}{flag}")
    rs, ss = path_count_shares(real), path_count_shares(synth)
    lines.append("paths per graph      " + "  ".join(f"{k}{'+' if k == 5 else ''}: {rs[k]:.0%}/{ss[k]:.0%}"
                                                     for k in rs) + "  (real/synthetic)")
    lines.append(f"graphs: real {len(real['nodes'])}, synthetic {len(synth['nodes'])}")
    return "\n".join(lines)


#: The renderer's realism elements as ``algt synth --stats`` reports them: (record key, unit).
ELEMENTS = (("canopy_over_road", "share of the drivable area under a tree crown"),
            ("canopy_trees", "mature street trees per world (canopy lever)"),
            ("canopy_mean_radius_px", "their mean crown radius, px"),
            ("canopy_leafiness", "street-tree density factor (canopy lever)"),
            ("camera_blur_px", "blur sigma, px (camera lever)"),
            ("camera_jpeg_quality", "JPEG quality (camera lever)"),
            ("camera_saturation", "saturation factor (camera lever)"),
            ("camera_contrast", "contrast factor (camera lever)"),
            ("camera_gamma", "gamma (camera lever)"),
            ("camera_haze", "bluish haze blend (camera lever)"))


def element_statistics(seed: int, worlds: int = 2, split: str = "eval", levers=None, size: int | None = None) -> dict:
    """What the renderer's realism levers drew in the first ``worlds`` worlds of a split:
    ``{key: (worlds,) array}`` for every :data:`ELEMENTS` key a lever recorded (``levers``: None =
    the generator's default; ``size``: a smaller world, px, for quick checks)."""
    from algt.data.synthetic.generator import SPLITS, world_style
    from algt.data.synthetic.render import DEFAULT_LEVERS, check_levers, render_world
    from algt.data.synthetic.styles import STYLE_PRESETS
    from algt.data.synthetic.world import WORLD_SIZE_PX, build_world

    levers = check_levers(DEFAULT_LEVERS if levers is None else levers)
    out: dict[str, list] = {}
    for w in range(worlds):
        rng = np.random.default_rng(np.random.SeedSequence([seed, SPLITS[split], w, 0]))
        lever_rng = np.random.default_rng(np.random.SeedSequence([seed, SPLITS[split], w, 0, 1]))
        record: dict = {}
        world = build_world(rng, size or WORLD_SIZE_PX)
        render_world(world, STYLE_PRESETS[world_style(seed, w)], rng, levers, lever_rng, record)
        for key, _ in ELEMENTS:
            if key in record:
                out.setdefault(key, []).append(float(record[key]))
    return {k: np.asarray(v) for k, v in out.items()}


def format_elements(stats: dict, levers) -> str:
    """A plain-text table of :func:`element_statistics`: mean and range per element."""
    lines = [f"renderer elements (levers: {', '.join(levers) or 'none'}), over {len(next(iter(stats.values())))} worlds"
             if stats else "renderer elements: none recorded"]
    for key, what in ELEMENTS:
        if key in stats:
            v = stats[key]
            lines.append(f"  {key:<22} {v.mean():8.3f}  ({v.min():.3f}-{v.max():.3f})  {what}")
    return "\n".join(lines)
