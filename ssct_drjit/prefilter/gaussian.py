"""The Gaussian pre-filters: a stack of full-resolution slices, the same slices on a pyramid,
their tap weights and device builds.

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

The pyramid ('gaussian-pyramid', `pyramid_step`): the same slices 0 .. 2; slice k >= 3 is
stored on MIP level k - 2's grid (texels s_k = 2^(k-2) = sigma_k / 2 pixels wide, centred at
(j + 1/2) s_k), made from slice k - 1 by a pass along x, then y, that halves the grid: output
texel j reads source texels 2j - 9 .. 2j + 10 with weights at the half-integer offsets around
its centre, variance 12 source texels^2 (= 3 * 4^(k-2) pixels^2), so slice k's variance at
its texel centres is 4^(k-1) again. Sampling a Gaussian of sigma every sigma / 2 aliases by
exp(-2 pi^2) of its spectrum; the bilinear lookup between texel centres adds up to s_k^2 / 4
of variance (sigma +3%), the full-size slices' 1/4 pixel^2 at sigma 1. Build: slices 1 and 2
at full size (14 + 22 gathers per pixel and plane), then 20 taps over 3/4 of slice k - 1's
texels, a quarter as many per slice (20 in all): 56 gathers per pixel and plane against the
stack's 190 at 10 slices (bench/README.md has the times; slices 1 and 2 are most of them).
Against the truncated Gaussian evaluated at its texel centres (192x256), interior texels:
0.0017 on uniform noise and 0.0055 on the sky-coverage mask (the stack: 0.0010 / 0.0036).

The device builds compute in the atlas precision (float32: within rounding of the host
float64 twin `build_gaussian_cascade`; float64: bitwise), two kernels per slice (x pass into
scratch planes, y pass into the atlas), shared by the channels built together
(`levels.run_together`); sizes, spacing, weights and offsets are opaque.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from .cluster import DrOps, check_depth_planes, nearest_cluster, tap_depth
from .levels import (PYRAMID_FULL_SLICES, divmod_opaque, level_offsets, level_sizes, opaque, opaque_size,
                     pyramid_texel_size, run_steps, scatter_planes)
from .record import CANDIDATE, FilterMethod

GAUSS_TAPS_FIRST = 3        # tap radius of slice 1 (sigma 1, spacing 1: +-3 sigma)
GAUSS_TAPS = 5              # tap radius of slices k >= 2 (residual sigma sqrt(3) taps: +-2.9 sigma)
PYRAMID_TAPS = 10           # pyramid slices above the full-size ones: 2 x 10 taps at +-0.5 .. +-9.5
                            # source texels (residual sigma sqrt(12) = 3.46 texels: +-2.7 sigma)


def gaussian_sigma(k: int) -> float:
    """Sigma (level-0 pixels) of Gaussian slice k: 0 for k = 0, else 2^(k-1)."""
    return 0.0 if k == 0 else float(2 ** (k - 1))


def discrete_gaussian(variance: float, radius: int, half: bool = False) -> np.ndarray:
    """2 radius + 1 normalised weights exp(-j^2 / (2 s^2)), j = -radius .. radius, whose variance
    sum j^2 w_j is exactly `variance` (s found by bisection: truncation at `radius` would
    otherwise shrink it). `half`: 2 radius weights at the half-integer offsets j - 1/2,
    j = -radius + 1 .. radius (a tap pair straddling the centre: a pass that halves the grid)."""
    j = np.arange(-radius, radius + 1, dtype=np.float64)
    if half:
        j = j[1:] - 0.5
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


def pyramid_step(k: int) -> tuple[np.ndarray, tuple[int, ...], int]:
    """(weights, tap offsets in source texels, decimation) of the separable pass that makes
    Gaussian-pyramid slice k >= 1 from slice k - 1. Below PYRAMID_FULL_SLICES: the stack's
    `cascade_step(k)` at full size (decimation 1, output texel x reads x + offset). Above:
    residual variance 3 * 4^(k-2) pixels^2 = 12 source texels^2 (the source's texels are
    2^(k-3) pixels wide), 2 PYRAMID_TAPS taps at the half-integer offsets around the output
    texel's centre, which lies between source texels 2x and 2x + 1 (decimation 2, output
    texel x reads 2x + offset)."""
    if k < PYRAMID_FULL_SLICES:
        w, spacing = cascade_step(k)
        r = (w.size - 1) // 2
        return w, tuple(j * spacing for j in range(-r, r + 1)), 1
    return (discrete_gaussian(12.0, PYRAMID_TAPS, half=True),
            tuple(range(-PYRAMID_TAPS + 1, PYRAMID_TAPS + 1)), 2)


def centre_taps(offsets: tuple[int, ...], decimation: int) -> list[int]:
    """The taps of a `pyramid_step` pass at its output texel's centre: the one at offset 0, or
    with decimation 2 the pair at offsets 0 and 1 that straddles it (the edge filter's z_ref)."""
    return [offsets.index(0)] if decimation == 1 else [offsets.index(0), offsets.index(1)]


def pyramid_support(k: int) -> int:
    """Half-width (level-0 pixels, rounded up) of Gaussian-pyramid slice k's kernel."""
    if k < PYRAMID_FULL_SLICES:
        return cascade_support(k)
    return pyramid_support(k - 1) + math.ceil((PYRAMID_TAPS - 0.5) * 2 ** (k - 3))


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
    wts, spacing = cascade_step(k)
    return ((wts.size - 1) // 2, [opaque(T.Float, float(v)) for v in wts],
            opaque(T.Int32, spacing), opaque(T.UInt32, (k - 1) * hw))


def _cascade(arrs: list, h: int, w: int, levels: int, T, blur_x: Callable, blur_y: Callable):
    """Gaussian-stack atlas (T.Float) of C flat planes: slice 0 = the planes, slice k >= 1 =
    blur_y(blur_x(slice k - 1)) with `cascade_step(k)`'s taps, clamped to the edge.
    blur_x(atlas, idx, wo, centre) reduces the atlas texels at idx[j] (tap j - r along x, from
    slice k - 1) with weights wo into C planes (evaluated: the first kernel); blur_y(tmp, idx,
    wo, centre) reduces those planes at idx[j] (along y) into slice k's C planes (the second);
    `centre` = [r], the index of the centre tap."""
    import drjit as dr
    C = len(arrs)
    hw = h * w
    atlas = dr.empty(T.Float, levels * C * hw)
    scatter_planes(atlas, arrs, T)
    yield (atlas,)
    if levels == 1:
        return atlas
    _, x, _, xi, yi, row, w_u, h_u = _texel_grid(h, w, T)
    for k in range(1, levels):
        r, wo, step, src = _cascade_taps(k, hw, T)
        along_x = [src + row + T.UInt32(dr.clip(xi + j * step, 0, T.Int32(w_u) - 1)) for j in range(-r, r + 1)]
        tmp = blur_x(atlas, along_x, wo, [r])            # one plane per component
        yield tuple(tmp)
        along_y = [T.UInt32(dr.clip(yi + j * step, 0, T.Int32(h_u) - 1)) * w_u + x for j in range(-r, r + 1)]
        scatter_planes(atlas, blur_y(tmp, along_y, wo, [r]), T, k * hw)
        yield (atlas,)
    return atlas


def _pyramid(arrs: list, h: int, w: int, levels: int, T, blur_x: Callable, blur_y: Callable):
    """Gaussian-pyramid atlas (T.Float) of C flat planes: slice 0 = the planes, slice k >= 1
    (sizes `level_sizes(pyramid_texel_size, ...)`) = slice k - 1 passed along x, then y, with
    `pyramid_step(k)`'s taps, each pass clamping to the edge of its input. The x pass writes
    h_{k-1} x w_k scratch planes, the y pass slice k; blur_x / blur_y as in `_cascade`, with
    `centre` the tap(s) at the output texel's centre. Sizes and weights are opaque: the
    slices above the full-size ones share two kernels."""
    import drjit as dr
    C = len(arrs)
    sizes = level_sizes(pyramid_texel_size, h, w, levels)
    offsets = level_offsets(sizes)
    atlas = dr.empty(T.Float, C * (offsets[-1] + sizes[-1][0] * sizes[-1][1]))
    scatter_planes(atlas, arrs, T)
    yield (atlas,)
    for k in range(1, levels):
        (hp, wp), (hk, wk) = sizes[k - 1], sizes[k]
        wts, offs, dec = pyramid_step(k)
        wo = [opaque(T.Float, float(v)) for v in wts]
        centre = centre_taps(offs, dec)
        src = opaque(T.UInt32, offsets[k - 1])
        wp_op = T.UInt32(opaque_size(wp)[0])
        hp_op = T.UInt32(opaque_size(hp)[0])
        _, _, y, xi, _, _, _, _ = _texel_grid(hp, wk, T)          # x pass: h_{k-1} x w_k lanes
        row = src + y * wp_op
        along_x = [row + T.UInt32(dr.clip(dec * xi + o, 0, T.Int32(wp_op) - 1)) for o in offs]
        tmp = blur_x(atlas, along_x, wo, centre)
        yield tuple(tmp)
        _, x, _, _, yi, _, w_u, _ = _texel_grid(hk, wk, T)         # y pass: h_k x w_k lanes
        along_y = [T.UInt32(dr.clip(dec * yi + o, 0, T.Int32(hp_op) - 1)) * w_u + x for o in offs]
        scatter_planes(atlas, blur_y(tmp, along_y, wo, centre), T, offsets[k])
        yield (atlas,)
    return atlas


def _plain_blurs(C: int, T):
    """(blur_x, blur_y) of the plain builds: each tap a weighted sum, one C-vector gather per
    tap along x, one gather per component along y."""
    import drjit as dr
    V = {1: T.Float, 2: T.Vector2f, 3: T.Vector3f}[C]

    def blur_x(atlas, idx, wo, centre):
        acc = V(0)
        for j, i in enumerate(idx):
            acc += wo[j] * dr.gather(V, atlas, i)
        return [acc[c] for c in range(C)] if C > 1 else [acc]

    def blur_y(tmp, idx, wo, centre):
        out = [T.Float(0)] * C
        for j, i in enumerate(idx):
            out = [o + wo[j] * dr.gather(T.Float, t, i) for o, t in zip(out, tmp)]
        return out

    return blur_x, blur_y


def _edge_blurs(T):
    """(blur_x, blur_y) of the edge-aware builds of a depth channel's (pre, cov) planes: each
    pass's coverage the plain weighted sum (bitwise `_plain_blurs`'), its depth the nearest
    cluster of the taps around the centre tap(s)' depth (`cluster.nearest_cluster`)."""
    import drjit as dr
    ops = DrOps()

    def reduce(wo, pres, covs, centre):
        cov = T.Float(0)
        for wj, cj in zip(wo, covs):
            cov += wj * cj                  # the plain pass's coverage, same order
        zs = [tap_depth(pp, cc, ops) for pp, cc in zip(pres, covs)]
        num, den, full = nearest_cluster([z for z, _ in zs], [m for _, m in zs],
                                         [wj * pp for wj, pp in zip(wo, pres)],
                                         [wj * cc for wj, cc in zip(wo, covs)],
                                         centre, ops, fallback=list(range(len(wo))))
        return [dr.select(full, num, (num / dr.select(den > 0, den, 1.0)) * cov), cov]

    def blur_x(atlas, idx, wo, centre):
        g = [dr.gather(T.Vector2f, atlas, i) for i in idx]
        return reduce(wo, [t[0] for t in g], [t[1] for t in g], centre)

    def blur_y(tmp, idx, wo, centre):
        return reduce(wo, [dr.gather(T.Float, tmp[0], i) for i in idx],
                      [dr.gather(T.Float, tmp[1], i) for i in idx], centre)

    return blur_x, blur_y


def gaussian_steps(arrs: list, h: int, w: int, levels: int, T):
    """Gaussian-stack atlas of C flat planes (T.Float), `_plain_blurs` passes, as steps
    (`levels.run_steps`: a generator yielding what to evaluate)."""
    return _cascade(arrs, h, w, levels, T, *_plain_blurs(len(arrs), T))


def gaussian_edge_steps(arrs: list, h: int, w: int, levels: int, T):
    """Edge-aware Gaussian-stack atlas of a depth channel's two flat planes (pre, cov), as steps."""
    check_depth_planes(arrs)
    return _cascade(arrs, h, w, levels, T, *_edge_blurs(T))


def pyramid_steps(arrs: list, h: int, w: int, levels: int, T):
    """Gaussian-pyramid atlas of C flat planes (T.Float), `_plain_blurs` passes, as steps."""
    return _pyramid(arrs, h, w, levels, T, *_plain_blurs(len(arrs), T))


def pyramid_edge_steps(arrs: list, h: int, w: int, levels: int, T):
    """Edge-aware Gaussian-pyramid atlas of a depth channel's two flat planes (pre, cov), as steps."""
    check_depth_planes(arrs)
    return _pyramid(arrs, h, w, levels, T, *_edge_blurs(T))


def gaussian_device(arrs: list, h: int, w: int, levels: int, T):
    """`gaussian_steps`, run."""
    return run_steps(gaussian_steps(arrs, h, w, levels, T))


def gaussian_edge_device(arrs: list, h: int, w: int, levels: int, T):
    """`gaussian_edge_steps`, run."""
    return run_steps(gaussian_edge_steps(arrs, h, w, levels, T))


def pyramid_device(arrs: list, h: int, w: int, levels: int, T):
    """`pyramid_steps`, run."""
    return run_steps(pyramid_steps(arrs, h, w, levels, T))


def pyramid_edge_device(arrs: list, h: int, w: int, levels: int, T):
    """`pyramid_edge_steps`, run."""
    return run_steps(pyramid_edge_steps(arrs, h, w, levels, T))


RECORDS = (
    FilterMethod("gaussian", "Gaussian", 1, lambda k: 1.0, gaussian_sigma,
                 texels=lambda w, h, levels: w * h * levels,
                 device=gaussian_device, edge_device=gaussian_edge_device, steps=gaussian_steps,
                 edge_steps=gaussian_edge_steps, role=CANDIDATE),
    FilterMethod("gaussian-pyramid", "Gaussian pyramid", 2, pyramid_texel_size, gaussian_sigma,
                 texels=lambda w, h, levels: w * h * (min(PYRAMID_FULL_SLICES, levels) + 1.0 / 3.0),
                 device=pyramid_device, edge_device=pyramid_edge_device, steps=pyramid_steps,
                 edge_steps=pyramid_edge_steps),
)
