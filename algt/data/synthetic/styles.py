"""Style presets: the look of one synthetic "city", modelled on the real UrbanLaneGraph crops.

Colours are RGB 0-255. Each preset is named after the UrbanLaneGraph city it imitates; the eval
split's ``annotations.pickle`` uses these names as its cities.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Style:
    grass: tuple[int, int, int]
    soil: tuple[int, int, int]
    asphalt: tuple[int, int, int]
    concrete: tuple[int, int, int]  # sidewalks, islands
    white: tuple[int, int, int]  # lane markings
    yellow: tuple[int, int, int]
    tree: tuple[int, int, int]
    roofs: tuple[tuple[int, int, int], ...]
    verge: float  # probability that a road has a grass verge between kerb and sidewalk
    trees_per_mpx: float  # trees per million pixels
    street_trees: float  # probability of a tree at each street-tree slot along a sidewalk
    buildings_per_mpx: float
    cars_per_km: float  # moving + parked cars per km of lane (1 km = 6667 px)
    marking_wear: float  # 0 crisp .. 1 heavily worn
    shadow: float  # shadow darkness 0..1
    haze: float  # blend towards the haze colour
    tint: tuple[float, float, float]  # per-channel gain
    noise: float  # sensor noise sigma (grey levels)


STYLE_PRESETS: dict[str, Style] = {
    "austin": Style(grass=(62, 78, 48), soil=(96, 88, 70), asphalt=(78, 82, 88), concrete=(150, 146, 140),
                    white=(205, 205, 200), yellow=(190, 160, 70), tree=(38, 58, 36),
                    roofs=((140, 130, 120), (90, 85, 80), (170, 165, 160), (120, 95, 80)),
                    verge=0.7, trees_per_mpx=156, street_trees=0.33, buildings_per_mpx=18,
                    cars_per_km=9, marking_wear=0.45, shadow=0.67, haze=0.05,
                    tint=(0.95, 1.0, 1.05), noise=3.0),
    "detroit": Style(grass=(78, 92, 60), soil=(110, 104, 90), asphalt=(92, 95, 100), concrete=(165, 162, 156),
                     white=(210, 210, 205), yellow=(200, 175, 80), tree=(48, 66, 42),
                     roofs=((110, 105, 100), (150, 140, 130), (75, 72, 70), (170, 160, 150)),
                     verge=0.8, trees_per_mpx=72, street_trees=0.21, buildings_per_mpx=22,
                     cars_per_km=7, marking_wear=0.6, shadow=0.62, haze=0.08,
                     tint=(0.95, 1.0, 1.08), noise=3.5),
    "miami": Style(grass=(90, 104, 70), soil=(160, 150, 130), asphalt=(118, 118, 120), concrete=(185, 182, 178),
                   white=(225, 225, 222), yellow=(215, 190, 90), tree=(52, 78, 44),
                   roofs=((215, 215, 210), (190, 180, 170), (150, 150, 155), (200, 120, 90)),
                   verge=0.3, trees_per_mpx=42, street_trees=0.15, buildings_per_mpx=30,
                   cars_per_km=13, marking_wear=0.3, shadow=0.77, haze=0.06,
                   tint=(1.0, 1.0, 1.02), noise=3.0),
    "paloalto": Style(grass=(86, 100, 62), soil=(140, 128, 100), asphalt=(112, 108, 96), concrete=(165, 160, 146),
                      white=(215, 212, 200), yellow=(205, 180, 90), tree=(40, 62, 34),
                      roofs=((120, 105, 90), (160, 150, 140), (95, 90, 85), (180, 170, 160)),
                      verge=0.85, trees_per_mpx=192, street_trees=0.42, buildings_per_mpx=16,
                      cars_per_km=8, marking_wear=0.4, shadow=0.67, haze=0.04,
                      tint=(1.03, 1.0, 0.92), noise=3.0),
    "pittsburgh": Style(grass=(70, 86, 52), soil=(100, 94, 80), asphalt=(72, 74, 78), concrete=(140, 138, 134),
                        white=(200, 200, 196), yellow=(185, 160, 70), tree=(42, 60, 38),
                        roofs=((100, 80, 70), (130, 125, 120), (80, 78, 76), (150, 110, 90)),
                        verge=0.5, trees_per_mpx=120, street_trees=0.24, buildings_per_mpx=26,
                        cars_per_km=10, marking_wear=0.55, shadow=0.72, haze=0.07,
                        tint=(0.97, 1.0, 1.04), noise=3.5),
    "washington": Style(grass=(76, 90, 56), soil=(120, 112, 95), asphalt=(98, 98, 100), concrete=(170, 166, 158),
                        white=(215, 215, 210), yellow=(200, 175, 85), tree=(44, 64, 38),
                        roofs=((140, 120, 105), (175, 170, 165), (95, 92, 90), (125, 85, 70)),
                        verge=0.6, trees_per_mpx=108, street_trees=0.30, buildings_per_mpx=24,
                        cars_per_km=11, marking_wear=0.35, shadow=0.67, haze=0.05,
                        tint=(1.0, 1.0, 1.0), noise=3.0),
}

STYLES: tuple[str, ...] = tuple(STYLE_PRESETS)
