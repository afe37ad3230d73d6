"""Geodata of lane graphs (``algt.mapping.geodata``): lanes merged between junctions, and files
that GDAL (through pyogrio) reads back at the right place on Earth, or in a declared pixel frame."""

import json
import math

import networkx as nx
import numpy as np
import pytest
import shapely

from algt.mapping.geodata import lane_segments, write_geodata
from algt.mapping.io import AerialImage, load_aerial_image

pyogrio_raw = pytest.importorskip("pyogrio.raw")

WGS84_A, WGS84_F = 6378137.0, 1 / 298.257223563
UTM_K0 = 0.9996


def _graph(positions: dict, edges: list, **node_attrs) -> nx.DiGraph:
    g = nx.DiGraph()
    for n, p in positions.items():
        g.add_node(n, pos=np.array(p, dtype=np.float64), **{k: v[n] for k, v in node_attrs.items() if n in v})
    g.add_edges_from(edges)
    return g


def test_lanes_are_merged_between_junctions_with_their_neighbours():
    """0-1-2 splits at 2 into 2-3-4-7 and 2-5-6-7, which merge at 7 into 7-8; 10-11-12 is a loop."""
    pos = {0: (0, 0), 1: (0, -10), 2: (0, -20), 3: (-10, -30), 4: (-10, -40), 5: (10, -30), 6: (10, -40),
           7: (0, -50), 8: (0, -60), 10: (100, 0), 11: (110, 0), 12: (105, 10)}
    edges = [(0, 1), (1, 2), (2, 3), (3, 4), (4, 7), (2, 5), (5, 6), (6, 7), (7, 8), (10, 11), (11, 12), (12, 10)]
    g = _graph(pos, edges, score={0: 0.9, 1: 0.8, 2: 0.7})
    lanes = lane_segments(g)
    by_nodes = {tuple(lane.nodes): lane for lane in lanes}
    assert set(by_nodes) == {(0, 1, 2), (2, 3, 4, 7), (2, 5, 6, 7), (7, 8), (10, 11, 12, 10)}
    assert sorted(e for lane in lanes for e in zip(lane.nodes[:-1], lane.nodes[1:])) == sorted(edges)
    ids = {nodes: lane.id for nodes, lane in by_nodes.items()}
    trunk, left, right, out, loop = (by_nodes[k] for k in [(0, 1, 2), (2, 3, 4, 7), (2, 5, 6, 7), (7, 8),
                                                            (10, 11, 12, 10)])
    assert sorted(trunk.successors) == sorted([ids[(2, 3, 4, 7)], ids[(2, 5, 6, 7)]]) and trunk.predecessors == []
    assert left.predecessors == [trunk.id] and left.successors == [out.id]
    assert sorted(out.predecessors) == sorted([left.id, right.id]) and out.successors == []
    assert loop.successors == loop.predecessors == [loop.id]
    assert left.length_px == pytest.approx(math.hypot(10, 10) + 10 + math.hypot(10, 10))
    assert trunk.mean_score == pytest.approx(0.8) and out.mean_score is None


def _utm_northing(lat_deg: float) -> float:
    """Northing (m) of a point on the central meridian of a northern UTM zone: k0 times the
    meridian arc (Snyder, Map Projections, eq. 3-21), independent of GDAL/PROJ."""
    e2 = WGS84_F * (2 - WGS84_F)
    phi = math.radians(lat_deg)
    m = WGS84_A * ((1 - e2 / 4 - 3 * e2 ** 2 / 64 - 5 * e2 ** 3 / 256) * phi
                   - (3 * e2 / 8 + 3 * e2 ** 2 / 32 + 45 * e2 ** 3 / 1024) * math.sin(2 * phi)
                   + (15 * e2 ** 2 / 256 + 45 * e2 ** 3 / 1024) * math.sin(4 * phi)
                   - 35 * e2 ** 3 / 3072 * math.sin(6 * phi))
    return UTM_K0 * m


def _geotiff(path, width, height, transform, crs):
    import rasterio

    with rasterio.open(path, "w", driver="GTiff", width=width, height=height, count=3, dtype="uint8",
                       crs=crs, transform=transform) as dst:
        dst.write(np.full((3, height, width), 90, np.uint8))


def _read(path, layer=None):
    """GDAL's view of a layer: (CRS, shapely geometries, {field: values})."""
    meta, _, wkb, values = pyogrio_raw.read(path, layer=layer)
    return meta["crs"], shapely.from_wkb(wkb), dict(zip(meta["fields"], values))


