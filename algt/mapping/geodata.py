"""Lane graphs as geodata that GIS tools and driving stacks read correctly.

Frames. Graphs come in *model pixels* (the image resampled to 0.15 m/px; x right, y down, a
pixel's centre at its integer coordinates). :func:`source_pixels` maps them back to the pixels
of the input image, :func:`crs_coordinates` on to the image's CRS when it is georeferenced.

Outputs (:func:`write_geodata`):

- a georeferenced image: ``graph.geojson`` per RFC 7946 (WGS84 longitude/latitude, reprojected
  from the image's CRS with ``rasterio.warp.transform``; one LineString per lane) and
  ``graph.gpkg`` (GeoPackage, in the image's own CRS; layers ``lanes``, ``edges``, ``nodes``);
- a plain image (PNG/JPEG, a TIFF without georeference): only ``graph.gpkg``, in the pixels of the
  input image declared as a local engineering frame (:func:`pixel_frame_wkt`: x right, y down,
  one unit = one pixel of ``gsd`` metres), never a place on Earth. No GeoJSON is written: RFC 7946
  coordinates are WGS84 by definition and GDAL reads every GeoJSON as EPSG:4326.

Lanes (:func:`lane_segments`): the edges merged along chains of nodes with one edge in and one
out, so one lane runs from a junction, start or end to the next; each lane knows the lanes that
end where it starts (predecessors) and those that start where it ends (successors).
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import networkx as nx
import numpy as np

from algt.fileio import atomic_write
from algt.mapping.io import MODEL_GSD

__all__ = ["Lane", "lane_segments", "source_pixels", "crs_coordinates", "lonlat", "coordinate_frame",
           "pixel_frame_wkt", "write_geojson", "write_geopackage", "write_geodata", "GEODATA_FILES"]

GEODATA_FILES = {"geojson": "graph.geojson", "geopackage": "graph.gpkg"}
SCORE_ATTRIBUTES = ("score", "support")  # node attributes averaged into a lane's mean_score


@dataclass
class Lane:
    """One lane segment between junctions.

    Attributes:
        id: index of the lane in :func:`lane_segments`' list.
        nodes: graph nodes along the lane, in driving order (a closed loop repeats its first).
        predecessors / successors: ids of the lanes ending where this one starts / starting
            where it ends.
        length_px: polyline length in the graph's pixels.
        mean_score: mean ``score`` (or ``support``) of its nodes, None where the nodes carry none.
    """

    id: int
    nodes: list
    predecessors: list[int]
    successors: list[int]
    length_px: float
    mean_score: float | None


def lane_segments(graph: nx.DiGraph) -> list[Lane]:
    """The lanes of a directed lane graph: every edge lies on exactly one lane.

    A lane starts at a node that is not a chain link (in-degree or out-degree other than 1) and
    follows successors through chain links to the next such node; a closed loop of chain links
    is one lane that starts and ends at its first node (in graph order).
    """
    def link(n) -> bool:
        return graph.in_degree(n) == 1 and graph.out_degree(n) == 1

    chains: list[list] = []
    used: set = set()
    starts = [n for n in graph.nodes if not link(n)]
    loops = [n for n in graph.nodes if link(n)]
    for n in starts + loops:
        for s in graph.successors(n):
            if (n, s) in used:
                continue
            chain = [n, s]
            used.add((n, s))
            while link(chain[-1]) and chain[-1] != n:
                u = chain[-1]
                v = next(iter(graph.successors(u)))
                used.add((u, v))
                chain.append(v)
            chains.append(chain)
    starting: dict = {}
    ending: dict = {}
    for i, chain in enumerate(chains):
        starting.setdefault(chain[0], []).append(i)
        ending.setdefault(chain[-1], []).append(i)
    lanes = []
    for i, chain in enumerate(chains):
        xy = np.array([graph.nodes[n]["pos"][:2] for n in chain], dtype=np.float64)
        scores = [s for s in (_node_score(graph, n) for n in chain) if s is not None]
        lanes.append(Lane(i, chain, list(ending.get(chain[0], [])), list(starting.get(chain[-1], [])),
                          float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()),
                          float(np.mean(scores)) if scores else None))
    return lanes


def _node_score(graph: nx.DiGraph, node) -> float | None:
    data = graph.nodes[node]
    return next((float(data[a]) for a in SCORE_ATTRIBUTES if a in data), None)


# ----------------------------------------------------------------------------- frames

def source_pixels(image, xy: np.ndarray) -> np.ndarray:
    """Model px ``(N, 2)`` -> pixels of the input image (the inverse of OpenCV's resize, per
    axis, with the sizes it resized to). ``image``: :class:`algt.mapping.io.AerialImage`."""
    (w, h), (mw, mh) = image.source_size, image.rgb.shape[1::-1]
    return (np.asarray(xy, dtype=np.float64).reshape(-1, 2) + 0.5) * np.array([w / mw, h / mh]) - 0.5


def crs_coordinates(image, xy: np.ndarray) -> np.ndarray:
    """Model px ``(N, 2)`` -> coordinates in the image's CRS (its affine maps pixel corners: a
    pixel's centre is at +0.5). Raises ValueError for an image without a georeference."""
    if image.transform is None:
        raise ValueError("the image has no georeference (no CRS coordinates)")
    a, b, c, d, e, f = image.transform
    corner = source_pixels(image, xy) + 0.5
    return np.column_stack([a * corner[:, 0] + b * corner[:, 1] + c, d * corner[:, 0] + e * corner[:, 1] + f])


