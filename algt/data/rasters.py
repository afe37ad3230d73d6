"""Whole-city rasters with bounded memory: a city PNG decoded once, streaming, into an
uncompressed ``.npy`` cache on disk (:func:`png_to_npy`, :func:`cached_raster`), and windows read
from it row by row (:class:`DiskRaster`), so no process ever holds a whole city image.
"""

from __future__ import annotations

import hashlib
import mmap
import os
from pathlib import Path
from typing import Callable

import numpy as np

from algt.fileio import make_directory

__all__ = ["png_to_npy", "cached_raster", "DiskRaster"]

_RELEASE_EVERY = 4  # decoder calls between releases of written cache pages (bounds the RSS)
_DECODE_BLOCK = 1 << 16  # compressed bytes per decoder call: at most ~64 MB of pixels (zlib <= 1032:1)


def png_to_npy(png_path: str | os.PathLike, npy_path: str | os.PathLike,
               on_progress: Callable[[int, int], None] | None = None) -> Path:
    """Decode a (huge) PNG into an uncompressed ``.npy`` file without holding it in memory.

    Pillow decodes the PNG straight into a memory-mapped view of the ``.npy`` file (its
    in-memory layout: ``(H, W)`` uint8 for L images, ``(H, W, 4)`` for RGB/RGBA, the fourth
    channel being padding or alpha). Written pages are released from this process every few
    decoder calls, so the resident set stays at tens of MB whatever the image size.
    ``on_progress(done, total)`` gets compressed bytes read. The file appears atomically.
    Raises FileNotFoundError / ValueError naming ``png_path``.
    """
    from PIL import Image

    png_path, npy_path = Path(png_path), Path(npy_path)
    if not png_path.is_file():
        raise FileNotFoundError(f"{png_path}: missing image file")
    limit, Image.MAX_IMAGE_PIXELS = Image.MAX_IMAGE_PIXELS, None  # city images are legitimately huge
    try:
        try:
            im = Image.open(png_path)
        except Exception as exc:
            raise ValueError(f"{png_path}: not a readable image ({type(exc).__name__}: {exc})") from exc
    finally:
        Image.MAX_IMAGE_PIXELS = limit
    with im:
        if im.format != "PNG":
            raise ValueError(f"{png_path}: expected a PNG image, got {im.format}")
        mode = {"1": "L", "L": "L", "RGB": "RGB", "RGBA": "RGBA"}.get(im.mode)
        if mode is None:
            raise ValueError(f"{png_path}: unsupported PNG mode {im.mode!r} (need L, 1, RGB or RGBA)")
        width, height = im.size
        channels = 1 if mode == "L" else 4
        shape = (height, width) if channels == 1 else (height, width, channels)
        make_directory(npy_path.parent)
        tmp = npy_path.with_name(f".{npy_path.name}.{os.getpid()}.tmp")
        try:
            header = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.uint8, shape=shape)
            offset = header.offset
            del header
            error = _decode_into(im, tmp, offset, channels, on_progress)
            if error is not None:
                raise ValueError(f"{png_path}: corrupt or truncated PNG ({error})")
            os.replace(tmp, npy_path)
        finally:
            if tmp.exists():
                tmp.unlink()
    return npy_path


def _decode_into(im, npy_path: Path, offset: int, channels: int,
                 on_progress: Callable[[int, int], None] | None) -> str | None:
    """Decode the opened PNG ``im`` into the ``.npy`` file at ``offset``; the error text or None."""
    from PIL import Image

    width, height = im.size
    total = max(os.path.getsize(im.filename), 1)
    error = None
    with open(npy_path, "r+b") as fh:
        buf = mmap.mmap(fh.fileno(), 0)
        core_mode = "L" if im.mode == "1" else im.mode  # Pillow keeps "1" pixels as 0/255 bytes
        target = Image.core.map_buffer(buf, (width, height), "raw", offset, (core_mode, width * channels, 1))
        im.im = target  # ImageFile.load decodes into an existing image of the right mode and size
        read_block, done, calls = im.load_read, 0, 0

        def load_read(n: int) -> bytes:
            nonlocal done, calls
            calls += 1
            if calls % _RELEASE_EVERY == 0:
                buf.madvise(mmap.MADV_DONTNEED)  # shared file pages: the data stays in the file
            data = read_block(n)
            done += len(data)
            if on_progress is not None:
                on_progress(min(done, total), total)
            return data

        im.load_read = load_read
        im.decodermaxblock = _DECODE_BLOCK
        try:
            im.load()
        except Exception as exc:  # Pillow raises OSError, SyntaxError, zlib.error, ...
            error = f"{type(exc).__name__}: {exc}"
        finally:
            im.im = None
            del target, load_read
        if error is None:
            buf.flush()
        try:
            buf.close()
        except BufferError:  # a failed decoder may still reference it; unmapped when collected
            pass
    return error


