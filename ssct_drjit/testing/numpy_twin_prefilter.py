"""The numpy twin's pre-filters (tests and bench only): sanitisation, the MIP pyramid, the
Gaussian cascade and the trilinear lookup of `ssct_drjit.prefilter`, written apart from it
(separable pair averages for the MIP, edge-padded shifted sums for the Gaussian cascade,
Newton's method for its weights) so that each checks the other.

Arrays are HxWxC, level-0 pixel coordinates (u right, v down, (0, 0) = the top-left corner);
depth (view z, +inf = sky) is filtered as (depth * coverage, coverage) and reads sky below
`SKY_COVERAGE`. Lookups compute in the dtype of `precision`.
"""
from __future__ import annotations

import numpy as np

from ..prefilter import GAUSS_TAPS, GAUSS_TAPS_FIRST, PYRAMID_FULL_SLICES, PYRAMID_TAPS, SKY_COVERAGE

F32 = np.float32                 # the default arithmetic dtype (TraceParams.precision 'float32')


# --------------------------------------------------------------------------- sanitisation


def np_sanitize(name: str, a) -> np.ndarray:
    """depth: NaN / <= 0 -> +inf; others: non-finite -> 0, colours clamped >= 0."""
    a = np.asarray(a, dtype=F32)
    if name == "depth":
        return np.where(a > 0, a, np.inf).astype(F32)
    a = np.where(np.isfinite(a), a, 0).astype(F32)
    return a if name == "normal" else np.maximum(a, 0).astype(F32)


# --------------------------------------------------------------------------- pre-filters


def np_num_levels(h: int, w: int) -> int:
    n, levels = max(h, w), 1
    while n > 1:
        n = (n + 1) // 2
        levels += 1
    return levels


def np_planes(name: str, a) -> np.ndarray:
    """float64 HxWxC planes; depth -> (depth * coverage, coverage)."""
    a = np_sanitize(name, a)
    if name == "depth":
        cov = np.isfinite(a)
        return np.stack([np.where(cov, a, 0), cov], -1).astype(np.float64)
    return (a[..., None] if a.ndim == 2 else a).astype(np.float64)


