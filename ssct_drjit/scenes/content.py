"""Built-in scenes with the content users render: photographs and photographed
textures, a normal-mapped floor with a matching roughness map, thin geometry and an alpha
cut-out before a bright background, a sunlit window (radiance far above 1), an outdoor scene
under Mitsuba's `sunsky`; and a set built on the real assets in ../shared/scenes/assets.

Everything is built in code. Photographs come from scikit-image's wheel (`PHOTOS`, each with
its licence). A normal map is baked into a grid mesh's vertex normals, and an alpha-tested
cut-out (opacity >= 0.5) into the quads of its opaque texels: Mitsuba's shading normal and
hit are then what the GBuffer exports and what the reference integrates, the same surface.
(Mitsuba's `normalmap` and `mask` BSDF wrappers are not read through by the export: see
`loading.unsupported_bsdfs`.)
"""
from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np

from .shapes import _box, _diffuse, _floor, _metal, _rect, _sensor

# scikit-image's photographs and textures this module uses, with their licences (skimage.data docs)
PHOTOS = {
    "astronaut": "NASA, public domain",
    "coffee": "Rachel Michetti, CC0",
    "chelsea": "Stefan van der Walt, CC0",
    "rocket": "SpaceX, public domain",
    "hubble_deep_field": "NASA, public domain",
    "brick": "CC0Textures (Bricks25), CC0",
    "gravel": "CC0Textures (Gravel04), CC0",
    "grass": "linolafett (DeviantArt), CC0",
}
CONTENT_CLASSES = ("flat", "textured", "normal-mapped", "thin", "hdr", "outdoor")   # BuiltinScene.content


def assets_dir() -> Path:
    """../shared/scenes/assets beside the repository ($SSCT_SHARED_DIR/scenes/assets if set)."""
    import os
    shared = os.environ.get("SSCT_SHARED_DIR") or Path(__file__).resolve().parents[3] / "shared"
    return Path(shared) / "scenes" / "assets"


def srgb_to_linear(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, np.float64)
    return np.where(a <= 0.04045, a / 12.92, ((a + 0.055) / 1.055) ** 2.4)


