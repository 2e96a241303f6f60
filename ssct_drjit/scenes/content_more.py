"""More scenes of each content class (`content.CONTENT_CLASSES`), so that a class's answer rests
on three scenes or more, not one: textured (market, murals), normal-mapped (ripples), thin
(fence, poles), HDR (spotlights, skylight), outdoor (street, courtyard). Built in code from the
same helpers and photographs as `content` (their licences: `content.PHOTOS`)."""
from __future__ import annotations

import numpy as np

from .content import _picture, _textured, grid_floor, normals_from_height, photo
from .shapes import _box, _diffuse, _floor, _metal, _rect, _sensor


def _sun(direction, rgb):
    return {"type": "directional", "direction": list(direction), "irradiance": {"type": "rgb", "value": list(rgb)}}


def _sky(rgb):
    return {"type": "constant", "radiance": {"type": "rgb", "value": list(rgb)}}


def scene_market(mi, alpha=0.1):
    """Textured: stacks of photo-textured crates at several depths on a rough metal floor, under a
    ceiling light and a low sun."""
    d = {"type": "scene", "sensor": _sensor(mi, (-0.6, 0.9, 3.0), (0.3, 0.5, -3.0), 60),
         "floor-bsdf": _metal(alpha, (0.8, 0.8, 0.82)),
         "floor": _floor(mi, 6, "floor-bsdf", center=(0, -1.0)),
         "back-wall": _rect(mi, (0, 1.5, -3.5), (3.5, 1.5, 1), bsdf=_diffuse((0.55, 0.52, 0.48))),
         "ceiling-light": _rect(mi, (0, 2.8, -1.0), (0.6, 0.6, 1), (1, 0, 0), 90.0,
                                emitter={"type": "area", "radiance": {"type": "rgb", "value": [12, 12, 11]}}),
         "sun": _sun((0.5, -0.45, -0.75), (3.0, 2.8, 2.5))}
    names = ("coffee", "chelsea", "gravel", "grass", "hubble_deep_field", "astronaut", "rocket")
    for k, (x, z, h) in enumerate([(-1.4, -2.6, 0.3), (-0.7, -2.2, 0.25), (0.1, -2.8, 0.35), (0.9, -2.0, 0.3),
                                   (1.6, -2.7, 0.4), (-0.2, -1.3, 0.2), (0.8, -0.9, 0.18)]):
        d[f"crate-{k}"] = _box(mi, (x, h, z), (h, h, h), _textured(mi, photo(names[k], scale=0.9)))
    return d


def scene_murals(mi, alpha=0.1):
    """Textured: a long wall of photographs seen at a grazing angle down a corridor, its glossy
    floor reflecting them, lit by a row of ceiling lights."""
    brick = photo("brick", tint=(0.7, 0.55, 0.45))
    d = {"type": "scene", "sensor": _sensor(mi, (0.8, 1.3, 3.0), (-0.6, 0.9, -4.0), 60),
         "floor-bsdf": _metal(alpha, (0.82, 0.82, 0.82)),
         "floor": _floor(mi, 8, "floor-bsdf", center=(0, -3.0)),
         "wall": _rect(mi, (-1.5, 1.5, -3.0), (6.0, 1.5, 1), (0, 1, 0), 90.0, bsdf=_textured(mi, brick, "repeat", (6, 2))),
         "end-wall": _rect(mi, (0, 1.5, -9.0), (2.5, 1.5, 1), bsdf=_diffuse((0.6, 0.6, 0.6)))}
    for k, (name, z) in enumerate([("astronaut", 0.5), ("coffee", -1.2), ("rocket", -3.0), ("chelsea", -4.8),
                                   ("hubble_deep_field", -6.5)]):
        d[f"mural-{k}"] = _picture(mi, name, (-1.48, 1.2, z), 1.4, (0, 1, 0), 90.0)
    for k, z in enumerate((0.0, -3.0, -6.0)):
        d[f"light-{k}"] = _rect(mi, (0.3, 2.9, z), (0.4, 0.4, 1), (1, 0, 0), 90.0,
                                emitter={"type": "area", "radiance": {"type": "rgb", "value": [10, 10, 9]}})
    return d


