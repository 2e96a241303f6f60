"""The Gaussian pre-filter: a stack of full-resolution slices, its tap weights and device builds.

Slice 0 is the HxW input; slice k >= 1 is blurred with variance sigma_k^2, sigma_k = 2^(k-1)
level-0 pixels (`gaussian_sigma`): the variance of bilinear-sampled MIP level k (a box of
width 2^k convolved with a tent of half-width 2^k: 4^k/12 + 4^k/6 = (2^(k-1))^2).
The build is a cascade (`cascade_step`): slice k is slice k - 1 blurred along x, then y, by
the residual variance 4^(k-1) - 4^(k-2) = 3 * 4^(k-2) (1 for k = 1), with 2 GAUSS_TAPS + 1
taps spaced 2^(k-2) pixels apart (1 for k <= 2; slice 1: 2 GAUSS_TAPS_FIRST + 1 taps). In tap
units the residual variance is 3 for every k >= 2, so one set of weights serves every slice
and the cost per slice does not grow with sigma; sampling slice k - 1 every sigma_{k-1}
pixels aliases by exp(-2 pi^2) ~ 3e-9 of its spectrum. The weights are a sampled Gaussian
whose width makes their variance exact (`discrete_gaussian`), so slice k's variance is
4^(k-1) exactly. Each pass clamps to the edge on its own input.

Against the Gaussian truncated at ceil(3 sigma) with one clamp to the edge
(`ssct_drjit.testing.numpy_prefilter.build_gaussian`), max abs difference over the signal
range (96x128, 8 slices): 0.0012 on uniform noise and 0.0031 on a binary sky-coverage mask
for texels at least 3 sigma + `cascade_support(k)` from every edge, up to 0.12 and 0.053 in
that border band, where each pass repeats the blurred edge texel; a 10% variance error
raises the interior figures to >= 0.020 (`tests/test_prefilter.py`).

The device builds compute in the atlas precision (float32: within rounding of the host
float64 twin `build_gaussian_cascade`; float64: bitwise), two kernels per slice (x pass into
scratch planes, y pass into the atlas); sizes, spacing, weights and offsets are opaque.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from .cluster import DrOps, check_depth_planes, nearest_cluster, tap_depth
from .levels import divmod_opaque, opaque_size, scatter_planes

GAUSS_TAPS_FIRST = 3        # tap radius of slice 1 (sigma 1, spacing 1: +-3 sigma)
GAUSS_TAPS = 5              # tap radius of slices k >= 2 (residual sigma sqrt(3) taps: +-2.9 sigma)


def gaussian_sigma(k: int) -> float:
    """Sigma (level-0 pixels) of Gaussian slice k: 0 for k = 0, else 2^(k-1)."""
    return 0.0 if k == 0 else float(2 ** (k - 1))


def discrete_gaussian(variance: float, radius: int) -> np.ndarray:
    """2 radius + 1 normalised weights exp(-j^2 / (2 s^2)) whose variance sum j^2 w_j is exactly
    `variance` (s found by bisection: truncation at `radius` would otherwise shrink it)."""
    j = np.arange(-radius, radius + 1, dtype=np.float64)
    lo, hi = 1e-3, 10.0 * math.sqrt(variance) + 1.0
    for _ in range(100):
        s = 0.5 * (lo + hi)
        w = np.exp(-0.5 * (j / s) ** 2)
        w /= w.sum()
        if float((w * j * j).sum()) < variance:
            lo = s
        else:
            hi = s
    return w


def cascade_step(k: int, variance_scale: float = 1.0) -> tuple[np.ndarray, int]:
    """(weights, tap spacing in pixels) of the separable blur that makes Gaussian slice k >= 1
    from slice k - 1: variance 4^(k-1) - 4^(k-2) = 3 * 4^(k-2) (1 for k = 1), sampled every
    2^(k-2) pixels (1 for k <= 2), i.e. 3 in tap units for every k >= 2."""
    if k == 1:
        return discrete_gaussian(variance_scale, GAUSS_TAPS_FIRST), 1
    return discrete_gaussian(3.0 * variance_scale, GAUSS_TAPS), 2 ** (k - 2)


def cascade_support(k: int) -> int:
    """Half-width (pixels) of Gaussian slice k's kernel as the cascade builds it."""
    return 0 if k == 0 else GAUSS_TAPS_FIRST + GAUSS_TAPS * (2 ** (k - 1) - 1)


def _texel_grid(h: int, w: int, T):
    """One lane per texel of an h x w slice: (lane, x, y, x and y as Int32, y * w, w, h), the
    sizes opaque (every slice and resolution reuses the kernels)."""
    import drjit as dr
    w_op, inv_w = opaque_size(w)
    h_op, _ = opaque_size(h)
    p = dr.arange(T.UInt32, h * w)
    y, x = divmod_opaque(p, w_op, inv_w)
    y, x, w_u, h_u = T.UInt32(y), T.UInt32(x), T.UInt32(w_op), T.UInt32(h_op)
    return p, x, y, T.Int32(x), T.Int32(y), y * w_u, w_u, h_u


