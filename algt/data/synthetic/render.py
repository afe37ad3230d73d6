"""Paint a :class:`~algt.data.synthetic.world.World` as an aerial image (world px, RGB uint8).

Layers, bottom to top: ground (grass / soil), sidewalks, verges and driveways, road and parking
asphalt with patches and kerbs, lane markings with wear (dashed lane lines, edge lines, yellow
centre lines, pocket lines, stop lines, crosswalks, arrows, parking stalls), cars, building and
car shadows, roofs, tree and utility-pole shadows (bluish), tree canopies; then tint, haze, blur
and sensor noise. Lane markings are drawn from the same road geometry as the
lane graph, so the graph lies exactly between them.

Realism levers (:data:`LEVERS`, each on or off per call; drawn from their own generator
``lever_rng``, so a world with a lever off is byte-identical to one rendered without it, and the
samples cut from it keep their poses when one is switched on):

* ``canopy``: mature street trees whose crowns (radius 18-45 px, 2.7-6.8 m) close over the lanes,
  a per-world leafiness (0.6-2.2x the style's street trees), crowns of clumped leaves with dark
  gaps and a per-crown colour (dark / olive / yellow-green), as the real Austin and Palo Alto crops;
* ``camera``: the aerial camera of the real crops: per-world colour cast (gain per channel),
  desaturation, contrast and gamma, bluish haze, blur sigma 0.6-1.6 px and JPEG compression
  (quality 35-85).

:func:`render_world` fills ``record`` (if given) with what each lever drew, for
:mod:`algt.data.synthetic.stats`.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from algt.data.extract import SDF_LINE_PX
from algt.data.synthetic.styles import Style
from algt.data.synthetic.world import World, _cut, _normals
from algt.graph.curves import arc_length

SHIFT = 4  # sub-pixel bits for cv2 drawing
GROUND, SIDEWALK, VERGE, ROAD, PARKING, ISLAND = range(6)
LEVERS = ("canopy", "camera")  # the realism levers (module docstring)
DEFAULT_LEVERS: tuple[str, ...] = ()  # the levers the generator uses unless told otherwise
DEFAULT_LEVER_SHARE = 1.0  # the share of a world's samples cut from its lever rendering
CANOPY_COLOURS = np.array([(30, 46, 34), (74, 78, 44), (62, 84, 40)], np.float32)  # dark, olive, yellow-green
CAR_COLOURS = np.array([(235, 235, 235), (25, 25, 28), (120, 122, 126), (175, 178, 182), (150, 30, 30),
                        (35, 55, 110), (200, 200, 205), (70, 70, 75)], dtype=np.float32)


def _fix(points: np.ndarray) -> np.ndarray:
    """Float px -> int32 coordinates with SHIFT fractional bits, shape (K, 1, 2)."""
    return np.round(np.asarray(points, dtype=np.float64) * (1 << SHIFT)).astype(np.int32).reshape(-1, 1, 2)


def _line(canvas, points, value, thickness: int) -> None:
    cv2.polylines(canvas, [_fix(points)], False, value, max(1, int(round(thickness))), cv2.LINE_8, SHIFT)


def _poly(canvas, points, value) -> None:
    cv2.fillPoly(canvas, [_fix(points)], value, cv2.LINE_8, SHIFT)


def _band(canvas, centre: np.ndarray, half_width: float, value) -> None:
    """Fill the strip of ``half_width`` px either side of a polyline (flat ends; far cheaper than a
    thick cv2 polyline, which stamps a disc per vertex)."""
    n = _normals(centre) * half_width
    _poly(canvas, np.vstack([centre + n, (centre - n)[::-1]]), value)


def smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cell: int) -> np.ndarray:
    """Value noise in [-1, 1] with features of about ``cell`` px, float32 (H, W)."""
    h, w = shape
    coarse = rng.uniform(-1, 1, (h // cell + 3, w // cell + 3)).astype(np.float32)
    interpolation = cv2.INTER_CUBIC if cell >= 16 else cv2.INTER_LINEAR
    big = cv2.resize(coarse, ((w // cell + 3) * cell, (h // cell + 3) * cell), interpolation=interpolation)
    return np.clip(big[cell:cell + h, cell:cell + w], -1, 1)


def _dashes(points: np.ndarray, dash: float, gap: float, phase: float) -> list[np.ndarray]:
    """Pieces of a polyline that are painted in a dash/gap pattern."""
    dense = _densify(points, 3.0)
    s = arc_length(dense) + phase
    on = (s % (dash + gap)) < dash
    pieces, start = [], None
    for i, flag in enumerate(on):
        if flag and start is None:
            start = i
        if (not flag or i == len(on) - 1) and start is not None:
            if i - start >= 1:
                pieces.append(dense[start:i + 1])
            start = None
    return pieces


def _densify(points: np.ndarray, step: float) -> np.ndarray:
    s = arc_length(points)
    n = max(2, int(s[-1] / step) + 1)
    t = np.linspace(0, s[-1], n)
    return np.stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])], axis=1)


def _rect(centre, along, length: float, width: float) -> np.ndarray:
    """Corners (4, 2) of a rectangle centred at ``centre`` with its length along unit ``along``."""
    t = np.asarray(along, dtype=np.float64)
    n = np.array([-t[1], t[0]])
    c = np.asarray(centre, dtype=np.float64)
    hl, hw = length / 2, width / 2
    return np.stack([c - t * hl - n * hw, c + t * hl - n * hw, c + t * hl + n * hw, c - t * hl + n * hw])


def centerline_raster(world: World) -> np.ndarray:
    """All lane centre lines of the world drawn ``SDF_LINE_PX`` wide: (H, W) uint8 {0, 255}."""
    canvas = np.zeros((world.size, world.size), np.uint8)
    g = world.lane_graph
    for u, v in g.edges:
        _line(canvas, np.stack([g.nodes[u]["pos"], g.nodes[v]["pos"]]), 255, SDF_LINE_PX)
    return canvas


def check_levers(levers) -> tuple[str, ...]:
    """``levers`` as a tuple of known lever names; ValueError naming an unknown one."""
    levers = tuple(levers)
    unknown = [name for name in levers if name not in LEVERS]
    if unknown:
        raise ValueError(f"unknown realism lever(s) {unknown}: expected some of {list(LEVERS)}")
    return levers


def check_lever_share(share) -> float:
    """``share`` as a float in [0, 1]; ValueError otherwise."""
    share = float(share)
    if not 0.0 <= share <= 1.0:
        raise ValueError(f"lever share must be in [0, 1], got {share}")
    return share


def render_world(world: World, style: Style, rng: np.random.Generator, levers=(),
                 lever_rng: np.random.Generator | None = None,
                 record: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """RGB image (H, W, 3) uint8 and drivable mask (H, W) uint8 (128 lane road, 255 parking).

    ``levers``: names from :data:`LEVERS` to switch on, drawn from ``lever_rng`` (required then);
    ``record``: filled with each lever's draws (``canopy_*``, ``camera_*``) and the share of the
    drivable area under a canopy (``canopy_over_road``).
    """
    levers = check_levers(levers)
    if levers and lever_rng is None:
        raise ValueError("render_world: levers need their own lever_rng")
    record = {} if record is None else record
    size = world.size
    shape = (size, size)
    label = np.full(shape, GROUND, np.uint8)
    sun = rng.uniform(0, 2 * math.pi)
    sun_dir = np.array([math.cos(sun), math.sin(sun)])

    # ---- surfaces
    verge_w = {id(r): (rng.uniform(8, 22) if rng.random() < style.verge else 0.0) for r in world.roads}
    side_w = {id(r): rng.uniform(9, 16) for r in world.roads}
    for r in world.roads:
        _band(label, r.centre, r.half_width + verge_w[id(r)] + side_w[id(r)], SIDEWALK)
        if "right" in r.pockets:
            _band(label, r.pockets["right"].points[2:], r.lane_width / 2 + side_w[id(r)] + 2, SIDEWALK)
        for ramp in r.ramps.values():
            _band(label, ramp.points, r.lane_width / 2 + side_w[id(r)] + 2, SIDEWALK)
    for lot in world.parking:
        grown = lot.mean(0) + (lot - lot.mean(0)) * 1.08
        _poly(label, grown, SIDEWALK)
    for r in world.roads:
        if verge_w[id(r)] > 0:
            _band(label, r.centre, r.half_width + verge_w[id(r)], VERGE)
    for lot in world.parking:
        _poly(label, lot, PARKING)
    for r in world.roads:
        _band(label, r.centre, r.half_width, ROAD)
        if "right" in r.pockets:  # the widened road along a right-turn pocket
            _band(label, r.pockets["right"].points[1:], r.lane_width / 2 + 1, ROAD)
        for ramp in r.ramps.values():
            _band(label, ramp.points, r.lane_width / 2 + 1, ROAD)
    _fill_junctions(world, label)
    islands = []
    for r in world.roads:
        if r.median > 0 and r.base is not None and len(r.base) > 2:
            length = float(arc_length(r.base)[-1])
            end = length - (len(r.pockets["left"].points) * 13.3 + 25 if "left" in r.pockets else 10)
            if end > 40:
                island = _cut(r.base, 10, end)
                islands.append(island)
                _band(label, island, r.median / 2 - 3, ISLAND if rng.random() < 0.5 else VERGE)

    shadow = np.zeros(shape, np.uint8)
    roofs = _place_buildings(world, style, rng, label, shadow, sun_dir, verge_w, side_w)
    drivable = np.zeros(shape, np.uint8)
    drivable[label == ROAD] = 128
    drivable[label == PARKING] = 255

    # ---- base colours with texture
    ground_mix = 0.5 + 0.5 * smooth_noise(rng, shape, 96)
    mid = smooth_noise(rng, shape, 24)
    fine = smooth_noise(rng, shape, 4)
    grass, soil = np.array(style.grass, np.float32), np.array(style.soil, np.float32)
    colours = np.zeros((6, 3), np.float32)
    amp_mid = np.array([0.12, 0.04, 0.12, 0.06, 0.05, 0.04], np.float32)
    amp_fine = np.array([0.10, 0.04, 0.10, 0.05, 0.05, 0.04], np.float32)
    colours[SIDEWALK] = style.concrete
    colours[VERGE] = grass * 1.05
    colours[ROAD] = style.asphalt
    colours[PARKING] = np.array(style.asphalt, np.float32) * 1.06
    colours[ISLAND] = np.array(style.concrete, np.float32) * 0.95
    colours[GROUND] = grass
    lut = np.zeros((256, 1, 3), np.uint8)
    lut[:6, 0] = np.clip(np.round(colours), 0, 255)
    img = cv2.LUT(cv2.merge([label, label, label]), lut).astype(np.float32)  # colours[label], fast
    ground_weight = ground_mix * ground_mix * (label == GROUND)
    img += ground_weight[..., None] * (soil - grass)
    shade = 1 + amp_mid[label] * mid + amp_fine[label] * fine
    patch = smooth_noise(rng, shape, 64)
    patches = (patch > 0.45).astype(np.float32) * np.float32(0.10)
    patches -= (patch < -0.55) * np.float32(0.08)
    patches *= (label == ROAD) | (label == PARKING)
    shade += patches
    road = (label == ROAD).astype(np.uint8)
    kerb = cv2.dilate(road, np.ones((5, 5), np.uint8)) - road  # the kerb stone: a bright rim
    shade += kerb * (label != PARKING) * np.float32(0.25)
    img *= shade[..., None]

    # ---- markings
    white = np.zeros(shape, np.uint8)
    yellow = np.zeros(shape, np.uint8)
    _paint_markings(world, rng, white, yellow, islands)
    for lot in world.parking:
        _paint_parking(lot, white)
    wear = np.clip(1 - style.marking_wear * (0.5 + 0.5 * smooth_noise(rng, shape, 6)), 0.1, 1.0)
    flat, flat_wear = img.reshape(-1, 3), wear.reshape(-1)
    for mask, colour in ((white, style.white), (yellow, style.yellow)):
        idx = np.flatnonzero(mask)  # markings cover a few % of the world: blend only there
        a = (mask.reshape(-1)[idx].astype(np.float32) * np.float32(1 / 255.0) * flat_wear[idx])[:, None]
        flat[idx] += a * (np.array(colour, np.float32) - flat[idx])

    # ---- cars, buildings, shadows
    _paint_cars(world, style, rng, img, shadow, sun_dir)
    _apply_shadow(img, shadow, style.shadow)
    for corners, colour, ridge in roofs:
        _poly(img, corners, tuple(float(c) for c in colour))
        if ridge is not None:
            _poly(img, ridge, tuple(float(c) * 0.82 for c in colour))

    # ---- trees
    canopy = np.zeros(shape, np.uint8)
    tree_shadow = np.zeros(shape, np.uint8)
    _place_trees(world, style, rng, label, canopy, tree_shadow, sun_dir, verge_w, side_w)
    if "canopy" in levers:
        _place_mature_trees(world, style, lever_rng, label, canopy, tree_shadow, sun_dir, verge_w, side_w, record)
    _apply_shadow(img, tree_shadow, style.shadow)
    m = canopy > 0
    if m.any():
        body = cv2.GaussianBlur(canopy, (0, 0), 4)[m].astype(np.float32) / 255.0
        leaves = smooth_noise(rng, shape, 3)[m]  # leaf clumps
        tone = (canopy[m].astype(np.float32) / 255.0) * (0.5 + 0.5 * body) * (1 + 0.3 * leaves + 0.15 * fine[m]
                                                                              + 0.15 * mid[m])
        tree = np.array(style.tree, np.float32)
        if "canopy" in levers:
            tree, tone = _canopy_colour(lever_rng, shape, m, tone, tree)
        img[m] = tree * (0.6 + 0.8 * tone[:, None])
    lanes = drivable > 0
    record["canopy_over_road"] = float((canopy[lanes] > 0).mean()) if lanes.any() else 0.0

    # ---- camera: tint, haze, blur, noise
    gain = np.array(style.tint, np.float32) * rng.uniform(0.9, 1.1)
    img *= gain
    haze = style.haze * rng.uniform(0.5, 1.5)
    img = img * (1 - haze) + np.float32(150.0) * haze
    blur = rng.uniform(0.5, 0.9)
    if "camera" in levers:
        img, blur = _aerial_camera(img, lever_rng, record)
    img = cv2.GaussianBlur(img, (0, 0), blur)
    img += rng.standard_normal(img.shape, dtype=np.float32) * np.float32(style.noise)
    out = np.clip(img, 0, 255).astype(np.uint8)
    if "camera" in levers:
        quality = int(lever_rng.integers(35, 86))
        record["camera_jpeg_quality"] = quality
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, quality])
        out = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    return out, drivable


def _aerial_camera(img: np.ndarray, rng: np.random.Generator, record: dict) -> tuple[np.ndarray, float]:
    """The ``camera`` lever's colour: cast, desaturation, contrast, gamma and bluish haze; returns
    the image and the blur sigma (px) to apply."""
    cast = rng.uniform(0.9, 1.1, 3).astype(np.float32)
    saturation, contrast = rng.uniform(0.55, 1.0), rng.uniform(0.75, 1.05)
    gamma, haze = rng.uniform(0.85, 1.2), rng.uniform(0.0, 0.15)
    blur = rng.uniform(0.6, 1.6)
    img = img * cast
    grey = img.mean(-1, keepdims=True)
    img = grey + (img - grey) * np.float32(saturation)
    img = (img - img.mean()) * np.float32(contrast) + img.mean()
    img = 255.0 * (np.clip(img, 0, 255) / 255.0) ** np.float32(gamma)
    img = img * np.float32(1 - haze) + np.array([150, 158, 170], np.float32) * np.float32(haze)
    record.update(camera_cast=cast.tolist(), camera_saturation=saturation, camera_contrast=contrast,
                  camera_gamma=gamma, camera_haze=haze, camera_blur_px=blur)
    return img.astype(np.float32), blur


def _canopy_colour(rng: np.random.Generator, shape, m: np.ndarray, tone: np.ndarray, tree: np.ndarray):
    """The ``canopy`` lever's crowns: per-region colour among :data:`CANOPY_COLOURS` blended with
    the style's, and dark gaps between leaf clumps. Returns the (N, 3) colours and (N,) tones of
    the canopy pixels ``m``."""
    mix = 0.5 + 0.5 * smooth_noise(rng, shape, 48)[m]  # which crown colour, varying over ~7 m
    pick = CANOPY_COLOURS[rng.integers(len(CANOPY_COLOURS), size=2)]
    colour = 0.5 * tree + 0.5 * (pick[0] * mix[:, None] + pick[1] * (1 - mix[:, None]))
    gaps = smooth_noise(rng, shape, 5)[m] < -0.45  # the dark holes of a crown seen from above
    return colour, tone * np.where(gaps, np.float32(0.45), np.float32(1.0))


def _apply_shadow(img: np.ndarray, mask: np.ndarray, strength: float) -> None:
    if mask.any():
        soft = cv2.GaussianBlur(mask, (0, 0), 1.5).astype(np.float32) * np.float32(strength / 255.0)
        # skylight: shadows keep more blue than red
        img *= 1 - soft[..., None] * np.array([1.0, 0.94, 0.82], np.float32)


def _fill_junctions(world: World, label: np.ndarray) -> None:
    """Asphalt over each junction: the convex hull of the road ends around it."""
    ends: dict[int, list[np.ndarray]] = {}
    for r in world.roads:
        normal = _normals(r.centre)
        s = arc_length(r.centre)
        for j, at, sign in ((r.a, r.trim[0], 1), (r.b, s[-1] - r.trim[1], -1)):
            k = int(np.searchsorted(s, at))
            k = min(max(k, 0), len(s) - 1)
            p, n = r.centre[k], normal[k]
            ends.setdefault(j, []).extend([p + n * r.half_width, p - n * r.half_width])
        for pocket in r.pockets.values():
            d = pocket.points[-1] - pocket.points[-2]
            n = np.array([-d[1], d[0]]) / max(float(np.linalg.norm(d)), 1e-9)
            ends.setdefault(r.b, []).extend([pocket.points[-1] + n * r.lane_width / 2,
                                             pocket.points[-1] - n * r.lane_width / 2])
    for j, pts in ends.items():
        if len(pts) >= 6:  # three roads or more
            hull = cv2.convexHull(np.asarray(pts, np.float32)).reshape(-1, 2)
            _poly(label, hull, ROAD)


def _paint_markings(world: World, rng, white, yellow, islands) -> None:
    degree: dict[int, int] = {}
    for r in world.roads:
        degree[r.a] = degree.get(r.a, 0) + 1
        degree[r.b] = degree.get(r.b, 0) + 1
    for r in world.roads:
        if r.base is None or len(r.base) < 3:
            continue
        base, normal, w = r.base, _normals(r.base), r.lane_width
        phase = rng.uniform(0, 60)
        for direction in ("ab", "ba"):
            offs = r.offsets(direction)
            for o1, o2 in zip(offs[:-1], offs[1:]):
                for piece in _dashes(base + normal * ((o1 + o2) / 2), 20.0, 40.0, phase):
                    _line(white, piece, 255, 3)
        hw = r.half_width
        if r.one_way:
            _line(yellow, base - normal * (hw - 4), 255, 2)
            _line(white, base + normal * (hw - 4), 255, 2)
        elif r.median > 0:
            for sign in (1, -1):
                _line(yellow, base + sign * normal * (r.median / 2 - 1), 255, 2)
        elif r.avenue or r.lanes_ab > 1 or rng.random() < 0.75:
            for sign in (1, -1):
                _line(yellow, base + sign * normal * 2.5, 255, 2)
        if r.avenue and rng.random() < 0.8:
            for sign in (1, -1):
                _line(white, base + sign * normal * (hw - 3.5), 255, 2)
        for side, pocket in r.pockets.items():
            parent = r.lanes["ab"][0 if side == "left" else -1].points[-len(pocket.points):]
            _line(white, ((pocket.points + parent) / 2)[3:], 255, 2)
        for ramp in r.ramps.values():  # solid edge lines; they open from the gore at the diverge
            edge = _densify(ramp.points, 4.0)
            n_edge = _normals(edge) * (w / 2 - 2)
            keep = slice(int(0.12 * len(edge)), len(edge) - int(0.06 * len(edge)))
            _line(white, (edge - n_edge)[keep], 255, 2)
            _line(white, (edge + n_edge)[keep], 255, 2)
        if r.crosswalks:
            s = arc_length(r.centre)
            for j, at, sign in ((r.a, r.trim[0] - 12, 1), (r.b, s[-1] - r.trim[1] + 12, -1)):
                if degree.get(j, 0) < 3:
                    continue
                k = min(max(int(np.searchsorted(s, at)), 1), len(s) - 2)
                t = r.centre[k + 1] - r.centre[k - 1]
                t /= max(float(np.linalg.norm(t)), 1e-9)
                n = np.array([-t[1], t[0]])
                for u in np.arange(-hw + 4, hw - 3, 11.0):
                    c = r.centre[k] + n * u
                    _line(white, np.stack([c - t * 9, c + t * 9]), 255, 6)
        for direction in ("ab", "ba"):
            for lane in r.lanes.get(direction, []):
                if rng.random() < 0.25 and len(lane.points) > 6:
                    _paint_arrow(white, lane.points[-4], lane.points[-3] - lane.points[-4])
    for p, d, width in world.stop_lines:
        n = np.array([-d[1], d[0]])
        c = p - d * 3
        _line(white, np.stack([c - n * width / 2, c + n * width / 2]), 255, 5)


def _paint_arrow(canvas, at, direction) -> None:
    t = direction / max(float(np.linalg.norm(direction)), 1e-9)
    n = np.array([-t[1], t[0]])
    _line(canvas, np.stack([at - t * 14, at + t * 8]), 255, 3)
    _poly(canvas, np.stack([at + t * 16, at + t * 6 + n * 5, at + t * 6 - n * 5]), 255)


def _paint_parking(lot: np.ndarray, white) -> None:
    """Stall lines along the lot's long sides."""
    a, b, c, d = lot
    length = float(np.linalg.norm(b - a))
    t = (b - a) / max(length, 1e-9)
    inward = (d - a) / max(float(np.linalg.norm(d - a)), 1e-9)
    for u in np.arange(8, length - 8, 18.0):
        for base, sign in ((a, 1), (d, -1)):
            p = base + t * u + inward * sign * 2
            _line(white, np.stack([p, p + inward * sign * 30]), 255, 2)