def scene_fence(mi, alpha=0.1):
    """Thin: a wire fence (6 mm wires, 12 cm mesh) before a sunlit wall and a bright sky, over a
    glossy floor."""
    d = {"type": "scene", "sensor": _sensor(mi, (0.2, 1.0, 3.0), (0, 0.8, -3.0), 55),
         "floor-bsdf": _metal(alpha, (0.8, 0.8, 0.8)),
         "floor": _floor(mi, 6, "floor-bsdf", center=(0, -1)),
         "wall": _rect(mi, (0, 1.0, -3.5), (3.5, 1.0, 1), bsdf=_diffuse((0.85, 0.8, 0.7))),
         "sun": _sun((-0.3, -0.6, -0.75), (6.0, 5.8, 5.4)), "sky": _sky((0.5, 0.6, 0.8))}
    for k in range(21):
        x = -1.2 + 0.12 * k
        d[f"post-{k}"] = {"type": "cylinder", "p0": [x, 0, -1.8], "p1": [x, 1.3, -1.8], "radius": 0.003,
                          "bsdf": _diffuse((0.2, 0.2, 0.22))}
    for k in range(11):
        y = 0.1 + 0.12 * k
        d[f"wire-{k}"] = {"type": "cylinder", "p0": [-1.2, y, -1.8], "p1": [1.2, y, -1.8], "radius": 0.003,
                          "bsdf": _diffuse((0.2, 0.2, 0.22))}
    return d


def scene_poles(mi, alpha=0.1):
    """Thin: a grove of 1.5 cm poles at depths 1-5 m before a brick wall, over a glossy floor."""
    rng = np.random.default_rng(49)
    brick = photo("brick", tint=(0.8, 0.55, 0.45))
    d = {"type": "scene", "sensor": _sensor(mi, (0, 1.2, 3.0), (0, 0.7, -3.0), 60),
         "floor-bsdf": _metal(alpha, (0.78, 0.78, 0.8)),
         "floor": _floor(mi, 8, "floor-bsdf", center=(0, -1.5)),
         "wall": _rect(mi, (0, 1.5, -4.5), (4.0, 1.5, 1), bsdf=_textured(mi, brick, "repeat", (5, 2))),
         "ceiling-light": _rect(mi, (0, 3.0, -1.5), (1.0, 0.5, 1), (1, 0, 0), 90.0,
                                emitter={"type": "area", "radiance": {"type": "rgb", "value": [10, 10, 9.5]}}),
         "sky": _sky((0.06, 0.07, 0.09))}
    for k in range(24):
        x, z, h = rng.uniform(-2.0, 2.0), rng.uniform(-4.0, 0.5), rng.uniform(0.8, 2.2)
        d[f"pole-{k}"] = {"type": "cylinder", "p0": [x, 0, z], "p1": [x, h, z], "radius": 0.0075,
                          "bsdf": _diffuse(tuple(rng.uniform(0.15, 0.8, 3)))}
    return d


def scene_spotlights(mi, alpha=0.1):
    """HDR: a dark room (radiance ~ 0.02) whose back wall three spotlights paint with bright pools
    (radiance ~ 10-20), over a glossy floor."""
    d = {"type": "scene", "sensor": _sensor(mi, (0.3, 1.1, 3.0), (0, 0.9, -3.0), 60),
         "floor-bsdf": _metal(alpha, (0.8, 0.8, 0.8)),
         "floor": _floor(mi, 6, "floor-bsdf", center=(0, -0.5)),
         "wall": _rect(mi, (0, 1.5, -3.0), (3.0, 1.5, 1), bsdf=_diffuse((0.7, 0.7, 0.68))),
         "side": _rect(mi, (-2.0, 1.5, -0.5), (3.0, 1.5, 1), (0, 1, 0), 90.0, bsdf=_diffuse((0.3, 0.3, 0.3))),
         "box": _box(mi, (0.6, 0.3, -1.8), (0.3, 0.3, 0.3), _diffuse((0.6, 0.6, 0.6))),
         "sky": _sky((0.01, 0.01, 0.015))}
    for k, (x, rgb) in enumerate([(-1.3, (60, 20, 10)), (0.0, (40, 40, 40)), (1.3, (10, 25, 60))]):
        d[f"spot-{k}"] = {"type": "spot", "cutoff_angle": 14.0, "beam_width": 9.0,
                          "to_world": mi.ScalarTransform4f().look_at(origin=[x, 2.8, -1.0], target=[x, 1.2, -3.0],
                                                                     up=[0, 1, 0]),
                          "intensity": {"type": "rgb", "value": list(rgb)}}
    return d


