"""Synthetic GBuffers of known geometry, for tests/test_trace.py, tests/test_skips.py,
tests/stress and bench/precision.py.

Every GBuffer is built directly in view space: to_world = identity is a camera at the origin
looking along +z with x left, y up. Pixel (px, py) looks along
d = ((1 - 2 px / W) tan_x, (1 - 2 py / H) tan_y, 1), so a point's depth is its ray parameter.
Import after `ssct_drjit.use_variant()` (like the ssct_drjit modules it builds on).
"""
from __future__ import annotations

import numpy as np

from ssct_drjit.gbuffer.camera import Camera
from ssct_drjit.gbuffer import GBuffer

WALL_Z = 5.0        # plane_and_wall's wall z = 5 ...
FLOOR_Y = -1.0      # ... behind its floor y = -1


def camera(W, H, fov=60.0, near=0.05, far=100.0):
    return Camera(np.eye(4), float(fov), float(near), float(far), int(W), int(H))


def make(cam, depth, normal, direct, glossy, rough, f0=None, emission=None, albedo=None,
         dtype=np.float32):
    """A GBuffer from arrays (cast to `dtype`; float16 gives a half-precision GBuffer);
    f0, emission and albedo default to 0 (each its own array)."""
    z3 = np.zeros(np.shape(depth) + (3,))

    def a(x):
        with np.errstate(over="ignore"):          # float16: values above 65504 become inf on purpose
            return np.asarray(z3 if x is None else x).astype(dtype)
    with np.errstate(over="ignore"):
        return GBuffer(depth=np.asarray(depth).astype(dtype), normal=a(normal), emission=a(emission),
                       direct=a(direct), glossy_albedo=a(glossy), f0=a(f0), albedo=a(albedo),
                       roughness=np.asarray(rough).astype(dtype), camera=cam)


def pixel_dirs(cam):
    """(x, y) of every pixel's view direction d = (x, y, 1)."""
    px, py = cam.pixel_grid()
    return (1 - 2 * px / cam.width) * cam.tan_half_fov_x, (1 - 2 * py / cam.height) * cam.tan_half_fov_y


def texture(x, y):
    """Smooth RGB texture of a wall as a function of view-space (x, y)."""
    return np.stack([0.5 + 0.4 * np.sin(1.3 * x) * np.cos(1.1 * y),
                     0.5 + 0.3 * np.cos(0.9 * x + 0.5 * y),
                     0.3 + 0.2 * np.sin(0.7 * y)], axis=-1)


def floor_wall(W=16, H=12, fov=60.0, rough=0.1, floor_y=FLOOR_Y, wall_z=WALL_Z, near=0.05, far=100.0,
               wall_glossy=0.2, wall_rough=0.3, f0=0.04):
    """A glossy floor y = floor_y (albedo (0.5, 0.6, 0.7), roughness `rough`) in front of a
    textured wall z = wall_z (glossy albedo `wall_glossy`, roughness `wall_rough` x `rough`);
    f0 `f0` everywhere."""
    cam = camera(W, H, fov, near, far)
    dx, dy = pixel_dirs(cam)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(dy < 0, floor_y / dy, np.inf)
    floor = t_floor < wall_z
    depth = np.where(floor, t_floor, wall_z)
    normal = np.where(floor[..., None], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0])
    direct = np.where(floor[..., None], [0.1, 0.15, 0.2], texture(dx * depth, dy * depth))
    glossy = np.where(floor[..., None], [0.5, 0.6, 0.7], wall_glossy)
    return make(cam, depth, normal, direct, glossy, np.where(floor, rough, wall_rough * rough),
                f0=np.full(depth.shape + (3,), f0))


def plane_and_wall(W=64, H=64, rough=0.0):
    """floor_wall with a diffuse wall and f0 = 0: a glossy floor y = -1 before a wall z = 5."""
    return floor_wall(W, H, rough=rough, wall_glossy=0.0, wall_rough=0.0, f0=0.0)


def facing_wall(W, H, depth=4.0, glossy=1.0, rough=0.0):
    """A wall z = `depth` facing the camera (direct 1): every mirror ray heads back toward the
    camera / near plane."""
    return make(camera(W, H), np.full((H, W), depth), np.tile([0.0, 0.0, -1.0], (H, W, 1)),
                np.ones((H, W, 3)), np.full((H, W, 3), glossy), np.full((H, W), rough))


def depth_range(W=16, H=12):
    """floor_wall with depths from 1e-4 to 1e6 in one frame (log-spaced per column, noisy)."""
    g = floor_wall(W, H, near=1e-5, far=1e7)
    col = np.logspace(-4, 6, W)
    g.depth[:] = (col[None, :] * (1 + 0.3 * np.random.default_rng(2).random((H, W)))).astype(np.float32)
    g.depth[0, 0], g.depth[-1, -1] = 1e-4, 1e6
    return g