def _car(centre, heading_vec, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    length, width = rng.uniform(27, 34), rng.uniform(12, 14)
    t = heading_vec / max(float(np.linalg.norm(heading_vec)), 1e-9)
    body = _rect(centre, t, length, width)
    glass = _rect(centre + t * length * 0.12, t, length * 0.22, width * 0.8)
    return body, glass, t


def _paint_cars(world: World, style: Style, rng, img, shadow, sun_dir) -> None:
    g = world.lane_graph
    nodes = world.ego_candidates
    lane_km = len(nodes) * 13.3 / 6667.0 * (world.size / (world.size - 2 * 470)) ** 2
    n_moving = int(rng.poisson(style.cars_per_km * lane_km * 0.5))
    cars = []
    if nodes and n_moving:
        for n in rng.choice(np.asarray(nodes), size=min(n_moving, len(nodes)), replace=False):
            succ = list(g.successors(n))
            d = g.nodes[succ[0]]["pos"] - g.nodes[n]["pos"]
            cars.append((g.nodes[n]["pos"] + rng.normal(0, 1.0, 2), d))
    for lot in world.parking:
        a, b, c, d = lot
        t = (b - a) / max(float(np.linalg.norm(b - a)), 1e-9)
        inward = (d - a) / max(float(np.linalg.norm(d - a)), 1e-9)
        for u in np.arange(17, float(np.linalg.norm(b - a)) - 9, 18.0):
            for base, sign in ((a, 1), (d, -1)):
                if rng.random() < 0.45:
                    cars.append((base + t * u + inward * sign * 17, inward))
    for centre, direction in cars:
        body, glass, t = _car(centre, direction, rng)
        _poly(shadow, body + sun_dir * 5, 255)
        colour = CAR_COLOURS[rng.integers(len(CAR_COLOURS))] * rng.uniform(0.85, 1.1)
        _poly(img, body, tuple(float(c) for c in colour))
        _poly(img, glass, (30.0, 32.0, 36.0))


def _place_buildings(world: World, style: Style, rng, label, shadow, sun_dir, verge_w, side_w) -> list:
    """Buildings on free ground: rows facing the roads (with driveways) plus scattered ones.

    Draws their shadows into ``shadow`` and driveways into ``label``; returns the roofs
    [(corners, colour, darker half or None)] to paint after the shadows.
    """
    size = world.size
    occupied = cv2.dilate((label != GROUND).astype(np.uint8), np.ones((9, 9), np.uint8))
    roofs, driveways = [], []

    def try_place(c, t, length, width) -> bool:
        corners = _rect(c, t, length, width)
        probe = np.vstack([corners, (corners + c) / 2, c[None]]).astype(int)
        if (probe < 0).any() or (probe >= size).any() or occupied[probe[:, 1], probe[:, 0]].any():
            return False
        _poly(occupied, _rect(c, t, length + 16, width + 16), 1)
        height = rng.uniform(15, 70)
        hull = cv2.convexHull(np.vstack([corners, corners + sun_dir * height]).astype(np.float32)).reshape(-1, 2)
        _poly(shadow, hull, 255)
        colour = np.array(style.roofs[rng.integers(len(style.roofs))], np.float32) * rng.uniform(0.85, 1.12)
        half = None
        if rng.random() < 0.5:  # pitched roof: one half darker
            half = np.stack([corners[0], corners[1], c + t * length / 2, c - t * length / 2])
        roofs.append((corners, colour, half))
        return True

    frontage = min(0.9, style.buildings_per_mpx / 30.0)
    for r in world.roads:
        pts = _densify(r.centre, 20.0)
        normal = _normals(pts)
        kerb = r.half_width + verge_w[id(r)] + side_w[id(r)]
        for sign in (1, -1):
            k = int(rng.integers(0, 4))
            while k < len(pts) - 1:
                along_len, depth = rng.uniform(45, 110), rng.uniform(45, 100)
                step = int(np.ceil((along_len / 2 + 55 + 18 + rng.uniform(0, 30)) / 20.0))  # room for the next
                if rng.random() < frontage:
                    t = pts[min(k + 1, len(pts) - 1)] - pts[max(k - 1, 0)]
                    t /= max(float(np.linalg.norm(t)), 1e-9)
                    n = sign * normal[k]
                    setback = kerb + rng.uniform(14, 45)
                    placed = try_place(pts[k] + n * (setback + depth / 2), t, along_len, depth)
                    if not placed:  # a smaller house closer to the road
                        setback, depth = kerb + 14, depth * 0.6
                        placed = try_place(pts[k] + n * (setback + depth / 2), t, along_len * 0.7, depth)
                    if placed and rng.random() < 0.6:
                        d0 = pts[k] + n * (r.half_width - 1) + t * along_len * 0.3
                        driveways.append(np.stack([d0, d0 + n * (setback - r.half_width + 2)]))
                k += step
    count = int(rng.poisson(style.buildings_per_mpx * size * size / 1e6 * 0.3))
    along = np.array([math.cos(world.angle), math.sin(world.angle)])
    for _ in range(count * 3):
        c = rng.uniform(0, size, 2)
        t = along if rng.random() < 0.5 else np.array([-along[1], along[0]])
        if try_place(c, t, rng.uniform(50, 190), rng.uniform(45, 130)):
            count -= 1
            if count <= 0:
                break
    drive = np.zeros_like(label)
    for d in driveways:
        _line(drive, d, 1, 14)
    label[(drive > 0) & (label != ROAD) & (label != PARKING)] = SIDEWALK  # never over lanes
    return roofs


def _place_mature_trees(world: World, style: Style, rng, label, canopy, tree_shadow, sun_dir, verge_w, side_w,
                        record: dict) -> None:
    """The ``canopy`` lever's trees: large crowns along the kerbs that close over the lanes."""
    leafiness = float(rng.uniform(0.6, 2.2))
    radii = []
    for r in world.roads:
        pts = _densify(r.centre, 60.0)
        for sign in (1, -1):
            off = r.half_width + verge_w[id(r)] * 0.5 + (side_w[id(r)] if verge_w[id(r)] == 0 else 0)
            for p, n in zip(pts, _normals(pts)):
                if rng.random() < min(0.9, style.street_trees * leafiness):
                    radius = float(rng.uniform(18, 45))
                    _draw_tree(canopy, tree_shadow, rng, p + sign * n * (off + rng.normal(0, 4)), radius, sun_dir,
                               blobs=int(rng.integers(7, 13)))
                    radii.append(radius)
    record.update(canopy_leafiness=leafiness, canopy_trees=len(radii),
                  canopy_mean_radius_px=float(np.mean(radii)) if radii else 0.0)


def _draw_tree(canopy, tree_shadow, rng, c, radius: float, sun_dir, blobs: int = 6) -> None:
    """One crown of ``blobs`` overlapping discs around ``c`` (px) and its shadow cast away from the sun."""
    tone = int(rng.uniform(130, 255))
    parts = [(c + rng.normal(0, radius * 0.35, 2), radius * rng.uniform(0.5, 0.9)) for _ in range(blobs)]
    for b, rad in parts:
        s = b + sun_dir * radius * 1.1
        cv2.circle(tree_shadow, tuple(int(v) for v in np.round(s * 16)), int(rad * 16), 255, -1, cv2.LINE_8, SHIFT)
    for b, rad in parts:
        cv2.circle(canopy, tuple(int(v) for v in np.round(b * 16)), int(rad * 16), tone, -1, cv2.LINE_8, SHIFT)


def _place_trees(world: World, style: Style, rng, label, canopy, tree_shadow, sun_dir, verge_w, side_w) -> None:
    size = world.size
    trees = []
    for r in world.roads:  # street trees along sidewalks: canopies overhang the road
        pts = _densify(r.centre, 45.0)
        normal = _normals(pts)
        for sign in (1, -1):
            off = r.half_width + verge_w[id(r)] * 0.5 + (side_w[id(r)] if verge_w[id(r)] == 0 else 0)
            for p, n in zip(pts, normal):
                if rng.random() < style.street_trees:
                    trees.append((p + sign * n * (off + rng.normal(0, 3)), rng.uniform(10, 22)))
    n_free = int(rng.poisson(style.trees_per_mpx * size * size / 1e6))
    clusters = rng.uniform(0, size, (max(1, n_free // 8), 2))
    for _ in range(n_free):
        c = clusters[rng.integers(len(clusters))] + rng.normal(0, 60, 2)
        xi, yi = int(c[0]), int(c[1])
        if 0 <= xi < size and 0 <= yi < size and label[yi, xi] in (GROUND, VERGE):
            trees.append((c, rng.uniform(12, 24) if rng.random() < 0.7 else rng.uniform(24, 48)))
    for r in world.roads:  # utility poles: invisible from above, but their long thin shadows are not
        if rng.random() < 0.4:
            pts = _densify(r.centre, rng.uniform(120, 200))
            sign = 1 if rng.random() < 0.5 else -1
            for p, n in zip(pts, _normals(pts)):
                foot = p + sign * n * (r.half_width + verge_w[id(r)] + 3)
                _line(tree_shadow, np.stack([foot, foot + sun_dir * rng.uniform(60, 140)]), 255, 2)
    for c, radius in trees:
        tone = int(rng.uniform(130, 255))
        blobs = [(c + rng.normal(0, radius * 0.35, 2), radius * rng.uniform(0.5, 0.9)) for _ in range(6)]
        for b, rad in blobs:
            s = b + sun_dir * radius * 1.1
            cv2.circle(tree_shadow, tuple(int(v) for v in np.round(s * 16)), int(rad * 16), 255, -1, cv2.LINE_8, SHIFT)
        for b, rad in blobs:
            cv2.circle(canopy, tuple(int(v) for v in np.round(b * 16)), int(rad * 16), tone, -1, cv2.LINE_8, SHIFT)