def scene_skylight(mi, alpha=0.1):
    """HDR: a closed room lit by a weak lamp, with the sun (irradiance 80) through an opening in
    the ceiling laying a bright patch (radiance ~ 20) on its back wall, over a glossy floor."""
    w = _diffuse((0.6, 0.6, 0.58))
    return {"type": "scene", "sensor": _sensor(mi, (0.3, 1.1, 3.0), (0, 1.0, -3.0), 60),
            "floor-bsdf": _metal(alpha, (0.8, 0.8, 0.8)),
            "floor": _floor(mi, 6, "floor-bsdf", center=(0, -0.5)),
            "back": _rect(mi, (0, 1.5, -3.0), (3.0, 1.5, 1), bsdf=w),
            "left": _rect(mi, (-2.2, 1.5, -0.5), (3.0, 1.5, 1), (0, 1, 0), 90.0, bsdf=w),
            "right": _rect(mi, (2.2, 1.5, -0.5), (3.0, 1.5, 1), (0, 1, 0), -90.0, bsdf=w),
            # the ceiling at y = 3 around an opening x -0.5..0.5, z -2.6..-1.8
            "ceiling-front": _rect(mi, (0, 3.0, 0.7), (3.0, 2.5, 1), (1, 0, 0), 90.0, bsdf=w),
            "ceiling-back": _rect(mi, (0, 3.0, -2.8), (3.0, 0.2, 1), (1, 0, 0), 90.0, bsdf=w),
            "ceiling-left": _rect(mi, (-1.75, 3.0, -2.2), (1.25, 0.4, 1), (1, 0, 0), 90.0, bsdf=w),
            "ceiling-right": _rect(mi, (1.75, 3.0, -2.2), (1.25, 0.4, 1), (1, 0, 0), 90.0, bsdf=w),
            "sun": _sun((0.1, -0.8, -0.35), (80.0, 76.0, 66.0)),
            "lamp": {"type": "point", "position": [0.8, 2.4, 1.0], "intensity": {"type": "rgb", "value": [0.8, 0.75, 0.6]}}}


def scene_street(mi, alpha=0.1):
    """Outdoor: a street canyon of brick and gravel blocks under `sunsky` with a low sun, a wet road."""
    brick = photo("brick", tint=(0.8, 0.5, 0.4))
    sun = np.array([0.7, 0.3, 0.3])          # a low sun from the right
    d = {"type": "scene", "sensor": _sensor(mi, (0.5, 1.6, 6.0), (0, 1.4, -8.0), 60, far=500.0),
         "ground-bsdf": _metal(alpha, (0.7, 0.7, 0.72)),
         "ground": _floor(mi, 40, "ground-bsdf", center=(0, -10)),
         "sky": {"type": "sunsky", "sun_direction": list(sun / np.linalg.norm(sun)), "turbidity": 4.0, "sun_scale": 1.0}}
    for k in range(4):
        z = -2.0 - 6.0 * k
        d[f"left-{k}"] = _box(mi, (-6.0, 3.0 + k, z), (2.5, 3.0 + k, 2.8), _textured(mi, brick, "repeat", (3, 3)))
        d[f"right-{k}"] = _box(mi, (6.0, 2.5 + 0.5 * k, z - 1.0), (2.5, 2.5 + 0.5 * k, 2.8),
                               _textured(mi, photo("gravel", tint=(0.8, 0.78, 0.72)), "repeat", (2, 2)))
    d["poster"] = _picture(mi, "rocket", (-3.48, 2.0, -4.0), 2.0, (0, 1, 0), 90.0)
    return d


