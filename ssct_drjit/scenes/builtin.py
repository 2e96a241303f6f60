"""The built-in procedural scenes: Mitsuba scene dicts (world space in metres, y up), by name in
`BUILTIN` with the stable keys `--roughness` sets.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import content as _c
from . import content_more as _m
from .shapes import _box, _checker, _diffuse, _floor, _metal, _rect, _sensor

SCENE_FORMAT_VERSION = 2   # bump when a built-in scene changes


def scene_spheres(mi, alpha=0.1):
    """Coloured diffuse spheres and boxes on a glossy metal floor, sun + area light."""
    return {
        "type": "scene",
        "sensor": _sensor(mi, (0, 2.2, 7.5), (0, 0.6, 0), 45),
        "floor-bsdf": _metal(alpha, (0.75, 0.75, 0.75)),
        "floor": _floor(mi, 8, "floor-bsdf"),
        "sphere-red": {"type": "sphere", "center": [-1.6, 0.7, 0], "radius": 0.7,
                       "bsdf": _diffuse((0.8, 0.1, 0.1))},
        "sphere-green": {"type": "sphere", "center": [0.3, 0.5, 1.0], "radius": 0.5,
                         "bsdf": _diffuse((0.1, 0.7, 0.15))},
        "sphere-blue": {"type": "sphere", "center": [1.8, 0.9, -0.8], "radius": 0.9,
                        "bsdf": _diffuse((0.15, 0.25, 0.85))},
        "box-yellow": _box(mi, (-0.2, 0.4, -1.8), (0.6, 0.4, 0.6), _diffuse((0.85, 0.75, 0.15))),
        "box-white": _box(mi, (2.9, 0.3, 1.4), (0.3, 0.3, 0.3), _diffuse((0.8, 0.8, 0.8))),
        "back-wall": _rect(mi, (0, 3, -4), (8, 3, 1), bsdf=_diffuse((0.5, 0.5, 0.55))),
        "sun": {"type": "directional", "direction": [0.4, -1.0, -0.6],
                "irradiance": {"type": "rgb", "value": [3.0, 2.9, 2.7]}},
        "area-light": _rect(mi, (0, 5, 3), (2, 2, 1), (1, 0, 0), 90.0,
                            emitter={"type": "area", "radiance": {"type": "rgb", "value": [4, 4, 4]}}),
    }


def scene_cbox_glossy(mi, alpha=0.1):
    """Mitsuba's Cornell box with a glossy plastic floor and one rough metal box."""
    d = mi.cornell_box()
    d.pop("integrator", None)
    d["sensor"] = _sensor(mi, (0, 0.45, 3.9), (0, -0.2, 0), 40)   # looks down a little: more floor
    d["floor-bsdf"] = {"type": "roughplastic", "distribution": "ggx", "alpha": alpha,
                       "int_ior": 1.9, "diffuse_reflectance": {"type": "rgb", "value": [0.35, 0.35, 0.35]}}
    d["floor"]["bsdf"] = {"type": "ref", "id": "floor-bsdf"}
    d["metal-bsdf"] = {"type": "roughconductor", "distribution": "ggx", "alpha": alpha,
                       "material": "Al"}
    d["large-box"]["bsdf"] = {"type": "ref", "id": "metal-bsdf"}
    return d


def scene_corridor(mi, alpha=0.05):
    """A 2 m wide, 40 m long corridor: glossy floor, checker walls, thin columns, far depth."""
    d = {
        "type": "scene",
        "sensor": _sensor(mi, (0, 1.0, 2.0), (0, 0.9, -10), 60, far=200.0),
        "floor-bsdf": _metal(alpha, (0.7, 0.7, 0.7)),
        "floor": _rect(mi, (0, 0, -18), (1.2, 22, 1), (1, 0, 0), -90.0,
                       bsdf={"type": "ref", "id": "floor-bsdf"}),
        "wall-left": _rect(mi, (1.2, 1.5, -18), (22, 1.5, 1), (0, 1, 0), -90.0,
                           bsdf=_checker(mi, (0.7, 0.2, 0.1), (0.9, 0.85, 0.7), 22, 3)),
        "wall-right": _rect(mi, (-1.2, 1.5, -18), (22, 1.5, 1), (0, 1, 0), 90.0,
                            bsdf=_checker(mi, (0.1, 0.3, 0.7), (0.85, 0.85, 0.9), 22, 3)),
        "end-wall": _rect(mi, (0, 1.5, -40), (1.2, 1.5, 1), bsdf=_diffuse((0.9, 0.9, 0.9))),
        "sun": {"type": "directional", "direction": [0.3, -1.0, -0.4],
                "irradiance": {"type": "rgb", "value": [3.0, 3.0, 2.8]}},
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": [0.05, 0.07, 0.1]}},
    }
    for k in range(10):
        z = -1.0 - 3.5 * k
        for side, x in (("l", 0.9), ("r", -0.9)):
            d[f"column-{side}{k}"] = {
                "type": "cylinder", "p0": [x, 0, z], "p1": [x, 3.0, z], "radius": 0.04,
                "bsdf": _diffuse((0.9, 0.9, 0.9))}
    return d