def cached_raster(png_path: str | os.PathLike, cache_dir: str | os.PathLike,
                  on_progress: Callable[[int, int], None] | None = None) -> Path:
    """The ``.npy`` cache of ``png_path`` under ``cache_dir``, converting it on first use.

    The cache name carries a digest of the source path, size and modification time, so a changed
    source image is converted again.
    """
    png_path = Path(png_path)
    try:
        st = png_path.stat()
    except FileNotFoundError:
        raise FileNotFoundError(f"{png_path}: missing image file") from None
    key = f"{png_path.resolve()}|{st.st_size}|{st.st_mtime_ns}".encode()
    npy = Path(cache_dir) / f"{png_path.stem}-{hashlib.sha1(key).hexdigest()[:12]}.npy"
    if not npy.exists():
        png_to_npy(png_path, npy, on_progress)
    return npy


class DiskRaster:
    """Read-only windows of an uncompressed ``.npy`` image, read row by row with ``os.pread``.

    Nothing stays mapped, so reading many windows never grows the resident set (a memory map
    would keep every touched page resident). ``shape`` is ``(H, W)`` or ``(H, W, C)`` pixels.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        with open(self.path, "rb") as fh:
            try:
                version = np.lib.format.read_magic(fh)
                reader = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                          else np.lib.format.read_array_header_2_0)
                shape, fortran, dtype = reader(fh)
            except ValueError as exc:
                raise ValueError(f"{self.path}: not a .npy image cache ({exc})") from exc
            self.offset = fh.tell()
        if fortran or dtype != np.uint8 or len(shape) not in (2, 3):
            raise ValueError(f"{self.path}: expected a C-ordered uint8 (H, W[, C]) array")
        self.shape = tuple(shape)
        self.channels = 1 if len(shape) == 2 else shape[2]
        self._fd: int | None = None

    def __del__(self):
        if getattr(self, "_fd", None) is not None:
            os.close(self._fd)

    def window(self, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        """Pixels ``[y0:y1, x0:x1]``, zero outside the image: (y1-y0, x1-x0[, C]) uint8."""
        if self._fd is None:
            self._fd = os.open(self.path, os.O_RDONLY)
        h, w = self.shape[:2]
        c = self.channels
        out = np.zeros((y1 - y0, x1 - x0, c), dtype=np.uint8)
        sx0, sy0, sx1, sy1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if sx1 > sx0 and sy1 > sy0:
            nbytes = (sx1 - sx0) * c
            for y in range(sy0, sy1):
                data = os.pread(self._fd, nbytes, self.offset + (y * w + sx0) * c)
                if len(data) != nbytes:
                    raise ValueError(f"{self.path}: truncated image cache (delete it to rebuild)")
                out[y - y0, sx0 - x0:sx1 - x0] = np.frombuffer(data, np.uint8).reshape(-1, c)
        return out if len(self.shape) == 3 else out[..., 0]

    def rgb_reader(self):
        """A WindowReader giving (h, w, 3) RGB (a grey image is replicated)."""
        def read(x0, y0, x1, y1):
            win = self.window(x0, y0, x1, y1)
            return np.repeat(win[..., None], 3, axis=2) if win.ndim == 2 else win[..., :3]
        return read

    def gray_reader(self):
        """A WindowReader giving (h, w) uint8 (the first channel of a colour image)."""
        def read(x0, y0, x1, y1):
            win = self.window(x0, y0, x1, y1)
            return win if win.ndim == 2 else np.ascontiguousarray(win[..., 0])
        return read


# ----------------------------------------------------------------------------- walks