BOXES = [  # (lo, hi, rgb, glossy albedo) in view space
    ((-50, -1.5, 0.1), (50, -1.0, 60), (0.3, 0.3, 0.35), 0.6),      # floor, top face y = -1
    ((-50, -1.5, 6.0), (50, 2.0, 7.0), (0.9, 0.7, 0.5), 0.0),       # back wall, sky above y = 2
    ((-0.6, -1.0, 2.5), (0.6, 0.1, 3.4), (0.2, 0.8, 0.3), 0.3),     # cube
    ((1.3, -1.0, 3.6), (2.3, 0.9, 4.4), (0.8, 0.2, 0.2), 0.4),      # pillar
]


def box_scene(W=48, H=32, rough_scale=0.5):
    """Floor, a wall with sky above it and two boxes: depth discontinuities, sky, varying roughness."""
    cam = camera(W, H, fov=70.0)
    dx, dy = pixel_dirs(cam)
    d = np.stack([dx, dy, np.ones_like(dx)], axis=-1)
    depth = np.full(dx.shape, np.inf)
    normal = np.zeros(d.shape)
    direct = np.zeros(d.shape)
    glossy = np.zeros(d.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        for lo, hi, rgb, ga in BOXES:
            lo, hi = np.array(lo, float), np.array(hi, float)
            t1, t2 = lo / d, hi / d
            tmin, tmax = np.minimum(t1, t2), np.maximum(t1, t2)
            t_in, axis = tmin.max(-1), tmin.argmax(-1)
            hit = (t_in <= tmax.min(-1)) & (t_in > 0) & (t_in < depth)
            depth = np.where(hit, t_in, depth)
            n = np.zeros(d.shape)
            np.put_along_axis(n, axis[..., None], -np.sign(np.take_along_axis(d, axis[..., None], -1)), -1)
            p = d * t_in[..., None]
            tex = 0.75 + 0.25 * np.sin(2.0 * p[..., 0] + 1.5 * p[..., 1] + 0.7 * p[..., 2])
            normal = np.where(hit[..., None], n, normal)
            direct = np.where(hit[..., None], np.array(rgb) * tex[..., None], direct)
            glossy = np.where(hit[..., None], ga, glossy)
    p = d * np.where(np.isfinite(depth), depth, 0)[..., None]
    rough = rough_scale * 0.5 * (1 + np.sin(1.7 * p[..., 0] + p[..., 2]))
    return make(cam, depth, normal, direct, glossy, np.where(glossy.max(-1) > 0, rough, 0))


def half_occluded(W=64, H=48, rough=0.3, z_occ=3.0, z_wall=6.0):
    """A mirror-white glossy floor y = -1 (glossy albedo 1, direct 0, roughness `rough`)
    before a red board z = z_occ that fills the left half of the view (x > 0) and a blue wall
    z = z_wall behind the right half: the lobe of a floor pixel on the centre column, in
    front of the board, is half occluded by the board (red share 0.5 by symmetry), the rest
    reaches the wall."""
    cam = camera(W, H)
    dx, dy = pixel_dirs(cam)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(dy < 0, FLOOR_Y / dy, np.inf)
    left = dx > 0
    z_back = np.where(left, z_occ, z_wall)
    floor = t_floor < z_back
    depth = np.where(floor, t_floor, z_back)
    normal = np.where(floor[..., None], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0])
    colour = np.where(left[..., None], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    direct = np.where(floor[..., None], 0.0, colour)
    glossy = np.where(floor, 1.0, 0.0)[..., None] * np.ones(3)
    return make(cam, depth, normal, direct, glossy, np.where(floor, rough, 0.0))


EDGE_COLOURS = (np.array([1.0, 0.2, 0.1]), np.array([0.1, 0.2, 1.0]))


def moving_edge(W, H, e: float, rough: float):
    """floor_wall with a diffuse wall whose colour changes from EDGE_COLOURS[0] to [1] at view
    x = e, box-filtered over each pixel's width on the wall (so the edge moves smoothly with e,
    not in whole pixels)."""
    g = floor_wall(W, H, rough=rough, wall_glossy=0.0, wall_rough=0.0, f0=0.0)
    dx, _ = pixel_dirs(g.camera)
    wall = g.normal[..., 2] < 0
    pixel_width = 2 * g.camera.tan_half_fov_x * g.depth / g.camera.width
    c = np.clip((e - dx * g.depth) / pixel_width + 0.5, 0.0, 1.0)[..., None]
    g.direct[wall] = (c * EDGE_COLOURS[0] + (1 - c) * EDGE_COLOURS[1])[wall]
    return g