def _resize(img: np.ndarray, size: int) -> np.ndarray:
    """Box-filtered downsizing to at most `size` pixels on the longer side (float)."""
    img = np.asarray(img, np.float64)
    f = max(1, int(math.ceil(max(img.shape[:2]) / size)))
    h, w = (img.shape[0] // f) * f, (img.shape[1] // f) * f
    img = img[:h, :w]
    return img.reshape(h // f, f, w // f, f, *img.shape[2:]).mean(axis=(1, 3))


@functools.lru_cache(maxsize=32)
def _photo(name: str, size: int, tint: tuple, scale: float) -> np.ndarray:
    import skimage.data
    img = getattr(skimage.data, name)()
    img = _resize(img, size) / 255.0
    if img.ndim == 2:
        img = img[..., None] * np.asarray(tint)[None, None, :]
    out = (scale * srgb_to_linear(img[..., :3])).astype(np.float32)
    out.setflags(write=False)
    return out


def photo(name: str, size: int = 256, tint=(1.0, 1.0, 1.0), scale: float = 0.85) -> np.ndarray:
    """A scikit-image photograph (`PHOTOS`) as linear RGB reflectance in [0, scale] (grey
    ones tinted), at most `size` pixels on its longer side, row 0 at the top."""
    if name not in PHOTOS:
        raise KeyError(name)
    return _photo(name, int(size), tuple(float(t) for t in tint), float(scale))


def _bitmap(mi, rgb: np.ndarray, flip: bool = True, raw: bool = False, wrap: str = "clamp"):
    """A bilinear bitmap texture of an image whose row 0 is its top (Mitsuba's v runs up)."""
    data = np.ascontiguousarray(rgb[::-1] if flip else rgb, dtype=np.float32)
    return {"type": "bitmap", "bitmap": mi.Bitmap(data), "raw": raw, "filter_type": "bilinear",
            "wrap_mode": wrap}


def _textured(mi, rgb: np.ndarray, wrap: str = "clamp", repeat=(1, 1)):
    d = {"type": "diffuse", "reflectance": _bitmap(mi, rgb, wrap=wrap)}
    if repeat != (1, 1):
        d["reflectance"]["to_uv"] = mi.ScalarTransform4f().scale([repeat[0], repeat[1], 1])
    return d


def _picture(mi, name, center, width, axis=None, angle=0.0):
    """A photograph on a rectangle of `width` metres (its aspect kept), facing +z before the
    rotation."""
    img = photo(name)
    h = width * img.shape[0] / img.shape[1]
    return _rect(mi, center, (width / 2, h / 2, 1), axis, angle, bsdf=_textured(mi, img))


# --------------------------------------------------------------------------- meshes in code

def mesh(mi, name: str, positions, faces, normals=None, texcoords=None, bsdf: dict | None = None):
    """A Mitsuba triangle mesh from arrays (world space), with its BSDF (a dict)."""
    positions = np.asarray(positions, np.float32).reshape(-1, 3)
    faces = np.asarray(faces, np.uint32).reshape(-1, 3)
    props = mi.Properties()
    if bsdf is not None:
        props["bsdf"] = mi.load_dict(bsdf)
    m = mi.Mesh(name, vertex_count=len(positions), face_count=len(faces), props=props,
                has_vertex_normals=normals is not None, has_vertex_texcoords=texcoords is not None)
    p = mi.traverse(m)
    p["vertex_positions"] = mi.Float(positions.ravel())
    p["faces"] = mi.UInt32(faces.ravel())
    if normals is not None:
        p["vertex_normals"] = mi.Float(np.asarray(normals, np.float32).ravel())
    if texcoords is not None:
        p["vertex_texcoords"] = mi.Float(np.asarray(texcoords, np.float32).ravel())
    p.update()
    return m


def grid_floor(mi, name: str, size_x: float, size_z: float, normal_map: np.ndarray, bsdf: dict,
               center=(0.0, 0.0, 0.0), strength: float = 1.0):
    """A floor in the y = center.y plane as a grid mesh with one vertex per texel of
    `normal_map` (HxWx3 tangent-space normals, z up, row 0 at the far edge -z), whose vertex
    normals are the map's (tilted by `strength`): a normal map baked into the shading normals.
    uv = (x, far..near) over the floor, as a texture on it expects."""
    nm = np.asarray(normal_map, np.float64)
    h, w = nm.shape[:2]
    u = np.linspace(0.0, 1.0, w)
    v = np.linspace(0.0, 1.0, h)
    uu, vv = np.meshgrid(u, v)
    x = center[0] + (uu - 0.5) * size_x
    z = center[2] + (vv - 0.5) * size_z
    pos = np.stack([x, np.full_like(x, center[1]), z], -1).reshape(-1, 3)
    t = nm.reshape(-1, 3).copy()
    t[:, :2] *= strength
    # tangent space (t = +x, b = -z, n = +y): world = (tx, nz, -ty)
    nrm = np.stack([t[:, 0], t[:, 2], -t[:, 1]], -1)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    tex = np.stack([uu, 1.0 - vv], -1).reshape(-1, 2)
    i = np.arange(h * w).reshape(h, w)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    faces = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)])   # facing +y
    return mesh(mi, name, pos, faces, nrm, tex, bsdf)


def cutout(mi, name: str, opacity: np.ndarray, center, width: float, bsdf: dict, threshold: float = 0.5):
    """An alpha-tested cut-out: one quad per texel of `opacity` (HxW in [0, 1], row 0 at the
    top) at or above `threshold`, on a rectangle `width` metres wide in the plane z = center.z,
    facing +z. What a rasteriser's alpha test keeps, as geometry."""
    op = np.asarray(opacity, np.float64)
    h, w = op.shape
    px = width / w
    rows, cols = np.nonzero(op >= threshold)
    x0 = center[0] - width / 2 + cols * px
    y0 = center[1] + (h / 2 - rows - 1) * px
    z = np.full_like(x0, center[2], dtype=np.float64)
    corners = [(0, 0), (1, 0), (1, 1), (0, 1)]
    pos = np.stack([np.stack([x0 + dx * px, y0 + dy * px, z], -1) for dx, dy in corners], 1).reshape(-1, 3)
    k = np.arange(len(x0))[:, None] * 4
    faces = np.concatenate([k + [0, 1, 2], k + [0, 2, 3]], 0)
    return mesh(mi, name, pos, faces, None, None, bsdf)


