"""Inputs and outputs of ``algt map``: the aerial image, the Full-LGP pickle, the overlay (the
geodata: :mod:`algt.mapping.geodata`)."""

from __future__ import annotations

import contextlib
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import cv2
import networkx as nx
import numpy as np
from PIL import Image, UnidentifiedImageError

from algt.fileio import atomic_write, png_bytes
from algt.graph.io import save_benchmark_pickle
from algt.mapping.overlay import draw_arrows, draw_legend, draw_scale_bar

__all__ = ["AerialImage", "load_aerial_image", "image_size", "read_rgb_image", "write_overlay", "write_full_lgp",
           "MODEL_GSD", "MAX_SOURCE_PIXELS", "MAX_MODEL_PIXELS"]

MODEL_GSD = 0.15  # metres per pixel of the model (and of the benchmark's graphs)
_GEOTIFF = (".tif", ".tiff")
#: The largest image read (pixels, width x height, from its header before any decoding: 2^30,
#: OpenCV's own default, 3.2 GB of RGB) ...
MAX_SOURCE_PIXELS = 2 ** 30
#: ... and the largest image mapped once resampled to 0.15 m/px (20000 x 20000 px, 3 x 3 km,
#: 1.2 GB of RGB), checked before resampling (docs/reliability.md).
MAX_MODEL_PIXELS = 20000 * 20000


def _check_pixels(path: Path, width: int, height: int, limit: int, what: str) -> None:
    if width * height > limit:
        raise ValueError(f"{path}: {what} {width}x{height} px ({width * height / 1e6:.0f} Mpx), more than "
                         f"algt takes ({limit / 1e6:.0f} Mpx): crop or downsample it first")


@contextlib.contextmanager
def _open_image(path: Path):
    """Pillow's lazy ``Image.open`` (header only) with :data:`MAX_SOURCE_PIXELS` checked; every
    failure, to the end of the block, a ValueError naming the file."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: image not found")
    limit, Image.MAX_IMAGE_PIXELS = Image.MAX_IMAGE_PIXELS, None  # our own cap instead, below
    try:
        with Image.open(path) as im:
            _check_pixels(path, im.width, im.height, MAX_SOURCE_PIXELS, "the image is")
            yield im
    except UnidentifiedImageError:
        raise ValueError(f"{path}: not a readable image (PNG, JPEG or TIFF)") from None
    except (OSError, SyntaxError, EOFError) as exc:  # truncated, broken stream, bad CRC
        raise ValueError(f"{path}: damaged image ({' '.join(str(exc).split())})") from None
    finally:
        Image.MAX_IMAGE_PIXELS = limit


def image_size(path: str | os.PathLike) -> tuple[int, int]:
    """``(width, height)`` of a PNG/JPEG from its header (nothing decoded), at most
    :data:`MAX_SOURCE_PIXELS`; ValueError naming the file otherwise."""
    with _open_image(Path(path)) as im:
        return im.width, im.height


def read_rgb_image(path: str | os.PathLike) -> np.ndarray:
    """A PNG/JPEG/... file (read with Pillow) -> ``(H, W, 3)`` uint8 RGB (an alpha channel is dropped).

    The size in the header is checked against :data:`MAX_SOURCE_PIXELS` before decoding, and
    the whole file is decoded: a truncated or corrupt file is an error, not grey rows.

    Raises:
        FileNotFoundError: no such file. ValueError (naming the file): not a readable image, a
        damaged one, too large, not 8-bit RGB.
    """
    path = Path(path)
    with _open_image(path) as im:
        raw_modes = [tile[3] for tile in getattr(im, "tile", None) or [] if len(tile) > 3]
        if im.mode in ("I;16", "I;16B", "I", "F") or any(";16" in str(m) for m in raw_modes):
            raise ValueError(f"{path}: expected 8-bit colour, got 16 bits or more per channel")
        if im.mode in ("1", "L", "LA", "La"):  # grey (with alpha)
            raise ValueError(f"{path}: expected an RGB image with 3 channels, got 1")
        im.load()  # decodes all of it: truncated and corrupt data raise here
        rgb = np.asarray(im.convert("RGB") if im.mode != "RGB" else im)
    return np.ascontiguousarray(rgb)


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
    import rasterio  # here: GDAL loads only for a TIFF
    from rasterio.errors import NotGeoreferencedWarning, RasterioIOError

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            with rasterio.open(path) as src:
                if src.count < 3:
                    raise ValueError(f"{path}: expected an RGB image with 3 bands, got {src.count}")
                _check_pixels(path, src.width, src.height, MAX_SOURCE_PIXELS, "the image is")
                rgb = np.moveaxis(src.read([1, 2, 3]), 0, -1)
                t, crs = src.transform, src.crs
    except RasterioIOError as exc:
        raise ValueError(f"{path}: not a readable image (PNG, JPEG or TIFF): {exc}") from exc
    return (rgb, *georeference(t, crs, path, gsd))


def georeference(t, crs, path, gsd: float | None):
    """``(transform, crs, gsd)`` of a raster's rasterio ``Affine`` ``t`` and ``CRS`` (None: not
    georeferenced, plain pixels): north-up with square pixels, the resolution from the transform
    in the CRS's linear unit unless ``gsd`` is given; a geographic CRS needs ``gsd``."""
    if crs is None:
        return None, None, gsd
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
    return (t.a, t.b, t.c, t.d, t.e, t.f), crs.to_string(), gsd


