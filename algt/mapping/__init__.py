"""Whole-image lane graphs: drive the successor predictor over an aerial image (``algt map``).

The pipeline (:mod:`.pipeline`: :func:`map_image`, :func:`map_array`, :func:`score_map`) reads
and resamples the image (:mod:`.io`), drives a :class:`ModelDriver` or :class:`OracleDriver`
over it (:mod:`.drive`, resumable), merges the predictions into one global graph (:mod:`.graph`;
or traces lanes along their evidence, :mod:`.field`, :mod:`.trace`) and writes the Full-LGP
pickle, GeoPackage / GeoJSON (:mod:`.geodata`), PNG overlay and JSON summary. Big images go in
tiles (:mod:`.tiling`); GT graphs of a tile come from :mod:`.gt`.
"""

from algt.mapping.drive import MapConfig, ModelDriver, OracleDriver
from algt.mapping.gt import gt_in_image_pixels
from algt.mapping.pipeline import OUTPUT_FILES, default_tile_id, map_array, map_config, map_image, score_map

__all__ = ["map_image", "map_array", "map_config", "score_map", "default_tile_id", "gt_in_image_pixels",
           "MapConfig", "ModelDriver", "OracleDriver", "OUTPUT_FILES"]
