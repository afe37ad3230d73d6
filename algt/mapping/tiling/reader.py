"""Reading a big aerial image by windows, resampled to the model's 0.15 m/px.

A (Geo)TIFF or any other raster GDAL reads is opened with rasterio and only the window asked for
is read (:meth:`WindowedImage.read`), so memory is bounded by the window, not the image. A
PNG/JPEG (small enough to decode whole) is loaded once with
:func:`algt.mapping.io.load_aerial_image` and cut. Both give model pixels with the geometry of
:class:`algt.mapping.io.AerialImage`: model pixel ``(x, y)`` is source pixel
``((x + 0.5) * w / W - 0.5, (y + 0.5) * h / H - 0.5)`` for a ``w x h`` source and ``W x H`` model size.
"""

from __future__ import annotations

import math
import os
import warnings
from pathlib import Path

import cv2
import numpy as np

from algt.mapping.io import MODEL_GSD, AerialImage, georeference, image_size, load_aerial_image

__all__ = ["WindowedImage", "open_windowed", "model_size"]

_RASTERIO_SUFFIXES = (".tif", ".tiff", ".vrt", ".jp2", ".img")
#: GDAL's block cache (MB). Its default, 5 % of the RAM, fills with every block read and so grows
#: with the image; one tile row of blocks is all a windowed read reuses.
GDAL_CACHE_MB = 64


def _checked_gsd(gsd: float | None, path: Path) -> float:
    gsd = MODEL_GSD if gsd is None else float(gsd)
    if not (math.isfinite(gsd) and gsd > 0):
        raise ValueError(f"--gsd must be a positive number of metres per pixel, got {gsd}")
    return gsd


def _georeference(src, path: Path, gsd: float | None):
    """``(transform, crs, gsd)`` of an open rasterio dataset, checked as a whole image is."""
    return georeference(src.transform, src.crs, path, gsd)