def _smooth_wall_texture(mi, n=128):
    """Smoothly varying RGB reflectance over the uv square: one sinusoidal period in u and in v,
    phase-shifted per channel (values 0.15 .. 0.85). Bilinear, so screen-space bilinear lookups
    of the lit wall agree with its exact radiance to well below 1e-3 relative MSE."""
    u = (np.arange(n) + 0.5) / n
    uu, vv = np.meshgrid(u, u)
    two_pi = 2.0 * math.pi
    rgb = np.stack([0.5 + 0.35 * np.sin(two_pi * uu) * np.cos(0.5 * two_pi * vv),
                    0.5 + 0.35 * np.cos(two_pi * (uu + 0.5 * vv)),
                    0.5 + 0.35 * np.sin(two_pi * (vv + 0.25 * uu) + 1.0)], axis=-1)
    return {"type": "bitmap", "bitmap": mi.Bitmap(rgb.astype(np.float32)), "raw": False,
            "filter_type": "bilinear", "wrap_mode": "clamp"}


def scene_mirror_wall(mi, alpha=0.0):
    """Analytic check: a flat glossy floor (y=0) facing a smoothly textured wall (z=-3) lit by a sun.

    The wall is fully on screen; with alpha -> 0 the floor's reflection at a pixel is the
    wall's radiance at the mirror point times the floor's Fresnel (F0 = 0.9, 'none').
    The wall's diffuse reflectance varies smoothly (sinusoids, no hard edges), so a
    screen-space bilinear lookup can reproduce the exact mirror image away from the
    wall's silhouette and the floor/wall seam.
    """
    return {
        "type": "scene",
        "sensor": _sensor(mi, (0, 1.0, 3.0), (0, 0.55, -3.0), 50),
        "floor-bsdf": _metal(alpha, (0.9, 0.9, 0.9)),
        "floor": _floor(mi, 6, "floor-bsdf", center=(0, 0)),
        "wall": _rect(mi, (0, 1.0, -3.0), (1.6, 1.0, 1),
                      bsdf={"type": "diffuse", "reflectance": _smooth_wall_texture(mi)}),
        "sun": {"type": "directional", "direction": [0.0, -0.3, -1.0],
                "irradiance": {"type": "rgb", "value": [3.0, 3.0, 3.0]}},
    }


def scene_occluders(mi, alpha=0.0):
    """First-hit check: boxes at several distances in front of a checkered back wall, over a
    mirror floor, lit by a point light; everything the floor reflects is on screen.

    The reflected rays pass over the boxes' footprints on their way to the wall, so a march
    whose step jumps from in front of a box to over the wall behind it, and whose bisection
    then converges to the later crossing, takes the wall where the box is. With alpha 0 the
    exact mirror hit of every floor pixel is a ray cast (`testing.mirror.exact_mirror_hits`).
    """
    box = lambda rgb: _diffuse(rgb)   # noqa: E731
    return {
        "type": "scene",
        "sensor": _sensor(mi, (0, 1.1, 3.2), (0, 0.55, -3.0), 55),
        "floor-bsdf": _metal(alpha, (0.9, 0.8, 0.45)),                  # gold-ish, F0 'none'
        "floor": _floor(mi, 8, "floor-bsdf", center=(0, -1)),
        "wall": _rect(mi, (0, 1.5, -4.0), (3.0, 1.5, 1),
                      bsdf=_checker(mi, (0.85, 0.85, 0.8), (0.15, 0.2, 0.5), 12, 6)),
        "box-near": _box(mi, (-0.9, 0.25, 0.2), (0.22, 0.25, 0.22), box((0.8, 0.2, 0.15))),
        "box-mid": _box(mi, (0.55, 0.45, -1.4), (0.3, 0.45, 0.3), box((0.2, 0.7, 0.25))),
        "box-far": _box(mi, (-0.35, 0.6, -3.0), (0.45, 0.6, 0.3), box((0.85, 0.75, 0.2))),
        "box-thin": _box(mi, (1.5, 0.7, -2.4), (0.08, 0.7, 0.08), box((0.9, 0.9, 0.9))),
        "light": {"type": "point", "position": [0.5, 3.0, 1.5],
                  "intensity": {"type": "rgb", "value": [18.0, 17.0, 15.0]}},
    }