def lonlat(image, xy: np.ndarray) -> np.ndarray:
    """Model px ``(N, 2)`` -> WGS84 ``(longitude, latitude)`` degrees (``rasterio.warp.transform``)."""
    from rasterio.warp import transform  # here: GDAL loads only for a georeferenced image

    crs_xy = crs_coordinates(image, xy)
    if not len(crs_xy):
        return crs_xy
    lon, lat = transform(image.crs, "EPSG:4326", crs_xy[:, 0].tolist(), crs_xy[:, 1].tolist())
    return np.column_stack([lon, lat])


def pixel_frame_wkt(gsd: float) -> str:
    """WKT2 of the input image's pixel grid as a local engineering frame (not on Earth): x right,
    y down, one unit = one pixel of ``gsd`` metres."""
    unit = f'LENGTHUNIT["image pixel",{gsd!r}]'
    return ('ENGCRS["algt image pixels (x right, y down)",EDATUM["input image"],CS[Cartesian,2],'
            f'AXIS["x (right)",east,ORDER[1],{unit}],AXIS["y (down)",south,ORDER[2],{unit}]]')


def coordinate_frame(image) -> dict:
    """What the coordinates of the outputs mean, for summaries and JSON outputs."""
    gsd = float(image.scale * MODEL_GSD)
    if image.transform is None:
        return {"kind": "image_pixels", "crs": None, "gsd_m_per_px": gsd,
                "description": "pixels of the input image (x right, y down, pixel centres at integers); "
                               "not georeferenced: no place on Earth"}
    return {"kind": "crs", "crs": image.crs, "transform": list(image.transform), "gsd_m_per_px": gsd,
            "description": f"graph.gpkg in the image's CRS {image.crs}; graph.geojson in WGS84 "
                           "longitude/latitude (RFC 7946); JSON pixel coordinates are pixels of the input image"}


# ----------------------------------------------------------------------------- writers

def _lane_properties(lane: Lane) -> dict:
    return {"id": lane.id, "predecessors": lane.predecessors, "successors": lane.successors,
            "length_m": round(lane.length_px * MODEL_GSD, 3),
            "mean_score": None if lane.mean_score is None else round(lane.mean_score, 6)}


def write_geojson(path: str | os.PathLike, graph: nx.DiGraph, image) -> None:
    """RFC 7946 GeoJSON of a georeferenced image's graph (model px): one LineString per lane in
    WGS84 longitude/latitude (7 decimals, about 1 cm), properties of :func:`_lane_properties`."""
    lanes = lane_segments(graph)
    nodes = list(graph.nodes)
    xy = np.array([graph.nodes[n]["pos"][:2] for n in nodes], dtype=np.float64).reshape(-1, 2)
    where = dict(zip(nodes, np.round(lonlat(image, xy), 7).tolist()))
    features = [{"type": "Feature", "geometry": {"type": "LineString", "coordinates": [where[n] for n in lane.nodes]},
                 "properties": _lane_properties(lane)} for lane in lanes]
    atomic_write(path, json.dumps({"type": "FeatureCollection", "features": features}))