def _pair_mean(x: np.ndarray, axis: int) -> np.ndarray:
    """Average texel 2i with texel min(2i+1, n-1) along `axis` (one texel on an odd edge)."""
    n = x.shape[axis]
    i = np.arange((n + 1) // 2)
    return 0.5 * (np.take(x, 2 * i, axis) + np.take(x, np.minimum(2 * i + 1, n - 1), axis))


def np_mip(planes: np.ndarray, levels: int) -> list[np.ndarray]:
    out = [planes]
    for _ in range(levels - 1):
        out.append(_pair_mean(_pair_mean(out[-1], 0), 1))
    return out


def _np_gauss_weights(variance: float, radius: int, half: bool = False) -> np.ndarray:
    """Weights exp(-j^2 / 2 s^2), |j| <= radius, normalised, with s chosen (Newton's method on
    the variance, written apart from prefilter's bisection) so that sum j^2 w_j = variance.
    `half`: at j = -radius + 1/2 .. radius - 1/2 (2 radius weights)."""
    j = np.arange(-radius, radius + 1, dtype=np.float64)
    j2 = (j[1:] - 0.5) ** 2 if half else j ** 2
    s2 = float(variance)
    for _ in range(60):
        w = np.exp(-0.5 * j2 / s2)
        w /= w.sum()
        var = float((w * j2).sum())
        # d var / d s2 = (E[j^4] - E[j^2]^2) / (2 s2^2)
        dvar = (float((w * j2 * j2).sum()) - var * var) / (2.0 * s2 * s2)
        s2 = max(s2 - (var - variance) / dvar, 1e-6)
    w = np.exp(-0.5 * j2 / s2)
    return w / w.sum()


def _np_blur_axis(x: np.ndarray, w: np.ndarray, spacing: int, axis: int) -> np.ndarray:
    """Taps every `spacing` texels along `axis`, shifted slices of the edge-padded array."""
    n = x.shape[axis]
    r = (w.size - 1) // 2
    pad = [(0, 0)] * x.ndim
    pad[axis] = (r * spacing, r * spacing)
    xp = np.pad(x, pad, mode="edge")
    out = np.zeros_like(x)
    for t, wt in enumerate(w):
        out = out + wt * np.take(xp, np.arange(t * spacing, t * spacing + n), axis)
    return out


def np_gaussian(planes: np.ndarray, levels: int) -> list[np.ndarray]:
    """Slice k >= 1 = slice k - 1 blurred along x, then y, with the residual variance
    4^(k-1) - 4^(k-2) (1 for k = 1), taps every 2^(k-2) texels (1 for k <= 2), each pass
    clamping to the edge on its own input."""
    out = [planes]
    for k in range(1, levels):
        if k == 1:
            w, spacing = _np_gauss_weights(1.0, GAUSS_TAPS_FIRST), 1
        else:
            w, spacing = _np_gauss_weights(3.0, GAUSS_TAPS), 2 ** (k - 2)
        out.append(_np_blur_axis(_np_blur_axis(out[-1], w, spacing, 1), w, spacing, 0))
    return out


def _np_halve_axis(x: np.ndarray, w: np.ndarray, axis: int) -> np.ndarray:
    """Taps at the half-integer offsets around texel pair (2i, 2i + 1), ceil(n / 2) outputs
    along `axis`: shifted slices of the edge-padded array taken every second texel."""
    n = x.shape[axis]
    r = w.size // 2
    pad = [(0, 0)] * x.ndim
    pad[axis] = (r - 1, r + 1)
    xp = np.pad(x, pad, mode="edge")
    m = (n + 1) // 2
    out = 0.0
    for t, wt in enumerate(w):
        out = out + wt * np.take(xp, np.arange(t, t + 2 * m, 2), axis)
    return out


def np_gaussian_pyramid(planes: np.ndarray, levels: int) -> list[np.ndarray]:
    """`np_gaussian`'s slices 0 .. 2; slice k >= 3 = slice k - 1 blurred and halved along x,
    then y: residual variance 3 * 4^(k-2) pixels^2, i.e. 12 texels^2 of slice k - 1, with
    2 PYRAMID_TAPS weights at the half-integer offsets around each output texel's centre."""
    out = np_gaussian(planes, min(levels, PYRAMID_FULL_SLICES))
    w = _np_gauss_weights(12.0, PYRAMID_TAPS, half=True)
    for _ in range(PYRAMID_FULL_SLICES, levels):
        out.append(_np_halve_axis(_np_halve_axis(out[-1], w, 1), w, 0))
    return out


NP_PREFILTERS = {
    "mip": (np_mip, lambda k: 2.0 ** k),
    "gaussian": (np_gaussian, lambda k: 1.0),
    "gaussian-pyramid": (np_gaussian_pyramid, lambda k: 1.0 if k < PYRAMID_FULL_SLICES else 2.0 ** (k - 2)),
}


class NpPrefiltered:
    """Pre-filtered channels: `data[name][k]` is level k (h_k x w_k x C, dtype of `precision`)."""

    def __init__(self, arrays: dict, method: str, levels: int | None, precision: str = "float32"):
        F = self.F = np.dtype(precision).type
        build, texel = NP_PREFILTERS[method]
        h, w = np.shape(next(iter(arrays.values())))[:2]
        top = np_num_levels(h, w)
        self.levels = top if levels is None else min(int(levels), top)
        self.method = method
        self.texel = [texel(k) for k in range(self.levels)]
        self.data = {n: [x.astype(F) for x in build(np_planes(n, a), self.levels)]
                     for n, a in arrays.items()}

    def _bilinear(self, name, k, u, v):
        """Bilinear sample of level k (scalar int) at level-0 pixel coords (dtype F); (N, C)."""
        F = self.F
        img = self.data[name][k]
        h, w = img.shape[:2]
        inv = F(1.0 / self.texel[k])
        x = u * inv - F(0.5)
        y = v * inv - F(0.5)
        x0f, y0f = np.floor(x), np.floor(y)
        fx, fy = (x - x0f)[:, None], (y - y0f)[:, None]
        x0 = np.clip(x0f, 0, w - 1).astype(int)
        x1 = np.clip(x0f + 1, 0, w - 1).astype(int)
        y0 = np.clip(y0f, 0, h - 1).astype(int)
        y1 = np.clip(y0f + 1, 0, h - 1).astype(int)
        c00, c10, c01, c11 = img[y0, x0], img[y0, x1], img[y1, x0], img[y1, x1]
        top = c00 + (c10 - c00) * fx
        bot = c01 + (c11 - c01) * fx
        return top + (bot - top) * fy

    def sample(self, name, u, v, lod, active=None):
        """Trilinear lookup; depth -> (N,) view z with +inf for sky / inactive, others (N, C)."""
        F = self.F
        u = np.asarray(u, F).ravel()
        v = np.asarray(v, F).ravel()
        n = u.size
        active = np.ones(n, bool) if active is None else np.asarray(active, bool).ravel()
        ok = active & np.isfinite(u) & np.isfinite(v)
        u, v = np.where(ok, u, 0).astype(F), np.where(ok, v, 0).astype(F)
        lod = np.clip(np.where(ok, np.asarray(lod, F).ravel(), 0), 0, self.levels - 1).astype(F)
        k0 = np.floor(lod).astype(int)
        blend = (lod - k0.astype(F))[:, None]
        k1 = np.minimum(k0 + 1, self.levels - 1)
        c = self.data[name][0].shape[2]
        s0 = np.zeros((n, c), F)
        s1 = np.zeros((n, c), F)
        for k in np.unique(np.concatenate([k0, k1])):
            m0, m1 = k0 == k, k1 == k
            if m0.any():
                s0[m0] = self._bilinear(name, k, u[m0], v[m0])
            if m1.any():
                s1[m1] = self._bilinear(name, k, u[m1], v[m1])
        s = s0 + (s1 - s0) * blend
        if name == "depth":
            pre, cov = s[:, 0], s[:, 1]
            with np.errstate(divide="ignore", invalid="ignore"):
                z = pre / np.maximum(cov, F(SKY_COVERAGE))
            return np.where(ok & (cov >= SKY_COVERAGE), z, np.inf).astype(F)
        return np.where(ok[:, None], s, 0).astype(F)


def np_footprint_level(radius_px, levels: int, F=F32):
    with np.errstate(invalid="ignore", divide="ignore"):
        lvl = np.log2(np.maximum(F(2.0) * radius_px, F(1.0)))
    return np.clip(lvl, 0, levels - 1).astype(F)