# Veach's multiple-importance-sampling scene (thesis, fig. 9.2), rebuilt from its published
# numbers (the Mitsuba test scene's plate corners, materials, emitters and camera): four
# glossy plates of increasing roughness tilted toward the camera, four spherical lights of
# decreasing size and increasing radiance (equal power) behind them, a grey floor and wall.
VEACH_PLATES = (  # (y, z) of the two long edges of each 8-wide plate (x from -4 to 4), GGX alpha
    ((-2.70651, 0.25609), (-2.08375, -0.526323), 0.005),
    ((-3.28825, 1.36972), (-2.83856, 0.476536), 0.02),
    ((-3.73096, 2.70046), (-3.43378, 1.74564), 0.05),
    ((-3.99615, 4.0667), (-3.82069, 3.08221), 0.1))
VEACH_LIGHTS = (((-3.75, 0, 0), 0.03333, 901.803), ((-1.25, 0, 0), 0.1, 100.0),
                ((1.25, 0, 0), 0.3, 11.1111), ((3.75, 0, 0), 0.9, 1.23457))


def _plate(mi, a, b, bsdf):
    """A rectangle spanning x in [-4, 4] between the edges a = (y, z) and b = (y, z), facing +z."""
    ay, az = a
    by, bz = b
    c = np.array([0.0, 0.5 * (ay + by), 0.5 * (az + bz)])
    v = 0.5 * np.array([0.0, by - ay, bz - az])
    n = np.cross([1.0, 0.0, 0.0], v)
    n /= np.linalg.norm(n)
    if n[2] < 0:               # face the camera (+z side)
        v, n = -v, -n
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = [4.0, 0, 0], v, n, c
    return {"type": "rectangle", "to_world": mi.ScalarTransform4f(m.tolist()), "bsdf": bsdf}