# --------------------------------------------------------------------------- procedural maps

def _value_noise(shape, cells: int, seed: int) -> np.ndarray:
    """Smooth value noise in [0, 1] (bicubic-smoothstep interpolation of a random lattice)."""
    rng = np.random.default_rng(seed)
    lat = rng.random((cells + 1, cells + 1))
    y = np.linspace(0, cells, shape[0], endpoint=False)
    x = np.linspace(0, cells, shape[1], endpoint=False)
    yi, xi = np.floor(y).astype(int), np.floor(x).astype(int)
    fy, fx = y - yi, x - xi
    sy, sx = fy * fy * (3 - 2 * fy), fx * fx * (3 - 2 * fx)
    a = lat[yi][:, xi]
    b = lat[yi][:, xi + 1]
    c = lat[yi + 1][:, xi]
    d = lat[yi + 1][:, xi + 1]
    top = a + (b - a) * sx[None, :]
    bot = c + (d - c) * sx[None, :]
    return top + (bot - top) * sy[:, None]


def puddle_maps(n: int = 192, seed: int = 38):
    """(wet, height): the puddles' mask (1 in water, 0 on stone, smooth at the shore) and the
    stones' height field (0 in water), n x n."""
    wet = _value_noise((n, n), 5, seed)
    wet = np.clip((wet - 0.55) / 0.08, 0.0, 1.0)
    height = 0.6 * _value_noise((n, n), 24, seed + 1) + 0.4 * _value_noise((n, n), 60, seed + 2)
    return wet, height * (1.0 - wet)


