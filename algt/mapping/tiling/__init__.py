"""Big images in tiles: the plan (:mod:`.plan`), windowed reading (:mod:`.reader`), the stitch
(:mod:`.stitch`) and the tiled, resumable, distributed run (:mod:`.run`, :func:`map_tiled`)."""

from algt.mapping.tiling.plan import DEFAULT_OVERLAP, DEFAULT_TILE_SIZE, Tile, TilePlan, plan_tiles
from algt.mapping.tiling.reader import WindowedImage, model_size, open_windowed
from algt.mapping.tiling.run import AUTO_TILING_ABOVE_PX, TILES_DIR, TileDrivers, map_tiled, needs_tiling
from algt.mapping.tiling.stitch import JOIN_RADIUS, StitchStats, TileGraph, stitch_tiles

__all__ = ["DEFAULT_OVERLAP", "DEFAULT_TILE_SIZE", "Tile", "TilePlan", "plan_tiles", "WindowedImage", "model_size",
           "open_windowed", "AUTO_TILING_ABOVE_PX", "TILES_DIR", "TileDrivers", "map_tiled", "needs_tiling",
           "JOIN_RADIUS", "StitchStats", "TileGraph", "stitch_tiles"]