def write_geopackage(path: str | os.PathLike, graph: nx.DiGraph, image) -> None:
    """GeoPackage (pyogrio/GDAL) of a graph in model px: layers ``lanes`` (as in the GeoJSON;
    predecessor and successor ids as JSON text), ``edges`` (``from``, ``to``, ``lane``) and
    ``nodes`` (``node``, ``score``), in the image's CRS, else in :func:`pixel_frame_wkt`."""
    import pyogrio.raw  # here: GDAL loads only when a GeoPackage is written ('algt predict' uses coordinate_frame)
    import shapely

    georeferenced = image.transform is not None
    crs = image.crs if georeferenced else pixel_frame_wkt(float(image.scale * MODEL_GSD))
    nodes = list(graph.nodes)
    xy = np.array([graph.nodes[n]["pos"][:2] for n in nodes], dtype=np.float64).reshape(-1, 2)
    out = crs_coordinates(image, xy) if georeferenced else source_pixels(image, xy)
    where = dict(zip(nodes, out))
    lanes = lane_segments(graph)
    lane_of = {(u, v): lane.id for lane in lanes for u, v in zip(lane.nodes[:-1], lane.nodes[1:])}
    index = {n: i for i, n in enumerate(nodes)}
    edges = list(graph.edges)
    props = [_lane_properties(lane) for lane in lanes]
    layers = {
        "lanes": ("LineString", [shapely.linestrings([where[n] for n in lane.nodes]) for lane in lanes], {
            "id": np.array([p["id"] for p in props], dtype=np.int64),
            "predecessors": np.array([json.dumps(p["predecessors"]) for p in props], dtype=object),
            "successors": np.array([json.dumps(p["successors"]) for p in props], dtype=object),
            "length_m": np.array([p["length_m"] for p in props], dtype=np.float64),
            "mean_score": np.array([np.nan if p["mean_score"] is None else p["mean_score"] for p in props]),
        }),
        "edges": ("LineString", [shapely.linestrings([where[u], where[v]]) for u, v in edges], {
            "from": np.array([index[u] for u, _ in edges], dtype=np.int64),
            "to": np.array([index[v] for _, v in edges], dtype=np.int64),
            "lane": np.array([lane_of[e] for e in edges], dtype=np.int64),
        }),
        "nodes": ("Point", [shapely.points(where[n]) for n in nodes], {
            "node": np.arange(len(nodes), dtype=np.int64),
            "score": np.array([np.nan if (s := _node_score(graph, n)) is None else s for n in nodes]),
        }),
    }
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")  # a killed writer's leftover: removed by remove_stale_temporaries
    tmp.unlink(missing_ok=True)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*(extension|non conformant).*")  # the temporary's name
            for name, (kind, geoms, fields) in layers.items():
                wkb = np.array(shapely.to_wkb(np.array(geoms, dtype=object)) if geoms else [], dtype=object)
                pyogrio.raw.write(tmp, wkb, list(fields.values()), list(fields), layer=name, driver="GPKG",
                                  geometry_type=kind, crs=crs, append=name != "lanes")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_geodata(out_dir: str | os.PathLike, graph: nx.DiGraph, image) -> dict:
    """Write the geodata of a graph in model px to ``out_dir`` (module docstring); returns
    ``{"files": {kind: name}, "coordinate_frame": coordinate_frame(image)}``."""
    out_dir = Path(out_dir)
    files = {"geopackage": GEODATA_FILES["geopackage"]}
    write_geopackage(out_dir / files["geopackage"], graph, image)
    if image.transform is not None:
        files["geojson"] = GEODATA_FILES["geojson"]
        write_geojson(out_dir / files["geojson"], graph, image)
    return {"files": files, "coordinate_frame": coordinate_frame(image)}
