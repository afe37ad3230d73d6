"""Inputs and outputs of ``algt map``: the aerial image, the Full-LGP pickle, the overlay (the
geodata: :mod:`algt.mapping.geodata`)."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import networkx as nx
import numpy as np

from algt.fileio import atomic_write, png_bytes
from algt.graph.io import save_benchmark_pickle

__all__ = ["AerialImage", "load_aerial_image", "write_overlay", "write_full_lgp", "MODEL_GSD"]

MODEL_GSD = 0.15  # metres per pixel of the model (and of the benchmark's graphs)
_GEOTIFF = (".tif", ".tiff")


@dataclass
class AerialImage:
    """An aerial image resampled to the model's 0.15 m/px.

    Pixel coordinates (of graph nodes too) put ``(x, y)`` at the centre of the pixel in column x,
    row y, as OpenCV draws and resizes.

    Attributes:
        rgb: ``(H, W, 3)`` uint8 at 0.15 m/px.
        scale: model pixels per source pixel (``gsd / 0.15``).
        source_size: ``(width, height)`` of the source image in its own pixels.
        transform: affine (a, b, c, d, e, f) source pixel corner coordinates -> CRS coordinates
            (rasterio's convention: ``x = a * col + b * row + c``, ``y = d * col + e * row + f``),
            or None.
        crs: the CRS as a string (e.g. ``EPSG:32617``), or None.
    """

    rgb: np.ndarray
    scale: float
    source_size: tuple[int, int]
    transform: tuple | None = None
    crs: str | None = None


def _read_geotiff(path: Path, gsd: float | None):
    """``(rgb, transform, crs, gsd)`` of a (Geo)TIFF read with rasterio; a TIFF without a
    georeference gives ``transform = crs = None``. The resolution (metres per pixel) comes from
    the transform and the CRS's linear unit unless ``gsd`` is given."""
    import warnings

    import rasterio
    from rasterio.errors import NotGeoreferencedWarning, RasterioIOError

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            with rasterio.open(path) as src:
                if src.count < 3:
                    raise ValueError(f"{path}: expected an RGB image with 3 bands, got {src.count}")
                rgb = np.moveaxis(src.read([1, 2, 3]), 0, -1)
                t, crs = src.transform, src.crs
    except RasterioIOError as exc:
        raise ValueError(f"{path}: not a readable image (PNG, JPEG or TIFF): {exc}") from exc
    if crs is None:
        return rgb, None, None, gsd
    if t.b != 0 or t.d != 0:
        raise ValueError(f"{path}: rotated or sheared GeoTIFF (transform {tuple(t)[:6]}): "
                         "warp it north-up first (e.g. gdalwarp)")
    if not math.isclose(abs(t.a), abs(t.e), rel_tol=1e-6):
        raise ValueError(f"{path}: pixels are not square ({abs(t.a)} x {abs(t.e)} CRS units): "
                         "resample it to square pixels first")
    if gsd is None:
        if crs.is_geographic:
            raise ValueError(f"{path}: the CRS {crs} is geographic (degrees): give the resolution "
                             "with --gsd, or reproject to a metric CRS")
        unit, to_metres = crs.linear_units_factor
        gsd = float(abs(t.a) * to_metres)
    return rgb, (t.a, t.b, t.c, t.d, t.e, t.f), crs.to_string(), gsd


def load_aerial_image(path: str | os.PathLike, gsd: float | None = None) -> AerialImage:
    """Read an RGB aerial image and resample it to 0.15 m/px.

    PNG/JPEG are plain pixels: ``gsd`` (metres per pixel) says their resolution, default 0.15.
    A GeoTIFF (read with rasterio) takes its resolution and georeference from the file
    (``gsd`` overrides the resolution); a TIFF without a georeference is plain pixels.

    Raises:
        FileNotFoundError: no such file. ValueError: not a readable 8-bit RGB image, bad gsd, a
        GeoTIFF that is rotated, has non-square pixels or degrees without ``gsd``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: image not found")
    transform = crs = None
    if path.suffix.lower() in _GEOTIFF:
        rgb, transform, crs, gsd = _read_geotiff(path, gsd)
    else:
        raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if raw is None:
            raise ValueError(f"{path}: not a readable image (PNG, JPEG or TIFF)")
        if raw.ndim != 3 or raw.shape[2] not in (3, 4):
            channels = 1 if raw.ndim == 2 else raw.shape[2]
            raise ValueError(f"{path}: expected an RGB image with 3 channels, got {channels}")
        rgb = cv2.cvtColor(raw[..., :3], cv2.COLOR_BGR2RGB)
    if rgb.dtype != np.uint8:
        raise ValueError(f"{path}: expected 8-bit colour, got {rgb.dtype}")
    gsd = MODEL_GSD if gsd is None else float(gsd)
    if not (math.isfinite(gsd) and gsd > 0):
        raise ValueError(f"--gsd must be a positive number of metres per pixel, got {gsd}")
    h, w = rgb.shape[:2]
    scale = gsd / MODEL_GSD
    if abs(scale - 1.0) > 1e-9:
        size = (max(1, round(w * scale)), max(1, round(h * scale)))
        interpolation = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
        rgb = cv2.resize(rgb, size, interpolation=interpolation)
    return AerialImage(np.ascontiguousarray(rgb), scale, (w, h), transform, crs)


def write_overlay(path: str | os.PathLike, rgb: np.ndarray, graph: nx.DiGraph,
                  gt: nx.DiGraph | None = None, max_side: int = 2400) -> None:
    """The image (darkened) with the graph: edges cyan with arrow heads; GT in magenta below."""
    canvas = (rgb.astype(np.float32) * 0.55).astype(np.uint8)
    scale = min(1.0, max_side / max(canvas.shape[:2]))
    if scale < 1.0:
        canvas = cv2.resize(canvas, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)

    def draw(g, colour, thickness):
        for u, v in g.edges:
            p = np.asarray(g.nodes[u]["pos"][:2]) * scale
            q = np.asarray(g.nodes[v]["pos"][:2]) * scale
            cv2.arrowedLine(canvas, tuple(int(round(c)) for c in p), tuple(int(round(c)) for c in q), colour,
                            thickness, cv2.LINE_AA, tipLength=0.3)

    if gt is not None:
        draw(gt, (255, 0, 255), 3)
    draw(graph, (0, 255, 255), 1)
    atomic_write(path, png_bytes(canvas, path))


def write_full_lgp(path: str | os.PathLike, graph: nx.DiGraph, city: str, split: str, tile: str) -> None:
    """The benchmark's Full-LGP submission ``{city: {split: {tile_id: DiGraph}}}``."""
    save_benchmark_pickle({city: {split: {tile: graph}}}, path)