def scene_veach_plates(mi, alpha=None):
    """Veach's MIS scene from its published numbers; `alpha` (if given) sets every plate's."""
    d = {"type": "scene",
         # fov 28 deg on the smaller (vertical) axis of 768x512 = 41.01 deg horizontally
         "sensor": _sensor(mi, (0, 2, 15), (0, -2, 2.5), 41.01, res=(768, 512)),
         "floor": _rect(mi, (0, -4.14615, 0), (10, 10, 1), (1, 0, 0), -90.0, bsdf=_diffuse((0.4, 0.4, 0.4))),
         "back-wall": _rect(mi, (0, 0, -2), (10, 10, 1), bsdf=_diffuse((0.4, 0.4, 0.4))),
         "top-light": {"type": "sphere", "center": [10, 10, 4], "radius": 0.5,
                       "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [800, 800, 800]}}}}
    for i, (a, b, plate_alpha) in enumerate(VEACH_PLATES, 1):
        d[f"plate{i}-bsdf"] = {"type": "roughplastic", "distribution": "ggx",
                               "alpha": plate_alpha if alpha is None else alpha, "int_ior": 2.0,
                               "diffuse_reflectance": {"type": "rgb", "value": [0.07, 0.09, 0.13]}}
        d[f"plate{i}"] = _plate(mi, a, b, {"type": "ref", "id": f"plate{i}-bsdf"})
    for i, (c, r, radiance) in enumerate(VEACH_LIGHTS, 1):
        d[f"light{i}"] = {"type": "sphere", "center": list(c), "radius": r,
                          "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [radiance] * 3}}}
    return d


def scene_look_down(mi, alpha=0.1):
    """The camera looks steeply down at a glossy floor: reflected geometry is off screen."""
    d = scene_spheres(mi, alpha)
    d["sensor"] = _sensor(mi, (0.5, 4.5, 1.8), (0, 0, -0.6), 55)
    return d


DOME_CENTRE = (0.0, 3.0, 3.0)     # the camera of `dome` (and so its default probe point)
DOME_RADIUS = 40.0


def scene_dome(mi, alpha=0.1):
    """Probe check: the camera looks down at a wide glossy floor under a lit, smoothly textured
    diffuse dome centred on it. Every reflection is off screen (on the dome), and the dome is
    diffuse, so the probe sees exactly the radiance the reflected rays gather."""
    return {
        "type": "scene",
        "sensor": _sensor(mi, DOME_CENTRE, (0, 0, -0.5), 50),
        "floor-bsdf": _metal(alpha, (0.8, 0.8, 0.8)),
        "floor": _floor(mi, 30, "floor-bsdf"),
        "dome": {"type": "sphere", "center": list(DOME_CENTRE), "radius": DOME_RADIUS, "flip_normals": True,
                 "bsdf": {"type": "diffuse", "reflectance": _smooth_wall_texture(mi)}},
        "light": {"type": "point", "position": [0.0, 30.0, 0.0],
                  "intensity": {"type": "rgb", "value": [5000.0, 5000.0, 5000.0]}},
    }


def _roughness_texture(mi, n=64):
    """Stripes of GGX alpha from 0.01 (left) to 0.5 (right), in u."""
    u = (np.arange(n) + 0.5) / n
    alpha = 0.01 + (0.5 - 0.01) * np.floor(u * 8) / 7
    data = np.tile(alpha[None, :, None], (n, 1, 1)).astype(np.float32)
    return {"type": "bitmap", "bitmap": mi.Bitmap(data), "raw": True,
            "filter_type": "nearest", "wrap_mode": "clamp"}


def scene_roughness_map(mi, alpha=None):
    """A floor whose GGX alpha varies in stripes (0.01 .. 0.5) through a texture."""
    d = scene_spheres(mi, 0.1)
    d["floor-bsdf"] = {"type": "roughconductor", "distribution": "ggx", "material": "none",
                       "alpha": _roughness_texture(mi),
                       "specular_reflectance": {"type": "rgb", "value": [0.75, 0.75, 0.75]}}
    return d


@dataclass(frozen=True)
class BuiltinScene:
    name: str
    factory: Callable
    roughness_keys: tuple[str, ...]   # stable keys set by --roughness
    description: str
    onscreen_reflections: bool = True  # False: nothing reflected is on screen (no march to check)
    content: str = "flat"              # content class (content.CONTENT_CLASSES): what its surfaces carry
    roughness_arg: bool = False        # --roughness goes to factory(mi, alpha) (a roughness map scaled by it)
    assets: bool = False               # reads ../shared/scenes/assets (absent there: an SSCTError)
    library: str = "core"              # "core": the CI cases' library (MARCH_SCENES); "content": real content

    @property
    def has_roughness_axis(self) -> bool:
        """--roughness sets this scene's glossy roughness (keys or the factory's alpha)."""
        return bool(self.roughness_keys) or self.roughness_arg



BUILTIN: dict[str, BuiltinScene] = {s.name: s for s in [
    BuiltinScene("spheres", scene_spheres, ("floor-bsdf.alpha",),
                 "coloured diffuse spheres and boxes on a glossy floor"),
    BuiltinScene("cbox-glossy", scene_cbox_glossy, ("floor-bsdf.alpha", "metal-bsdf.alpha"),
                 "Cornell box, glossy plastic floor, one rough aluminium box"),
    BuiltinScene("corridor", scene_corridor, ("floor-bsdf.alpha",),
                 "long corridor, glossy floor, thin columns, far depth range"),
    BuiltinScene("mirror-wall", scene_mirror_wall, ("floor-bsdf.alpha",),
                 "glossy floor facing a smoothly textured wall: exact mirror reflection at alpha -> 0"),
    BuiltinScene("occluders", scene_occluders, ("floor-bsdf.alpha",),
                 "boxes at several distances before a checkered wall over a mirror floor: first-hit check"),
    BuiltinScene("veach-plates", scene_veach_plates,
                 ("plate1-bsdf.alpha", "plate2-bsdf.alpha", "plate3-bsdf.alpha", "plate4-bsdf.alpha"),
                 "Veach's MIS plates rebuilt from the published numbers (no file needed)"),
    BuiltinScene("look-down", scene_look_down, ("floor-bsdf.alpha",),
                 "camera looks down at a glossy floor: reflections mostly off screen"),
    BuiltinScene("dome", scene_dome, ("floor-bsdf.alpha",),
                 "camera looks down at a glossy floor under a lit textured dome: every reflection off screen",
                 onscreen_reflections=False),
    BuiltinScene("roughness-map", scene_roughness_map, (),
                 "floor whose GGX alpha varies through a texture (0.01 .. 0.5)"),
    BuiltinScene("gallery", _c.scene_gallery, ("floor-bsdf.alpha",),
                 "photographs on brick walls, photo-textured boxes, rough metal floor", content="textured",
                 library="content"),
    BuiltinScene("puddles", _c.scene_puddles, (),
                 "normal-mapped stone floor with flat puddles (alpha / 10 there: a matching roughness map)",
                 content="normal-mapped", roughness_arg=True, library="content"),
    BuiltinScene("railing", _c.scene_railing, ("floor-bsdf.alpha",),
                 "2 cm bars, a slat grate and an alpha-tested leaf cut-out before a sunlit white wall",
                 content="thin", library="content"),
    BuiltinScene("window", _c.scene_window, ("floor-bsdf.alpha",),
                 "dim room, a window onto a sunlit facade (radiance ~15 against ~0.05) over a glossy floor",
                 content="hdr", library="content"),
    BuiltinScene("outdoor", _c.scene_outdoor, ("ground-bsdf.alpha",),
                 "wet plaza under Mitsuba's sunsky: brick and photo-clad buildings", content="outdoor",
                 library="content"),
    BuiltinScene("market", _m.scene_market, ("floor-bsdf.alpha",),
                 "photo-textured crates at several depths on a rough metal floor", content="textured",
                 library="content"),
    BuiltinScene("murals", _m.scene_murals, ("floor-bsdf.alpha",),
                 "a wall of photographs seen at a grazing angle down a corridor", content="textured",
                 library="content"),
    BuiltinScene("fence", _m.scene_fence, ("floor-bsdf.alpha",),
                 "a 6 mm wire fence before a sunlit wall and a bright sky", content="thin", library="content"),
    BuiltinScene("poles", _m.scene_poles, ("floor-bsdf.alpha",),
                 "a grove of 1.5 cm poles at 1-5 m before a brick wall", content="thin", library="content"),
    BuiltinScene("spotlights", _m.scene_spotlights, ("floor-bsdf.alpha",),
                 "dark room, three spotlights' bright pools on its back wall", content="hdr", library="content"),
    BuiltinScene("skylight", _m.scene_skylight, ("floor-bsdf.alpha",),
                 "closed room, the sun through a ceiling opening on its back wall", content="hdr",
                 library="content"),
    BuiltinScene("street", _m.scene_street, ("ground-bsdf.alpha",),
                 "street canyon under Mitsuba's sunsky, low sun, wet road", content="outdoor", library="content"),
    BuiltinScene("courtyard", _m.scene_courtyard, ("ground-bsdf.alpha",),
                 "courtyard under Mitsuba's sunsky, high sun, photographs on its walls", content="outdoor",
                 library="content"),
    BuiltinScene("ripples", _m.scene_ripples, (),
                 "metal floor with baked rain-ripple normals reflecting a facade", content="normal-mapped",
                 roughness_arg=True, library="content"),
    BuiltinScene("assets-tiles", _c.scene_assets_tiles, (),
                 "real assets: photographed normal-mapped tiles, the scanned bunny, wood, a leaf cut-out, "
                 "museum HDR", content="normal-mapped", roughness_arg=True, assets=True, library="content"),
]}


# the built-in scenes whose reflections the screen-space march can find (tests, CI cases)
MARCH_SCENES: tuple[str, ...] = tuple(n for n, s in BUILTIN.items()
                                      if s.onscreen_reflections and s.library == "core")
CORE_SCENES: tuple[str, ...] = tuple(n for n, s in BUILTIN.items() if s.library == "core")
CONTENT_SCENES: tuple[str, ...] = tuple(n for n, s in BUILTIN.items() if s.library == "content")


def content_class(source: str) -> str:
    """The content class of a scene (`content.CONTENT_CLASSES`); 'user' for a scene file."""
    return BUILTIN[source].content if source in BUILTIN else "user"


def assets_missing(source: str) -> str | None:
    """Why a built-in that reads ../shared/scenes/assets cannot load here (None: it can)."""
    if source not in BUILTIN or not BUILTIN[source].assets:
        return None
    d = _c.assets_dir()
    return None if d.is_dir() else f"scene {source}: skipped, it reads {d.name}/ of ../shared/scenes, absent here"