def _cascade_taps(k: int, hw: int, T):
    """Slice k's pass as opaque kernel inputs: (tap radius, weights, tap spacing, first texel
    of slice k - 1 in the atlas)."""
    import drjit as dr
    wts, spacing = cascade_step(k)
    return ((wts.size - 1) // 2, [dr.opaque(T.Float, float(v)) for v in wts],
            dr.opaque(T.Int32, spacing), dr.opaque(T.UInt32, (k - 1) * hw))


def _cascade(arrs: list, h: int, w: int, levels: int, T, blur_x: Callable, blur_y: Callable):
    """Gaussian-stack atlas (T.Float) of C flat planes: slice 0 = the planes, slice k >= 1 =
    blur_y(blur_x(slice k - 1)) with `cascade_step(k)`'s taps, clamped to the edge.
    blur_x(atlas, idx, wo, r) reduces the atlas texels at idx[j] (tap j - r along x, from
    slice k - 1) with weights wo into C planes (evaluated: the first kernel); blur_y(tmp, idx,
    wo, r) reduces those planes at idx[j] (along y) into slice k's C planes (the second)."""
    import drjit as dr
    C = len(arrs)
    hw = h * w
    atlas = dr.empty(T.Float, levels * C * hw)
    scatter_planes(atlas, arrs, T)
    dr.eval(atlas)
    if levels == 1:
        return atlas
    _, x, _, xi, yi, row, w_u, h_u = _texel_grid(h, w, T)
    for k in range(1, levels):
        r, wo, step, src = _cascade_taps(k, hw, T)
        along_x = [src + row + T.UInt32(dr.clip(xi + j * step, 0, T.Int32(w_u) - 1)) for j in range(-r, r + 1)]
        tmp = blur_x(atlas, along_x, wo, r)             # one plane per component
        dr.eval(tmp)
        along_y = [T.UInt32(dr.clip(yi + j * step, 0, T.Int32(h_u) - 1)) * w_u + x for j in range(-r, r + 1)]
        scatter_planes(atlas, blur_y(tmp, along_y, wo, r), T, k * hw)
        dr.eval(atlas)
    return atlas


def gaussian_device(arrs: list, h: int, w: int, levels: int, T):
    """Gaussian-stack atlas of C flat planes (T.Float): each tap a weighted sum, one C-vector
    gather per tap along x, one gather per component along y."""
    import drjit as dr
    C = len(arrs)
    V = {1: T.Float, 2: T.Vector2f, 3: T.Vector3f}[C]

    def blur_x(atlas, idx, wo, r):
        acc = V(0)
        for j, i in enumerate(idx):
            acc += wo[j] * dr.gather(V, atlas, i)
        return [acc[c] for c in range(C)] if C > 1 else [acc]

    def blur_y(tmp, idx, wo, r):
        out = [T.Float(0)] * C
        for j, i in enumerate(idx):
            out = [o + wo[j] * dr.gather(T.Float, t, i) for o, t in zip(out, tmp)]
        return out

    return _cascade(arrs, h, w, levels, T, blur_x, blur_y)


def gaussian_edge_device(arrs: list, h: int, w: int, levels: int, T):
    """Edge-aware Gaussian-stack atlas of a depth channel's two flat planes (pre, cov): each
    pass's coverage the plain weighted sum (bitwise `gaussian_device`'s), its depth the
    nearest cluster of the taps around the centre tap's depth (`cluster.nearest_cluster`)."""
    import drjit as dr
    check_depth_planes(arrs)
    ops = DrOps()

    def reduce(wo, pres, covs, r):
        cov = T.Float(0)
        for wj, cj in zip(wo, covs):
            cov += wj * cj                  # the plain pass's coverage, same order
        zs = [tap_depth(pp, cc, ops) for pp, cc in zip(pres, covs)]
        num, den, full = nearest_cluster([z for z, _ in zs], [m for _, m in zs],
                                         [wj * pp for wj, pp in zip(wo, pres)],
                                         [wj * cc for wj, cc in zip(wo, covs)],
                                         [r], ops, fallback=list(range(2 * r + 1)))
        return [dr.select(full, num, (num / dr.select(den > 0, den, 1.0)) * cov), cov]

    def blur_x(atlas, idx, wo, r):
        g = [dr.gather(T.Vector2f, atlas, i) for i in idx]
        return reduce(wo, [t[0] for t in g], [t[1] for t in g], r)

    def blur_y(tmp, idx, wo, r):
        return reduce(wo, [dr.gather(T.Float, tmp[0], i) for i in idx],
                      [dr.gather(T.Float, tmp[1], i) for i in idx], r)

    return _cascade(arrs, h, w, levels, T, blur_x, blur_y)