def load_aerial_image(path: str | os.PathLike, gsd: float | None = None) -> AerialImage:
    """Read an RGB aerial image and resample it to 0.15 m/px.

    PNG/JPEG are plain pixels: ``gsd`` (metres per pixel) says their resolution, default 0.15.
    A GeoTIFF (read with rasterio) takes its resolution and georeference from the file
    (``gsd`` overrides the resolution); a TIFF without a georeference is plain pixels.

    Raises:
        FileNotFoundError: no such file. ValueError: not a readable 8-bit RGB image, a damaged
        one, bad gsd, an image larger than :data:`MAX_SOURCE_PIXELS` or, resampled, than
        :data:`MAX_MODEL_PIXELS`, a GeoTIFF that is rotated, has non-square pixels or degrees
        without ``gsd``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: image not found")
    transform = crs = None
    if path.suffix.lower() in _GEOTIFF:
        rgb, transform, crs, gsd = _read_geotiff(path, gsd)
    else:
        rgb = read_rgb_image(path)
    if rgb.dtype != np.uint8:
        raise ValueError(f"{path}: expected 8-bit colour, got {rgb.dtype}")
    gsd = MODEL_GSD if gsd is None else float(gsd)
    if not (math.isfinite(gsd) and gsd > 0):
        raise ValueError(f"--gsd must be a positive number of metres per pixel, got {gsd}")
    h, w = rgb.shape[:2]
    scale = gsd / MODEL_GSD
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    _check_pixels(path, *size, MAX_MODEL_PIXELS, f"at {MODEL_GSD} m/px (from {gsd:g} m/px) the image is")
    if abs(scale - 1.0) > 1e-9:
        interpolation = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
        rgb = cv2.resize(rgb, size, interpolation=interpolation)
    return AerialImage(np.ascontiguousarray(rgb), scale, (w, h), transform, crs)


def write_overlay(path: str | os.PathLike, rgb: np.ndarray, graph: nx.DiGraph,
                  gt: nx.DiGraph | None = None, max_side: int = 2400) -> None:
    """The image (at most ``max_side`` px, darkened) with the graph: edges cyan with arrow heads
    (the driving direction), the GT in magenta below; a legend and a scale bar in metres.

    ``rgb`` is ``(H, W, 3)`` uint8 at 0.15 m/px and the graphs are in its pixels. The image is
    downscaled first, as uint8 (memory: the canvas, not a float copy of the image); geometry off
    the image (a far tile offset, a shifted GT, non-finite positions) is clipped away or skipped.
    """
    h, w = rgb.shape[:2]
    scale = min(1.0, max_side / max(h, w))
    if scale < 1.0:
        canvas = cv2.resize(rgb, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA)
    else:
        canvas = np.array(rgb, dtype=np.uint8, copy=True)
    canvas = cv2.convertScaleAbs(canvas, alpha=0.55)
    sx, sy = canvas.shape[1] / w, canvas.shape[0] / h  # the resize's own factors per axis

    def segments(g):
        for u, v in g.edges:
            p = np.asarray(g.nodes[u]["pos"][:2], dtype=np.float64)
            q = np.asarray(g.nodes[v]["pos"][:2], dtype=np.float64)
            yield (p + 0.5) * (sx, sy) - 0.5, (q + 0.5) * (sx, sy) - 0.5  # pixel centres, as cv2.resize maps them

    legend = [("prediction (arrow: driving direction)", (0, 255, 255), 1)]
    if gt is not None:
        draw_arrows(canvas, list(segments(gt)), (255, 0, 255), 3)
        legend.append(("ground truth", (255, 0, 255), 3))
    draw_arrows(canvas, list(segments(graph)), (0, 255, 255), 1)
    draw_legend(canvas, legend)
    draw_scale_bar(canvas, MODEL_GSD * w / canvas.shape[1])
    atomic_write(path, png_bytes(canvas, path))


def write_full_lgp(path: str | os.PathLike, graph: nx.DiGraph, city: str, split: str, tile: str) -> None:
    """The benchmark's Full-LGP submission ``{city: {split: {tile_id: DiGraph}}}``."""
    save_benchmark_pickle({city: {split: {tile: graph}}}, path)