def normals_from_height(height: np.ndarray, bump: float) -> np.ndarray:
    """Tangent-space normals (z up) of a height field with `bump` height per texel step."""
    gy, gx = np.gradient(height * bump)
    n = np.stack([-gx, gy, np.ones_like(gx)], -1)     # row 0 is the far edge: +v runs toward -row
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def leaves_mask(n: int = 160, count: int = 70, seed: int = 7) -> np.ndarray:
    """Opacity of a spray of leaves (ellipses on thin stems), n x n in {0, 1}, row 0 at the top."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:n, 0:n] / n
    op = np.zeros((n, n))
    for _ in range(count):
        cx, cy = rng.uniform(0.05, 0.95), rng.uniform(0.05, 0.9)
        ang = rng.uniform(0, math.pi)
        a, b = rng.uniform(0.035, 0.07), rng.uniform(0.012, 0.025)
        dx, dy = xx - cx, yy - cy
        u = dx * math.cos(ang) + dy * math.sin(ang)
        v = -dx * math.sin(ang) + dy * math.cos(ang)
        op[(u / a) ** 2 + (v / b) ** 2 <= 1.0] = 1.0
    for k in range(5):                                  # stems
        x = 0.1 + 0.2 * k + 0.03 * np.sin(6 * yy[:, 0] + k)
        op[np.abs(xx - x[:, None]) < 0.004] = 1.0
    return op


# --------------------------------------------------------------------------- the scenes

def scene_gallery(mi, alpha=0.1):
    """Textured interior: photographs on brick walls and a photo-textured box over a rough
    metal floor, lit by a ceiling light and a sun through the open side."""
    brick = photo("brick", tint=(0.75, 0.45, 0.35))
    return {
        "type": "scene",
        "sensor": _sensor(mi, (0.3, 1.3, 3.2), (0, 0.9, -3.0), 60),
        "floor-bsdf": _metal(alpha, (0.85, 0.85, 0.85)),
        "floor": _floor(mi, 6, "floor-bsdf", center=(0, -0.5)),
        "back-wall": _rect(mi, (0, 1.5, -3.0), (3.0, 1.5, 1), bsdf=_textured(mi, brick, "repeat", (3, 2))),
        "left-wall": _rect(mi, (-2.2, 1.5, -0.5), (3.5, 1.5, 1), (0, 1, 0), 90.0,
                           bsdf=_textured(mi, brick, "repeat", (4, 2))),
        "astronaut": _picture(mi, "astronaut", (-1.2, 1.3, -2.98), 1.0),
        "coffee": _picture(mi, "coffee", (0.3, 1.2, -2.98), 1.1),
        "chelsea": _picture(mi, "chelsea", (1.6, 1.4, -2.98), 0.9),
        "rocket": _picture(mi, "rocket", (-2.18, 1.2, -1.0), 1.4, (0, 1, 0), 90.0),
        "hubble-box": _box(mi, (0.9, 0.35, -1.6), (0.35, 0.35, 0.35),
                           _textured(mi, photo("hubble_deep_field", scale=1.0))),
        "gravel-box": _box(mi, (-0.8, 0.25, -0.6), (0.25, 0.25, 0.25),
                           _textured(mi, photo("gravel", tint=(0.8, 0.75, 0.65)))),
        "ceiling-light": _rect(mi, (0, 2.9, -1.0), (0.8, 0.8, 1), (1, 0, 0), 90.0,
                               emitter={"type": "area", "radiance": {"type": "rgb", "value": [14, 14, 13]}}),
        "sun": {"type": "directional", "direction": [-0.4, -0.6, -0.7],
                "irradiance": {"type": "rgb", "value": [4.0, 3.8, 3.4]}},
    }


def scene_puddles(mi, alpha=0.2):
    """A normal-mapped stone floor with puddles: where it is wet the floor is flat and its GGX
    alpha is alpha / 10 (a matching roughness map, `puddle_maps`); on the stones the normals
    come from a height field and alpha is `alpha`. A brick facade, posters and boxes under a
    low sun are what it reflects."""
    wet, height = puddle_maps()
    normals = normals_from_height(height, bump=6.0)
    a_map = (alpha * (1.0 - 0.9 * wet)).astype(np.float32)[..., None]
    floor_bsdf = {"type": "roughconductor", "distribution": "ggx", "material": "none",
                  "alpha": {"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(a_map[::-1])), "raw": True,
                            "filter_type": "bilinear", "wrap_mode": "clamp"},
                  "specular_reflectance": {"type": "rgb", "value": [0.6, 0.6, 0.62]}}
    brick = photo("brick", tint=(0.8, 0.5, 0.4))
    return {
        "type": "scene",
        "sensor": _sensor(mi, (0, 1.2, 3.5), (0, 0.6, -3.0), 60),
        "floor": grid_floor(mi, "floor", 8.0, 10.0, normals, floor_bsdf, center=(0, 0, -1.0)),
        "facade": _rect(mi, (0, 2.0, -5.0), (4.0, 2.0, 1), bsdf=_textured(mi, brick, "repeat", (5, 3))),
        "poster-a": _picture(mi, "astronaut", (-1.6, 1.4, -4.97), 1.2),
        "poster-b": _picture(mi, "rocket", (1.4, 1.5, -4.97), 1.6),
        "crate": _box(mi, (-1.2, 0.3, -2.2), (0.3, 0.3, 0.3), _textured(mi, photo("gravel", tint=(0.7, 0.6, 0.4)))),
        "post": {"type": "cylinder", "p0": [1.0, 0, -1.5], "p1": [1.0, 1.6, -1.5], "radius": 0.05,
                 "bsdf": _diffuse((0.8, 0.2, 0.1))},
        "sun": {"type": "directional", "direction": [0.3, -0.5, -0.8],
                "irradiance": {"type": "rgb", "value": [6.0, 5.6, 5.0]}},
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": [0.08, 0.1, 0.14]}},
    }


def scene_railing(mi, alpha=0.1):
    """Thin geometry before a bright background: a railing of 2 cm bars, a grate of thin slats
    and an alpha-tested spray of leaves (`leaves_mask`, baked into quads) in front of a sunlit
    white wall, over a glossy floor."""
    d = {
        "type": "scene",
        "sensor": _sensor(mi, (0, 1.1, 3.0), (0, 0.8, -3.0), 55),
        "floor-bsdf": _metal(alpha, (0.8, 0.8, 0.8)),
        "floor": _floor(mi, 6, "floor-bsdf", center=(0, -1)),
        "wall": _rect(mi, (0, 2.0, -3.0), (3.0, 2.0, 1), bsdf=_diffuse((0.9, 0.9, 0.88))),
        "rail-top": _box(mi, (0, 1.0, -1.5), (1.6, 0.015, 0.015), _diffuse((0.1, 0.1, 0.12))),
        "leaves": cutout(mi, "leaves", leaves_mask(), (0.9, 1.2, -2.2), 1.4, _diffuse((0.15, 0.45, 0.1))),
        "sun": {"type": "directional", "direction": [0.2, -0.6, -0.8],
                "irradiance": {"type": "rgb", "value": [6.0, 5.8, 5.4]}},
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": [0.05, 0.06, 0.08]}},
    }
    for k in range(17):                                       # bars, 20 cm apart
        x = -1.6 + 0.2 * k
        d[f"bar-{k}"] = {"type": "cylinder", "p0": [x, 0, -1.5], "p1": [x, 1.0, -1.5], "radius": 0.01,
                         "bsdf": _diffuse((0.1, 0.1, 0.12))}
    for k in range(12):                                       # grate slats, 5 cm apart
        y = 0.15 + 0.05 * k
        d[f"slat-{k}"] = _box(mi, (-1.2, y, -2.4), (0.5, 0.006, 0.02), _diffuse((0.5, 0.5, 0.55)))
    return d


def scene_window(mi, alpha=0.1):
    """A dim room whose window shows a sunlit facade (direct radiance ~ 15, the room ~ 0.05):
    the bright opening and the sun patch on the side wall are what the glossy floor reflects."""
    brick = photo("brick", tint=(0.85, 0.6, 0.45))
    w = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.6, 0.6, 0.58]}}
    return {
        "type": "scene",
        "sensor": _sensor(mi, (0.4, 1.2, 3.0), (0, 1.0, -3.0), 60),
        "floor-bsdf": _metal(alpha, (0.8, 0.8, 0.8)),
        "floor": _floor(mi, 6, "floor-bsdf", center=(0, -0.5)),
        # the back wall at z = -3 around a window 1.6 x 1.2 m (x -0.8..0.8, y 0.8..2.0)
        "wall-left": _rect(mi, (-1.9, 1.5, -3.0), (1.1, 1.5, 1), bsdf=w),
        "wall-right": _rect(mi, (1.9, 1.5, -3.0), (1.1, 1.5, 1), bsdf=w),
        "wall-below": _rect(mi, (0, 0.4, -3.0), (0.8, 0.4, 1), bsdf=w),
        "wall-above": _rect(mi, (0, 2.5, -3.0), (0.8, 0.5, 1), bsdf=w),
        "side-wall": _rect(mi, (2.2, 1.5, -0.5), (3.0, 1.5, 1), (0, 1, 0), -90.0, bsdf=w),
        "ceiling": _rect(mi, (0, 3.0, -0.5), (3.0, 3.0, 1), (1, 0, 0), 90.0, bsdf=w),
        "facade": _rect(mi, (0, 2.0, -7.0), (4.0, 3.0, 1), bsdf=_textured(mi, brick, "repeat", (4, 3))),
        "sun": {"type": "directional", "direction": [0.1, -0.8, -0.5],     # over the ceiling onto the facade
                "irradiance": {"type": "rgb", "value": [60.0, 56.0, 48.0]}},
        "lamp": {"type": "point", "position": [-1.0, 2.5, 0.5],
                 "intensity": {"type": "rgb", "value": [0.8, 0.75, 0.6]}},
    }


def scene_outdoor(mi, alpha=0.1):
    """A plaza after rain under Mitsuba's `sunsky`: a glossy wet ground, brick and photo-clad
    buildings, a bench of thin slats."""
    brick = photo("brick", tint=(0.75, 0.5, 0.4))
    sun = np.array([0.5, 0.45, 0.75])
    return {
        "type": "scene",
        "sensor": _sensor(mi, (0, 1.5, 6.0), (0, 1.5, -6.0), 60, far=500.0),
        "ground-bsdf": _metal(alpha, (0.7, 0.7, 0.72)),
        "ground": _floor(mi, 30, "ground-bsdf", center=(0, -6)),
        "block-left": _box(mi, (-5.0, 4.0, -8.0), (2.5, 4.0, 3.0), _textured(mi, brick, "repeat", (3, 3))),
        "block-right": _box(mi, (5.0, 3.0, -9.0), (2.5, 3.0, 3.0), _textured(mi, photo("gravel", tint=(0.8, 0.8, 0.75)), "repeat", (2, 2))),
        "billboard": _picture(mi, "astronaut", (0.0, 2.5, -11.9), 4.0),
        "back": _rect(mi, (0, 4.0, -12.0), (3.0, 4.0, 1), bsdf=_textured(mi, brick, "repeat", (3, 4))),
        "kiosk": _box(mi, (1.5, 0.8, -4.0), (0.6, 0.8, 0.6), _textured(mi, photo("chelsea"))),
        "sky": {"type": "sunsky", "sun_direction": list(sun / np.linalg.norm(sun)), "turbidity": 3.0,
                "sun_scale": 1.0},
    }


# --------------------------------------------------------------------------- the real-asset set

def asset(name: str) -> Path:
    """A file of ../shared/scenes/assets (an SSCTError naming it where it is absent)."""
    from ..base.errors import SSCTError
    p = assets_dir() / name
    if not p.is_file():
        raise SSCTError(f"{name}: missing from ../shared/scenes/assets (the real-asset scenes read it "
                        "beside the repository, or from $SSCT_SHARED_DIR/scenes/assets)")
    return p


def _image(name: str, size: int) -> np.ndarray:
    import imageio.v3 as iio
    return _resize(iio.imread(asset(name)), size) / 255.0


def scene_assets_tiles(mi, alpha=0.1):
    """Real assets: the photographed tile floor with its normal map (baked into the floor's
    shading normals) as a rough plastic, the scanned Stanford bunny, a wood panel and a leaf
    cut-out (leaf_mask.png, alpha-tested), under the museum HDR environment and a sun."""
    tiles = srgb_to_linear(_image("floor_tiles.jpg", 256)).astype(np.float32)
    nm = _image("floor_tiles_normalmap.jpg", 160) * 2.0 - 1.0         # raw tangent-space normals
    nm /= np.linalg.norm(nm, axis=-1, keepdims=True)
    wood = srgb_to_linear(_image("wood.jpg", 256)).astype(np.float32)
    leaf = _image("leaf_mask.png", 241)
    leaf_op = leaf[..., 0] if leaf.ndim == 3 else leaf              # grey + alpha: the grey is the mask
    floor_bsdf = {"type": "roughplastic", "distribution": "ggx", "alpha": alpha, "int_ior": 1.5,
                  "diffuse_reflectance": _bitmap(mi, tiles, wrap="repeat")}
    floor_bsdf["diffuse_reflectance"]["to_uv"] = mi.ScalarTransform4f().scale([3, 3, 1])
    return {
        "type": "scene",
        "sensor": _sensor(mi, (0, 1.0, 3.0), (0, 0.5, -2.0), 55),
        "floor": grid_floor(mi, "floor", 6.0, 6.0, np.tile(nm, (3, 3, 1)), floor_bsdf, center=(0, 0, -1.0)),
        "bunny": {"type": "ply", "filename": str(asset("bunny.ply")),
                  "to_world": mi.ScalarTransform4f().translate([-0.5, -0.15, -1.3]) @ mi.ScalarTransform4f().scale(5.0),
                  "bsdf": _diffuse((0.8, 0.78, 0.72))},
        "wood-panel": _rect(mi, (0.3, 1.0, -3.5), (2.0, 1.0, 1), bsdf=_textured(mi, wood)),
        "leaves": cutout(mi, "leaves", leaf_op, (1.0, 0.8, -2.0), 1.0, _diffuse((0.2, 0.5, 0.12))),
        "env": {"type": "envmap", "filename": str(asset("museum.exr")), "scale": 1.0},
        "sun": {"type": "directional", "direction": [0.3, -0.7, -0.6],
                "irradiance": {"type": "rgb", "value": [3.0, 2.9, 2.7]}},
    }