class WindowedImage:
    """An aerial image read by windows of model pixels (0.15 m/px).

    Attributes:
        width, height: model size in px (``round(source side * gsd / 0.15)``).
        info: an :class:`AerialImage` describing the image (scale, source size, georeference)
            whose ``rgb`` is a zero-byte ``(height, width, 3)`` view: what the geodata writers
            need, without the pixels.
    """

    def __init__(self, path: str | os.PathLike, gsd: float | None = None):
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.path}: image not found")
        self._src = self._array = self._env = None
        transform = crs = None
        if self.path.suffix.lower() in _RASTERIO_SUFFIXES:
            import rasterio  # here: GDAL loads only for a TIFF
            from rasterio.errors import NotGeoreferencedWarning, RasterioIOError

            self._env = rasterio.Env(GDAL_CACHEMAX=GDAL_CACHE_MB).__enter__()
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", NotGeoreferencedWarning)
                    self._src = rasterio.open(self.path)
            except RasterioIOError as exc:
                self.close()
                raise ValueError(f"{self.path}: not a readable image (PNG, JPEG or TIFF): {exc}") from exc
            except BaseException:
                self.close()
                raise
            if self._src.count < 3:
                raise ValueError(f"{self.path}: expected an RGB image with 3 bands, got {self._src.count}")
            if self._src.dtypes[0] != "uint8":
                raise ValueError(f"{self.path}: expected 8-bit colour, got {self._src.dtypes[0]}")
            transform, crs, gsd = _georeference(self._src, self.path, gsd)
            gsd = _checked_gsd(gsd, self.path)
            w, h = self._src.width, self._src.height
            scale = gsd / MODEL_GSD
            self.width, self.height = (w, h) if abs(scale - 1) <= 1e-9 else \
                (max(1, round(w * scale)), max(1, round(h * scale)))
        else:
            image = load_aerial_image(self.path, gsd)
            self._array = image.rgb
            transform, crs, scale, (w, h) = image.transform, image.crs, image.scale, image.source_size
            self.height, self.width = self._array.shape[:2]
        empty = np.broadcast_to(np.zeros((1, 1, 3), dtype=np.uint8), (self.height, self.width, 3))
        self.info = AerialImage(empty, scale, (w, h), transform, crs)

    def read(self, box: tuple[int, int, int, int]) -> np.ndarray:
        """The ``(y1 - y0, x1 - x0, 3)`` uint8 RGB of the model-px box ``(x0, y0, x1, y1)``
        (inside the image)."""
        x0, y0, x1, y1 = (int(v) for v in box)
        if not (0 <= x0 < x1 <= self.width and 0 <= y0 < y1 <= self.height):
            raise ValueError(f"window {box} is not inside the {self.width} x {self.height} px image")
        if self._array is not None:
            return np.ascontiguousarray(self._array[y0:y1, x0:x1])
        from rasterio.enums import Resampling  # here: only a TIFF is read by rasterio
        from rasterio.windows import Window

        (w, h), (mw, mh) = self.info.source_size, (self.width, self.height)
        if (w, h) == (mw, mh):
            data = self._src.read([1, 2, 3], window=Window(x0, y0, x1 - x0, y1 - y0))
        else:  # a fractional source window, resampled by GDAL to exactly the model box
            sx, sy = w / mw, h / mh
            window = Window(x0 * sx, y0 * sy, (x1 - x0) * sx, (y1 - y0) * sy)
            resampling = Resampling.average if sx > 1 else Resampling.bilinear
            data = self._src.read([1, 2, 3], window=window, out_shape=(3, y1 - y0, x1 - x0),
                                  resampling=resampling)
        return np.ascontiguousarray(np.moveaxis(data, 0, -1))

    def thumbnail(self, max_side: int, strip_bytes: int = 64 * 2 ** 20) -> tuple[np.ndarray, float]:
        """The whole image at most ``max_side`` px on its longer side and its scale (thumbnail px
        per model px). Read in strips of at most ``strip_bytes`` of source pixels: GDAL resamples
        a decimated read from a buffer of the whole source window, so one read of the whole
        image would hold all of it."""
        scale = min(1.0, max_side / max(self.width, self.height))
        size = (max(1, round(self.width * scale)), max(1, round(self.height * scale)))
        if self._array is not None:
            return cv2.resize(self._array, size, interpolation=cv2.INTER_AREA), scale
        from rasterio.enums import Resampling  # here: only a TIFF is read by rasterio
        from rasterio.windows import Window

        (w, h), out = self.info.source_size, np.zeros((size[1], size[0], 3), dtype=np.uint8)
        rows_per_strip = max(1, int(strip_bytes / (3 * w) * size[1] / h))  # thumbnail rows
        for r0 in range(0, size[1], rows_per_strip):
            r1 = min(r0 + rows_per_strip, size[1])
            window = Window(0, r0 * h / size[1], w, (r1 - r0) * h / size[1])
            strip = self._src.read([1, 2, 3], window=window, out_shape=(3, r1 - r0, size[0]),
                                   resampling=Resampling.average)
            out[r0:r1] = np.moveaxis(strip, 0, -1)
        return out, scale

    def close(self) -> None:
        if self._src is not None:
            self._src.close()
            self._src = None
        if self._env is not None:
            self._env.__exit__(None, None, None)
            self._env = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def open_windowed(path: str | os.PathLike, gsd: float | None = None) -> WindowedImage:
    """Open ``path`` for windowed reading (raises FileNotFoundError / ValueError naming it)."""
    return WindowedImage(path, gsd)


def model_size(path: str | os.PathLike, gsd: float | None = None) -> tuple[int, int]:
    """``(width, height)`` of the image in model px, without decoding its pixels (the header of a
    raster GDAL reads, of a PNG/JPEG with Pillow). Raises FileNotFoundError / ValueError."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: image not found")
    if path.suffix.lower() in _RASTERIO_SUFFIXES:
        with WindowedImage(path, gsd) as image:
            return image.width, image.height
    w, h = image_size(path)  # the header, capped at MAX_SOURCE_PIXELS
    scale = _checked_gsd(gsd, path) / MODEL_GSD
    return (w, h) if abs(scale - 1) <= 1e-9 else (max(1, round(w * scale)), max(1, round(h * scale)))