def scene_courtyard(mi, alpha=0.1):
    """Outdoor: a courtyard walled on three sides under `sunsky` with a high sun, photographs on
    its walls and a kiosk, a wet paved ground seen diagonally."""
    brick = photo("brick", tint=(0.7, 0.55, 0.45))
    sun = np.array([0.3, 0.4, 0.85])        # a high sun
    return {"type": "scene", "sensor": _sensor(mi, (3.0, 1.7, 4.0), (-1.5, 1.2, -4.0), 65, far=500.0),
            "ground-bsdf": _metal(alpha, (0.72, 0.72, 0.74)),
            "ground": _floor(mi, 30, "ground-bsdf", center=(0, -3)),
            "back": _box(mi, (0, 3.0, -8.0), (6.0, 3.0, 0.5), _textured(mi, brick, "repeat", (6, 3))),
            "left": _box(mi, (-6.0, 2.5, -2.0), (0.5, 2.5, 6.0), _textured(mi, brick, "repeat", (6, 3))),
            "mural": _picture(mi, "chelsea", (-1.0, 2.2, -7.48), 3.0),
            "photo": _picture(mi, "coffee", (-5.48, 1.8, -1.0), 2.0, (0, 1, 0), 90.0),
            "kiosk": _box(mi, (0.5, 0.7, -3.0), (0.5, 0.7, 0.5), _textured(mi, photo("hubble_deep_field", scale=1.0))),
            "sky": {"type": "sunsky", "sun_direction": list(sun / np.linalg.norm(sun)), "turbidity": 2.5,
                    "sun_scale": 1.0}}


def ripple_normals(n: int = 192, seed: int = 49) -> np.ndarray:
    """Tangent-space normals of rain ripples: rings from a few centres on a still surface."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:n, 0:n] / n
    h = np.zeros((n, n))
    for cx, cy, f in zip(rng.random(7), rng.random(7), rng.uniform(25, 45, 7), strict=True):
        r = np.hypot(xx - cx, yy - cy)
        h += np.sin(2 * np.pi * f * r) * np.exp(-6.0 * r)
    return normals_from_height(h, bump=0.6)


def scene_ripples(mi, alpha=0.1):
    """Normal-mapped: a metal floor with rain ripples (`ripple_normals`, baked into its shading
    normals) reflecting a photo-clad facade and posts under a sun and a sky."""
    floor_bsdf = _metal(alpha, (0.7, 0.72, 0.75))
    brick = photo("brick", tint=(0.8, 0.55, 0.45))
    return {"type": "scene", "sensor": _sensor(mi, (0, 1.1, 3.5), (0, 0.6, -3.0), 60),
            "floor": grid_floor(mi, "floor", 8.0, 10.0, ripple_normals(), floor_bsdf, center=(0, 0, -1.0)),
            "facade": _rect(mi, (0, 2.0, -5.0), (4.0, 2.0, 1), bsdf=_textured(mi, brick, "repeat", (5, 3))),
            "poster": _picture(mi, "astronaut", (0.5, 1.5, -4.97), 1.6),
            "post-a": {"type": "cylinder", "p0": [-1.2, 0, -2.0], "p1": [-1.2, 1.5, -2.0], "radius": 0.05,
                       "bsdf": _diffuse((0.1, 0.3, 0.7))},
            "post-b": {"type": "cylinder", "p0": [1.3, 0, -3.0], "p1": [1.3, 1.8, -3.0], "radius": 0.06,
                       "bsdf": _diffuse((0.8, 0.7, 0.1))},
            "sun": _sun((-0.3, -0.5, -0.8), (5.0, 4.8, 4.4)), "sky": _sky((0.1, 0.12, 0.16))}
