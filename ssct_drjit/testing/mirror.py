"""Exact mirror reflections by ray casting (tests and bench/ only): where a mirror pixel's
reflected ray really lands, to judge whether the screen-space march found the first surface.

For every traced pixel of an alpha-0 frame the view ray is reflected about the GBuffer
normal at the GBuffer position (the same P and R as the tracer, in float64) and cast with
Mitsuba's `scene.ray_intersect`. The hit is *checkable* when it projects on screen, is what
the GBuffer sees there (view depth within 0.5%) and lies away from depth edges (every depth
of its 5x5 neighbourhood within 3% of it), and the pixel's own 3x3 neighbourhood is one
surface too (the march starts on a continuous floor).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

VISIBLE_REL = 0.005
EDGE_REL = 0.03


@dataclass
class MirrorHits:
    """Per pixel (HxW): the exact hit in level-0 pixels and which pixels can be checked."""
    u: np.ndarray            # NaN where the reflected ray misses
    v: np.ndarray
    checkable: np.ndarray    # bool (see module doc)
    layer: np.ndarray | None = None   # int8: 0 / 1 = the hit is layer 0's / layer 1's surface, -1 = neither


def _window_ok(depth: np.ndarray, iy, ix, r: int, rel: float) -> np.ndarray:
    H, W = depth.shape
    ok = np.ones(iy.shape, bool)
    z0 = depth[np.clip(iy, 0, H - 1), np.clip(ix, 0, W - 1)]
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            yy, xx = iy + dy, ix + dx
            inside = (yy >= 0) & (yy < H) & (xx >= 0) & (xx < W)
            z = depth[np.clip(yy, 0, H - 1), np.clip(xx, 0, W - 1)]
            ok &= inside & np.isfinite(z) & (np.abs(z - z0) <= rel * z0)
    return ok


def exact_mirror_hits(loaded, g, traced: np.ndarray, depth1: np.ndarray | None = None) -> MirrorHits:
    """The exact mirror hit of every `traced` pixel of GBuffer `g` of `loaded` (see module doc).
    `depth1` (HxW, +inf where none, e.g. `Layer1.slab_back`): a hit on that second layer is
    checkable too (visibility and the edge test then on depth1)."""
    import drjit as dr
    import mitsuba as mi
    cam = g.camera
    H, W = g.height, g.width
    depth = np.asarray(g.depth, np.float64)
    iy, ix = np.nonzero(traced)
    z = depth[iy, ix]
    P = cam.pixel_to_view(ix + 0.5, iy + 0.5, z)
    V = P / np.linalg.norm(P, axis=-1, keepdims=True)
    N = np.asarray(g.normal, np.float64)[iy, ix]
    N = N / np.linalg.norm(N, axis=-1, keepdims=True)
    N = np.where((np.sum(N * -V, -1) < 0)[:, None], -N, N)
    R = V - 2 * np.sum(V * N, -1, keepdims=True) * N
    o = cam.view_to_world(P)
    d = R @ cam.to_world[:3, :3].T
    n_w = N @ cam.to_world[:3, :3].T
    o = o + 1e-4 * np.maximum(np.abs(o).max(-1, keepdims=True), 1.0) * n_w
    ray = mi.Ray3f(mi.Point3f(*[mi.Float(o[:, c].astype(np.float32)) for c in range(3)]),
                   mi.Vector3f(*[mi.Float(d[:, c].astype(np.float32)) for c in range(3)]))
    si = loaded.scene.ray_intersect(ray)
    hit_w = np.stack([np.array(si.p[c], np.float64) for c in range(3)], -1)
    valid = np.array(si.is_valid(), bool)
    dr.eval()
    hv = cam.world_to_view_points(hit_w)
    px = cam.view_to_pixel(hv)
    u_full = np.full((H, W), np.nan)
    v_full = np.full((H, W), np.nan)
    chk = np.zeros((H, W), bool)
    with np.errstate(invalid="ignore", divide="ignore"):
        u, v = px[:, 0], px[:, 1]
        on = valid & (hv[:, 2] > cam.near_clip) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
        ju = np.clip(np.floor(np.where(on, u, 0)).astype(int), 0, W - 1)
        jv = np.clip(np.floor(np.where(on, v, 0)).astype(int), 0, H - 1)
        seen = on & (np.abs(depth[jv, ju] - hv[:, 2]) <= VISIBLE_REL * hv[:, 2])
        ok = seen & _window_ok(depth, jv, ju, 2, EDGE_REL) & _window_ok(depth, iy, ix, 1, EDGE_REL)
        layer = np.where(seen, 0, -1).astype(np.int8)
        if depth1 is not None:
            d1 = np.asarray(depth1, np.float64)
            seen1 = on & ~seen & (np.abs(d1[jv, ju] - hv[:, 2]) <= VISIBLE_REL * hv[:, 2])
            ok |= seen1 & _window_ok(d1, jv, ju, 2, EDGE_REL) & _window_ok(depth, iy, ix, 1, EDGE_REL)
            layer = np.where(seen1, 1, layer).astype(np.int8)
    u_full[iy[valid], ix[valid]] = u[valid]
    v_full[iy[valid], ix[valid]] = v[valid]
    chk[iy, ix] = ok
    lay = np.full((H, W), -1, np.int8)
    lay[iy, ix] = layer
    return MirrorHits(u_full, v_full, chk, lay)


def first_hit_stats(result, exact: MirrorHits, tol_px: float = 1.0) -> dict:
    """Share of checkable pixels the trace hit within `tol_px` of the exact mirror hit."""
    m = exact.checkable
    n = int(m.sum())
    du = np.hypot(result.hit_u - exact.u, result.hit_v - exact.v)
    hit = result.hit & m
    near = hit & (du <= tol_px)
    return {"checkable": n, "hit": int(hit.sum()), "within": int(near.sum()),
            "share_within": near.sum() / n if n else float("nan"),
            "share_far": (hit & ~(du <= tol_px)).sum() / n if n else float("nan")}