@pytest.mark.parametrize("gsd", [0.15, 0.3])  # as is, and resampled to the model's 0.15 m/px
def test_georeferenced_outputs_read_back_at_the_right_place(tmp_path, gsd):
    """A GeoTIFF in EPSG:32610 (UTM 10N) whose pixel centre (col 10, row 20) lies on the zone's
    central meridian (123 W) at 37.5 N: a graph node on that pixel must read back from the
    GeoJSON at (-123, 37.5) and from the GeoPackage at its UTM coordinates."""
    from rasterio.transform import from_origin

    northing = _utm_northing(37.5)
    x0, y0 = 500000.0 - gsd * 10.5, northing + gsd * 20.5  # the corner of pixel (0, 0)
    _geotiff(tmp_path / "area.tif", 40, 30, from_origin(x0, y0, gsd, gsd), "EPSG:32610")
    image = load_aerial_image(tmp_path / "area.tif")
    s = gsd / 0.15  # model px per source px
    node = lambda col, row: ((col + 0.5) * s - 0.5, (row + 0.5) * s - 0.5)  # noqa: E731 (source px -> model px)
    g = _graph({0: node(10, 20), 1: node(10, 0), 2: node(30, 0)}, [(0, 1), (1, 2)])
    written = write_geodata(tmp_path, g, image)
    assert written["files"] == {"geopackage": "graph.gpkg", "geojson": "graph.geojson"}
    assert written["coordinate_frame"]["crs"] == "EPSG:32610"

    crs, lines, fields = _read(tmp_path / "graph.geojson")
    assert crs == "EPSG:4326" and len(lines) == 1  # one lane: 0 -> 1 -> 2 has no junction
    lon_lat = shapely.get_coordinates(lines[0])
    # 20 px north along the meridian: 20 gsd metres over the meridian's radius of curvature
    e2 = WGS84_F * (2 - WGS84_F)
    rho = WGS84_A * (1 - e2) / (1 - e2 * math.sin(math.radians(37.5)) ** 2) ** 1.5
    north = 37.5 + math.degrees(20 * gsd / (UTM_K0 * rho))
    np.testing.assert_allclose(lon_lat[:2], [[-123.0, 37.5], [-123.0, north]], rtol=0, atol=2e-7)
    assert lon_lat[2, 0] > -123.0 and lon_lat[2, 1] == pytest.approx(north, abs=1e-6)  # 20 px east
    assert fields["length_m"][0] == pytest.approx(40 * gsd, abs=1e-3)
    assert "crs" not in json.loads((tmp_path / "graph.geojson").read_text())  # RFC 7946: WGS84 only

    crs, lanes, fields = _read(tmp_path / "graph.gpkg", "lanes")
    assert crs == "EPSG:32610"
    np.testing.assert_allclose(shapely.get_coordinates(lanes[0]),
                               [[500000.0, northing], [500000.0, northing + 20 * gsd], [500000.0 + 20 * gsd,
                                                                                          northing + 20 * gsd]],
                               rtol=0, atol=1e-6)
    assert json.loads(fields["successors"][0]) == [] and fields["id"][0] == 0
    _, edges, fields = _read(tmp_path / "graph.gpkg", "edges")
    assert len(edges) == 2 and list(fields["from"]) == [0, 1] and list(fields["lane"]) == [0, 0]
    _, points, _ = _read(tmp_path / "graph.gpkg", "nodes")
    assert len(points) == 3


def test_plain_image_outputs_are_pixels_in_a_declared_local_frame(tmp_path):
    """No place on Earth for a PNG: no GeoJSON (RFC 7946 means WGS84), a GeoPackage in the input
    image's pixels whose CRS GDAL reads as a local frame, not EPSG:4326."""
    image = AerialImage(np.zeros((200, 200, 3), np.uint8), scale=2.0, source_size=(100, 100))  # 0.3 m/px
    g = _graph({0: (19.5, 39.5), 1: (59.5, 39.5), 2: (99.5, 39.5), 3: (59.5, 79.5)}, [(0, 1), (1, 2), (1, 3)])
    written = write_geodata(tmp_path, g, image)
    assert written["files"] == {"geopackage": "graph.gpkg"} and not (tmp_path / "graph.geojson").exists()
    assert written["coordinate_frame"]["kind"] == "image_pixels" and written["coordinate_frame"]["crs"] is None
    crs, lanes, fields = _read(tmp_path / "graph.gpkg", "lanes")
    assert "EPSG" not in crs and "image pixel" in crs and "0.3" in crs
    coords = sorted(map(tuple, np.round(shapely.get_coordinates(lanes), 6)))
    # model px -> source px: (x + 0.5) / 2 - 0.5, pixel centres
    assert coords == sorted([(9.5, 19.5), (29.5, 19.5), (29.5, 19.5), (49.5, 19.5), (29.5, 19.5), (29.5, 39.5)])
    trunk = [i for i, line in enumerate(lanes) if shapely.get_coordinates(line)[0][0] == 9.5][0]
    assert sorted(json.loads(fields["successors"][trunk])) == sorted(set(fields["id"]) - {fields["id"][trunk]})
    assert fields["length_m"][trunk] == pytest.approx(40 * 0.15)


def test_empty_graph_writes_empty_layers(tmp_path):
    image = AerialImage(np.zeros((64, 64, 3), np.uint8), scale=1.0, source_size=(64, 64))
    write_geodata(tmp_path, nx.DiGraph(), image)
    for layer in ("lanes", "edges", "nodes"):
        assert len(_read(tmp_path / "graph.gpkg", layer)[1]) == 0
