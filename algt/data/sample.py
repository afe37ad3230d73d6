"""The successor-LGP sample and its files on disk (cutting one from a world: :mod:`algt.data.extract`).

Shared by the synthetic generator (``algt.data.synthetic``) and the UrbanLaneGraph preparation
(``algt.data.urbanlanegraph``), so that one reader serves both.

Files of one sample in a flat directory, named ``<sample_id>-<kind>``:

=================================== ======================================================
``rgb.png``                         ROI RGB, 256x256x3 uint8
``rgb-context.png``                 context RGB, 512x512x3 uint8
``centerlines-sdf-context.png``     512x512 uint8, 255*(1-min(d,20)/20), d = px distance to
                                    all lane centre lines drawn 3 px wide
``centerlines-sdf-ego-context.png`` the same for the successor tree within 500 px
``drivable.png``                    512x512 uint8 (128 lane, 255 parking, 0 not drivable)
``graph.gpickle``                   successor tree within 300 px in ROI pixels, nodes in BFS
                                    order from the ego (written last: it marks completion)
=================================== ======================================================
"""

from __future__ import annotations

import os
import pickle
from dataclasses import dataclass
from pathlib import Path

import cv2
import networkx as nx
import numpy as np

from algt.graph import CONTEXT_SIZE, ROI_OFFSET, ROI_SIZE
from algt.fileio import atomic_write, make_directory, png_bytes
from algt.graph.io import GraphFileError, load_graph_pickle, save_benchmark_pickle

__all__ = [
    "FILE_KINDS",
    "Sample",
    "write_sample",
    "read_sample",
    "list_samples",
    "incomplete_samples",
    "sample_exists",
    "write_annotations",
]


FILE_KINDS = {
    "rgb": "rgb.png",
    "rgb_context": "rgb-context.png",
    "sdf_context": "centerlines-sdf-context.png",
    "sdf_ego_context": "centerlines-sdf-ego-context.png",
    "drivable": "drivable.png",
    "graph": "graph.gpickle",
}



@dataclass
class Sample:
    """One successor-LGP sample (arrays as on disk, graph in ROI pixels)."""

    sample_id: str
    rgb_context: np.ndarray  # (512, 512, 3) uint8 RGB
    sdf_context: np.ndarray  # (512, 512) uint8
    sdf_ego_context: np.ndarray  # (512, 512) uint8
    drivable: np.ndarray  # (512, 512) uint8
    graph: nx.DiGraph  # successor tree, ROI pixels

    @property
    def rgb(self) -> np.ndarray:
        """The ROI: central 256x256 of the context, (256, 256, 3) uint8."""
        o = ROI_OFFSET
        return self.rgb_context[o:o + ROI_SIZE, o:o + ROI_SIZE]


# ----------------------------------------------------------------------------- files

def _path(out_dir: Path, sample_id: str, kind: str) -> Path:
    return Path(out_dir) / f"{sample_id}-{FILE_KINDS[kind]}"


def sample_exists(out_dir: str | os.PathLike, sample_id: str) -> bool:
    """A sample is complete when its graph file (written last) exists."""
    return _path(Path(out_dir), sample_id, "graph").exists()


def write_sample(out_dir: str | os.PathLike, sample: Sample) -> None:
    """Write the six files of ``sample``; each atomically, the graph last (completion marker)."""
    out_dir = Path(out_dir)
    make_directory(out_dir)
    images = {
        "rgb": sample.rgb,
        "rgb_context": sample.rgb_context,
        "sdf_context": sample.sdf_context,
        "sdf_ego_context": sample.sdf_ego_context,
        "drivable": sample.drivable,
    }
    for kind, array in images.items():
        path = _path(out_dir, sample.sample_id, kind)
        atomic_write(path, png_bytes(array, path))
    atomic_write(_path(out_dir, sample.sample_id, "graph"), pickle.dumps(sample.graph, protocol=4))


def _read_png(path: Path, shape: tuple[int, ...]) -> np.ndarray:
    if not path.exists():
        raise FileNotFoundError(f"{path}: missing sample file")
    flag = cv2.IMREAD_COLOR if len(shape) == 3 else cv2.IMREAD_GRAYSCALE
    array = cv2.imread(str(path), flag)
    if array is None:
        raise ValueError(f"{path}: not a readable PNG image")
    if array.shape != shape:
        raise ValueError(f"{path}: expected an image of shape {shape}, got {array.shape}")
    return cv2.cvtColor(array, cv2.COLOR_BGR2RGB) if len(shape) == 3 else array


def read_sample(sample_dir: str | os.PathLike, sample_id: str, with_masks: bool = True) -> Sample:
    """Read one sample; missing or malformed files raise an error naming the file. ``with_masks``:
    also read the SDF and drivable masks (False: blank masks, three PNG decodes fewer)."""
    d = Path(sample_dir)
    c = CONTEXT_SIZE
    rgb_context = _read_png(_path(d, sample_id, "rgb_context"), (c, c, 3))
    blank = np.zeros((c, c), dtype=np.uint8)
    graph_path = _path(d, sample_id, "graph")
    try:
        graph = load_graph_pickle(graph_path)
    except GraphFileError as exc:
        if not graph_path.exists():
            raise FileNotFoundError(f"{graph_path}: missing sample file") from exc
        raise
    return Sample(
        sample_id=sample_id,
        rgb_context=rgb_context,
        sdf_context=_read_png(_path(d, sample_id, "sdf_context"), (c, c)) if with_masks else blank,
        sdf_ego_context=_read_png(_path(d, sample_id, "sdf_ego_context"), (c, c)) if with_masks else blank,
        drivable=_read_png(_path(d, sample_id, "drivable"), (c, c)) if with_masks else blank,
        graph=graph,
    )


def list_samples(sample_dir: str | os.PathLike) -> list[str]:
    """Sorted ids of the complete samples in ``sample_dir``."""
    suffix = "-" + FILE_KINDS["graph"]
    d = Path(sample_dir)
    if not d.is_dir():
        raise FileNotFoundError(f"{d}: not a sample directory")
    return sorted(p.name[: -len(suffix)] for p in d.glob("*" + suffix) if not p.name.startswith("."))


def incomplete_samples(sample_dir: str | os.PathLike) -> list[str]:
    """Sorted ids with some of their files in ``sample_dir`` but no graph file (the completion
    marker): a copy cut short or a deleted graph; :func:`list_samples` does not list them."""
    d = Path(sample_dir)
    complete = set(list_samples(d))
    ids = set()
    for kind, name in FILE_KINDS.items():
        if kind != "graph":
            suffix = "-" + name
            ids.update(p.name[: -len(suffix)] for p in d.glob("*" + suffix) if not p.name.startswith("."))
    return sorted(ids - complete)


def write_annotations(out_dir: str | os.PathLike, graphs: dict[str, dict[str, nx.DiGraph]],
                      split: str = "eval") -> Path:
    """``graphs[city][sample_id]`` -> ``out_dir/annotations.pickle`` in the benchmark format."""
    path = Path(out_dir) / "annotations.pickle"
    save_benchmark_pickle({city: {split: dict(s)} for city, s in graphs.items()}, path)
    return path
