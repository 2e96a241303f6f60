"""The discontinuity mask: glossy pixels whose cone footprint at the hit
straddles a depth discontinuity of the GBuffer (the poster's "geometric discontinuities").

For a traced pixel with a hit: the hit's view point Q (the GBuffer's depth at the hit pixel),
the ray length t = |Q - P| from the pixel's point P, the cone's half-angle from its roughness
(`cone_half_angle`: the tracer's cone mappings, in numpy), and the footprint's radius
r = t tan(cone_angle) focal_px / Q.z pixels (at least half a pixel). The footprint straddles
a discontinuity where, over the square of side 2r around the hit (the at most 2 x 2 cells of
the min/max depth pyramid level whose cells are at least 2r wide), the largest depth exceeds
the smallest by more than DISCONTINUITY_RATIO of it, or sky meets a surface. Host numpy.
"""
from __future__ import annotations

import numpy as np

DISCONTINUITY_RATIO = 0.1      # max z / min z - 1 over the footprint above this: a discontinuity


def cone_half_angle(alpha, mapping: str = "ggx-energy", max_angle: float | None = None) -> np.ndarray:
    """`trace.cones` in numpy: the cone's half-angle (radians) for GGX alpha."""
    from ..trace.cones import host_cone_angle
    from ..trace.params import MAX_CONE_ANGLE
    return host_cone_angle(mapping, alpha, MAX_CONE_ANGLE if max_angle is None else max_angle)


def depth_pyramid(depth) -> list[tuple[np.ndarray, np.ndarray]]:
    """(min, max) of the finite depth per 2^k x 2^k cell, k = 0 .. until 1x1; sky (+inf) is
    carried in the max (a cell with sky and a surface has a finite min and an infinite max)."""
    z = np.asarray(depth, np.float64)
    z = np.where(np.isfinite(z) & (z > 0), z, np.inf)
    lo, hi = z.copy(), z.copy()
    levels = [(lo, hi)]
    while lo.shape[0] > 1 or lo.shape[1] > 1:
        H, W = lo.shape
        ph, pw = H + (H % 2), W + (W % 2)
        lo_p = np.pad(lo, ((0, ph - H), (0, pw - W)), mode="edge")
        hi_p = np.pad(hi, ((0, ph - H), (0, pw - W)), mode="edge")
        lo = lo_p.reshape(ph // 2, 2, pw // 2, 2).min(axis=(1, 3))
        hi = hi_p.reshape(ph // 2, 2, pw // 2, 2).max(axis=(1, 3))
        levels.append((lo, hi))
    return levels


def straddles(depth, u, v, radius) -> np.ndarray:
    """Does the square of half-side `radius` px around (u, v) (HxW each, level-0 pixels) hold a
    depth discontinuity (module doc)? False where u is not finite."""
    levels = depth_pyramid(depth)
    ok = np.isfinite(u) & np.isfinite(v) & np.isfinite(radius)
    u = np.where(ok, u, 0.0)
    v = np.where(ok, v, 0.0)
    r = np.where(ok, np.maximum(radius, 0.5), 0.5)
    k = np.clip(np.ceil(np.log2(2.0 * r)).astype(int), 0, len(levels) - 1)
    lo_all = np.full(u.shape, np.inf)
    hi_all = np.full(u.shape, -np.inf)
    for lev in np.unique(k):
        sel = k == lev
        lo, hi = levels[lev]
        size = 2.0 ** lev
        h, w = lo.shape
        x0 = np.clip(np.floor((u[sel] - r[sel]) / size).astype(int), 0, w - 1)
        x1 = np.clip(np.floor((u[sel] + r[sel]) / size).astype(int), 0, w - 1)
        y0 = np.clip(np.floor((v[sel] - r[sel]) / size).astype(int), 0, h - 1)
        y1 = np.clip(np.floor((v[sel] + r[sel]) / size).astype(int), 0, h - 1)
        lo_all[sel] = np.minimum.reduce([lo[y0, x0], lo[y0, x1], lo[y1, x0], lo[y1, x1]])
        hi_all[sel] = np.maximum.reduce([hi[y0, x0], hi[y0, x1], hi[y1, x0], hi[y1, x1]])
    with np.errstate(invalid="ignore"):
        jump = np.isfinite(lo_all) & ((hi_all > lo_all * (1.0 + DISCONTINUITY_RATIO)) | np.isinf(hi_all))
    return ok & jump


def discontinuity_mask(gbuffer, result, cone_mapping: str = "ggx-energy", max_cone_angle: float | None = None):
    """HxW bool: traced pixels with a hit whose footprint there straddles a depth discontinuity."""
    cam = gbuffer.camera
    depth = np.asarray(gbuffer.depth, np.float64)
    H, W = depth.shape
    hit = np.asarray(result.confidence) > 0
    u, v = np.asarray(result.hit_u, np.float64), np.asarray(result.hit_v, np.float64)
    xi = np.clip(np.floor(u).astype(int), 0, W - 1)
    yi = np.clip(np.floor(v).astype(int), 0, H - 1)
    z_hit = np.where(hit, depth[yi, xi], np.nan)
    px, py = cam.pixel_grid()
    with np.errstate(invalid="ignore"):
        P = cam.pixel_to_view(px, py, np.where(np.isfinite(depth), depth, np.nan))
        Q = cam.pixel_to_view(u, v, z_hit)
        t = np.linalg.norm(Q - P, axis=-1)
        angle = cone_half_angle(np.asarray(gbuffer.roughness, np.float64), cone_mapping, max_cone_angle)
        focal = W / (2.0 * cam.tan_half_fov_x)
        radius = t * np.tan(angle) * focal / z_hit
    return hit & np.isfinite(z_hit) & straddles(depth, u, v, radius)


def poster_mask(gbuffer, glossy, result=None):
    """A frame's discontinuity mask: `glossy` pixels whose footprint at the hit of SSCT with the
    poster's defaults (MIP; one tracer for every configuration, so the mask is the frame's)
    straddles a discontinuity. `result`: that trace when the caller has it (else traced here)."""
    from ..trace import TraceParams, trace
    p = TraceParams()
    r = trace(gbuffer, p) if result is None else result
    return np.asarray(glossy, bool) & discontinuity_mask(gbuffer, r, p.cone_mapping, p.max_cone_angle)
