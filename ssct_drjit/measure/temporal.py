"""Temporal error of a frame sequence: reprojection by the GBuffer's positions, the
change of a method against the reference's change, its noise floor, and flicker.

Frame t's pixel centres are placed in the world by its depth and camera, projected into frame
t - 1's camera, and frame t - 1's images are read there (bilinear; `reproject`, `warp`). A
pixel is disoccluded (masked out) where that point falls outside frame t - 1 or its view depth
there differs from frame t - 1's depth by more than DISOCCLUSION_TOLERANCE (relative).

The changes: dS = S_t - warp(S_{t-1}) of the method, dR = R_t - warp(R_{t-1}) of the reference.
The temporal error is their relMSE at the reference's scale, mean over valid mask pixels of
|dS - dR|^2 / (R_t^2 + RELMSE_EPS) (per channel, as `metrics.relmse`); its noise floor is what
two independent references' noise puts into dR: the mean of (Var_t + warp(Var_{t-1})) /
(R_t^2 + RELMSE_EPS) (Var: the references' per-pixel variance of the mean). A method whose
change follows the true change scores the floor in expectation; a static camera with a
deterministic method scores exactly |dR|^2, whose expectation is that floor. Flicker is the
method's own change at the reference's scale, mean |dS|^2 / (R_t^2 + eps): with a sub-pixel
drift the exact reflection barely moves, so flicker is the method's instability. Host numpy,
float64.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DISOCCLUSION_TOLERANCE = 0.02   # relative view-depth mismatch that marks a reprojected pixel disoccluded


def _eps():
    from .metrics import RELMSE_EPS
    return RELMSE_EPS


@dataclass
class Reprojection:
    """Where frame t's pixels were in frame t - 1: continuous pixel coordinates (HxW each) and
    the pixels whose point frame t - 1 saw (on screen, same surface)."""
    u: np.ndarray
    v: np.ndarray
    valid: np.ndarray


def reproject(depth_t, camera_t, depth_prev, camera_prev) -> Reprojection:
    """Frame t's pixel centres (view depth `depth_t`, `camera_t`) in frame t - 1's pixels."""
    depth_t = np.asarray(depth_t, np.float64)
    px, py = camera_t.pixel_grid()
    finite = np.isfinite(depth_t) & (depth_t > 0)
    p_view = camera_t.pixel_to_view(px, py, np.where(finite, depth_t, 1.0))
    q = camera_prev.world_to_view_points(camera_t.view_to_world(p_view))
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = camera_prev.view_to_pixel(q)
    u, v = uv[..., 0], uv[..., 1]
    H, W = depth_t.shape
    inside = finite & (q[..., 2] > 0) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    z_seen = warp(np.asarray(depth_prev, np.float64), Reprojection(u, v, inside), nearest=True)
    same = np.abs(z_seen - q[..., 2]) <= DISOCCLUSION_TOLERANCE * np.abs(q[..., 2])
    return Reprojection(u, v, inside & np.isfinite(z_seen) & same)


def warp(image, r: Reprojection, nearest: bool = False) -> np.ndarray:
    """`image` of frame t - 1 (HxW or HxWxC) read at frame t's reprojected coordinates: bilinear
    (texel centres at i + 0.5, clamped to the edge), or the nearest texel; 0 off `r.valid`."""
    img = np.asarray(image, np.float64)
    H, W = img.shape[:2]
    u = np.where(r.valid, r.u, 0.5)
    v = np.where(r.valid, r.v, 0.5)
    if nearest:
        x = np.clip(np.floor(u).astype(int), 0, W - 1)
        y = np.clip(np.floor(v).astype(int), 0, H - 1)
        out = img[y, x]
    else:
        x, y = u - 0.5, v - 0.5
        x0, y0 = np.floor(x), np.floor(y)
        fx, fy = x - x0, y - y0
        x0, y0 = x0.astype(int), y0.astype(int)
        x1, y1 = np.clip(x0 + 1, 0, W - 1), np.clip(y0 + 1, 0, H - 1)     # from the unclamped x0, y0
        x0, y0 = np.clip(x0, 0, W - 1), np.clip(y0, 0, H - 1)
        if img.ndim == 3:
            fx, fy = fx[..., None], fy[..., None]
        out = ((img[y0, x0] * (1 - fx) + img[y0, x1] * fx) * (1 - fy)
               + (img[y1, x0] * (1 - fx) + img[y1, x1] * fx) * fy)
    mask = r.valid if img.ndim == 2 else r.valid[..., None]
    return np.where(mask, out, 0.0)


@dataclass
class TemporalScore:
    """One frame pair's temporal numbers over the mask's valid pixels."""
    error: float        # relMSE of dS against dR at the reference's scale
    floor: float        # its noise floor (two references' noise in dR)
    flicker: float      # the method's own change at the reference's scale
    ref_change: float   # the reference's change, the same way (floor included)
    pixels: int         # valid mask pixels


def temporal_score(test_t, test_prev, ref_t, ref_prev, var_t, var_prev, r: Reprojection, mask) -> TemporalScore:
    """The temporal numbers of the module doc for frames t - 1 -> t (HxWx3 images; `var_*`:
    the references' per-pixel variance of the mean, HxWx3 or HxW; `mask`: HxW of frame t)."""
    eps = _eps()
    m = np.asarray(mask, bool) & r.valid
    n = int(m.sum())
    if n == 0:
        return TemporalScore(float("nan"), float("nan"), float("nan"), float("nan"), 0)
    ref_t = np.asarray(ref_t, np.float64)
    scale = ref_t[m] ** 2 + eps
    d_s = np.asarray(test_t, np.float64)[m] - warp(test_prev, r)[m]
    d_r = ref_t[m] - warp(ref_prev, r)[m]

    def var3(v):
        v = np.asarray(v, np.float64)
        return v if v.ndim == 3 else v[..., None] * np.ones(3)
    noise = var3(var_t)[m] + warp(var3(var_prev), r)[m]
    return TemporalScore(float(np.mean((d_s - d_r) ** 2 / scale)), float(np.mean(noise / scale)),
                         float(np.mean(d_s ** 2 / scale)), float(np.mean(d_r ** 2 / scale)), n)


def path_summary(values) -> dict:
    """mean, 95th percentile and max of a per-frame series (NaNs left out)."""
    a = np.asarray([x for x in values if x == x], np.float64)
    if a.size == 0:
        return {"mean": float("nan"), "p95": float("nan"), "max": float("nan")}
    return {"mean": float(a.mean()), "p95": float(np.percentile(a, 95)), "max": float(a.max())}
