"""The `prefilter` stage: pre-filtered GBuffer channels that a cone samples at its footprint.

Two methods share one interface (a registry and a dispatcher, `PREFILTERS` and
`build_prefilter`), so the same cone code drives both:

``mip``
    A box-filtered pyramid, like hardware MIP generation. Level 0 is the
    original HxW image; level k+1 has size ceil(h_k/2) x ceil(w_k/2) and each
    of its texels is the plain average of the *valid* texels of its 2x2 block
    in level k (on an odd edge the block holds 2 or 1 texels instead of 4).
    Level k's texels are 2^k level-0 pixels wide: texel (i, j) of level k is
    centred at level-0 pixel coordinates ((j + 0.5) * 2^k, (i + 0.5) * 2^k)
    (for odd sizes the last texel row/column then reaches past the image
    edge, by less than 2^k level-0 pixels; lookups clamp to the edge texel).
    Building is O(H W) per channel.
``gaussian``
    A stack of full-resolution slices (the seed's "3D texture"): slice 0 is
    the original, slice k >= 1 is a separable blur of variance sigma_k^2 with
    sigma_k = 2^(k-1) level-0 pixels. Bilinear lookup in MIP level k is a box of
    width 2^k convolved with a tent of half-width 2^k, whose variance is
    4^k/12 + 4^k/6 = (2^(k-1))^2: slice k has the same spatial variance as
    bilinear-sampled MIP level k.
    Construction (a cascade, `cascade_step`): slice k is slice k - 1 blurred along x,
    then y, by the residual variance 4^(k-1) - 4^(k-2) = 3 * 4^(k-2) (1 for k = 1),
    with 2 GAUSS_TAPS + 1 = 11 taps spaced 2^(k-2) pixels apart (1 for k <= 2; slice 1:
    7 taps). In tap units the residual always has variance 3, so the same weights serve
    every slice and the cost per slice does not grow with sigma. Sampling slice k - 1
    every sigma_{k-1} pixels aliases by exp(-2 pi^2) ~ 3e-9 of its spectrum, since it is
    already blurred by sigma_{k-1}. The weights are a sampled Gaussian whose width is
    solved so that their variance is exact (`discrete_gaussian`), so slice k's variance is
    4^(k-1) exactly (variances add under convolution). Each pass clamps to the edge on its
    own input.
    Difference from the truncated Gaussian (`build_gaussian`: kernel truncated at
    ceil(3 sigma), normalised, clamp-to-edge once; the old construction and the test
    oracle), max abs difference over the signal range, 96x128, 8 slices:
    0.0012 on uniform noise and 0.0031 on a binary sky-coverage mask for texels at
    least 3 sigma + `cascade_support(k)` from every edge; in that border band up to
    0.12 (noise) and 0.053 (mask), because each pass repeats the blurred edge texel,
    not the original one. A 10% error in the variance raises the interior figures to
    >= 0.020 (`tests/test_prefilter.py` checks both sides).

Both are sampled "trilinearly": bilinear inside a level/slice (texel centres
at i + 0.5, clamp-to-edge) and a linear blend between the two levels around a
continuous `mip_level`. The footprint rule shared by both methods is
`footprint_level`: mip_level = log2(max(2 * radius_px, 1)), the level whose
texels are as wide as the cone's footprint diameter, clamped to [0, levels-1].

Depth (+inf = sky) is filtered with a coverage channel: the atlas stores
(depth * coverage, coverage) with coverage = 1 on surface pixels and 0 on sky
(depth 0 there), both filtered identically. A lookup returns the
coverage-weighted mean of the finite depths, or +inf where the filtered
coverage is below 0.5 (the footprint sees mostly sky). No NaN can appear.
Colour and normal channels are plain averages (not edge-aware, as in the
seed); filtered normals are not renormalised.

The depth filter (`depth_filter`, one of `DEPTH_FILTERS`) chooses how depth-like channels
(`is_depth`) are reduced. 'plain' (the default) is the above: at a silhouette a wide
footprint reads a depth between the two surfaces, a "phantom surface" no pixel has.
'edge' never averages across a depth discontinuity: a set of weighted taps (z_i, weight_i,
coverage_i) gives coverage = the plain weighted mean of coverage (the sky rule, and the
coverage component, are plain's, bitwise) and depth = the weight_i * coverage_i weighted
mean of one *cluster*: the covered taps with z_ref / (1 + EDGE_TOLERANCE) <= z_i <= z_ref
(1 + EDGE_TOLERANCE), EDGE_TOLERANCE = 0.1 a relative depth (z_ref = 2 m keeps the taps from
1.82 to 2.2 m), stored as (depth * coverage, coverage), so the atlas layout and lookups of
plain structure stay valid. Where the cluster holds every covered tap (no edge in the
footprint) the result is plain's, bitwise. z_ref (`_nearest_cluster`):
- MIP build (`build_mip_edge`): the nearest covered child of each 2x2 block, as a min-depth
  Hi-Z keeps it: an occluder never vanishes at coarse levels (it grows by up to one texel per
  level instead);
- Gaussian build (`build_gaussian_cascade_edge`), each separable pass: the centre tap's depth
  (a bilateral filter around the texel's own surface; the nearest covered tap where the
  centre is sky). Anchored at the nearest of the 3 central taps instead, the passes biased
  a floor seen at a grazing angle (depth varying > 10% across the taps) toward its near side
  and the march lost 90% of its hits on `mirror-wall` at alpha 0.4 (measured, bench/README);
- lookups (`sample`, 8 trilinear taps, weights bilinear x level weight): with a `guide` (the
  ray's depth where its step starts), the nearest tap depth at or behind guide / (1 +
  EDGE_TOLERANCE) (the farthest tap where none is): the first surface of the footprint the
  ray can still reach, so a footprint that also holds a nearer surface does not hide the one
  the ray is about to cross; without a guide, the nearest tap.
Side effects: at coarse MIP levels the foreground grows; a floor at a grazing angle whose
depth varies by more than 10% across a coarse texel is split into clusters (its MIP depth is
biased toward the near side).

All levels of one channel live in ONE flat Dr.Jit Float array (the atlas),
level after level, row-major, components interleaved; lookups are manual
bilinear `dr.gather`s (measured ~6x faster than one Texture2f per level).

Both pre-filters are built on the device (`prefilter_device`: Dr.Jit kernels fed
with flat Dr.Jit planes; `build_prefilter` sanitises and uploads numpy inputs
first), stored in the precision of the build (`precision`: 'float32', the default,
or 'float64'; `jit_types`): atlas and `inv_texel` table are float32 / float64
arrays, and `sample` computes in that precision. The MIP computes in Float64 and
rounds once (bitwise the host's float64 `build_mip`); the Gaussian computes in the
atlas precision and matches its host float64 twin `build_gaussian_cascade` to
float32 rounding (float64: bitwise). No host copy is made: `Prefiltered.host`
(numpy levels, for tests and oracles) reads a level back from the atlas on first
access. The old host construction (numpy float64; the truncated Gaussian through
dense blur matrices, O(H W (H + W)) per slice) stays as `build_prefilter_host`,
the oracle. Sizes, offsets, tap spacing and weights are opaque in the kernels, so
other resolutions and slices reuse the compiled kernels; timings in bench/README.md.
"""
from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .errors import SSCTError
from .jit_types import check_precision, jit_types, upload

DEFAULT_CHANNELS = ("depth", "normal", "direct")
SKY_COVERAGE = 0.5          # filtered depth coverage below this reads as sky (+inf)
DEPTH_FILTERS = ("plain", "edge")   # how depth-like channels are filtered (see module doc)
EDGE_TOLERANCE = 0.1        # edge filter: relative depth band of the nearest cluster

# --------------------------------------------------------------------------- host side


DEPTH_CHANNELS = ("depth", "depth1")   # depth-like channels: +inf = no surface, filtered with coverage


def is_depth(name: str) -> bool:
    """Is `name` a depth-like channel (`DEPTH_CHANNELS`: layer 0's and layer 1's view z)?"""
    return name in DEPTH_CHANNELS


def sanitize_channel(name: str, a: np.ndarray) -> np.ndarray:
    """The sanitisation rule applied to every GBuffer channel before filtering/tracing.

    depth: NaN, <= 0 and -inf become sky (+inf). Other channels: non-finite
    values become 0; colour channels (not `normal`) are also clamped to >= 0.
    Returns a new float32 array.
    """
    a = np.array(a, dtype=np.float32, copy=True)
    if is_depth(name):
        a[~(a > 0)] = np.inf            # NaN, <= 0, -inf -> sky
        return a
    a[~np.isfinite(a)] = 0.0
    if name != "normal":
        np.maximum(a, 0.0, out=a)
    return a


def check_depth_filter(depth_filter) -> str:
    """Return `depth_filter` if it is one of DEPTH_FILTERS, else raise a one-line SSCTError."""
    if depth_filter not in DEPTH_FILTERS:
        raise SSCTError(f"depth_filter: unknown depth filter '{depth_filter}', "
                        f"choose one of {', '.join(DEPTH_FILTERS)}")
    return depth_filter


class _NpOps:
    """The few array operations `_nearest_cluster` needs, for numpy (host twins)."""
    select = staticmethod(np.where)
    minimum = staticmethod(np.minimum)
    abs = staticmethod(np.abs)
    maximum = staticmethod(np.maximum)
    inf = np.inf


class _DrOps:
    """The same for Dr.Jit (device builds and lookups)."""

    def __init__(self):
        import drjit as dr
        self.select, self.minimum, self.inf = dr.select, dr.minimum, dr.inf
        self.abs, self.maximum = dr.abs, dr.maximum


def _nearest_cluster(z, covered, wpre, wcov, ref, xp, fallback=None, guide=None):
    """The edge filter's reduction of weighted depth taps (one list entry per tap).

    z[j]: the tap's depth (pre / cov; any value where not `covered[j]`), covered[j]: the tap
    counts (weight * coverage > 0), wpre[j] / wcov[j]: weight * pre and weight * cov.
    z_ref = min z over the `ref` taps that are covered (none covered: over `fallback`, if
    given); the cluster is the covered taps with z_ref / (1 + EDGE_TOLERANCE) <= z <=
    z_ref (1 + EDGE_TOLERANCE) (the lower bound only binds where `ref` is not every tap: the
    Gaussian's centre tap). Returns (num, den, full): sums of wpre and wcov over the
    cluster (in tap order, so where the cluster holds every covered tap they are bitwise the
    plain sums) and whether it does (`full`: then the plain result is the edge result).
    `guide` (a lookup's query depth: where the ray's step starts): z_ref is instead the nearest
    covered tap depth at or behind guide / (1 + EDGE_TOLERANCE) (the farthest tap where none
    is), so the cluster is the first surface of the footprint the ray can still reach.
    """
    zz = [xp.select(m, zj, xp.inf) for zj, m in zip(z, covered)]

    def zmin(idx):
        out = zz[idx[0]]
        for i in idx[1:]:
            out = xp.minimum(out, zz[i])
        return out

    zref = zmin(ref)
    if fallback is not None:
        zref = xp.select(zref < xp.inf, zref, zmin(fallback))
    if guide is not None:
        # the first surface at or behind the query: the nearest tap depth >= guide / (1 + tol)
        # (a query just behind a surface, inside its band, keeps it); none: the farthest tap
        lo = guide / (1.0 + EDGE_TOLERANCE)
        first = far = None
        for zj, m in zip(zz, covered):
            cand = xp.select(zj >= lo, zj, xp.inf)
            first = cand if first is None else xp.minimum(first, cand)
            zf = xp.select(m, zj, 0.0)
            far = zf if far is None else xp.maximum(far, zf)
        zref = xp.select(first < xp.inf, first, xp.select(zref < xp.inf, far, zref))
    hi = zref * (1.0 + EDGE_TOLERANCE)
    num = den = full = None
    for j in range(len(z)):
        inn = covered[j] & (zz[j] <= hi) & (zz[j] * (1.0 + EDGE_TOLERANCE) >= zref)
        p = xp.select(inn, wpre[j], 0.0)
        c = xp.select(inn, wcov[j], 0.0)
        f = inn | ~covered[j]
        num = p if num is None else num + p
        den = c if den is None else den + c
        full = f if full is None else full & f
    return num, den, full


def _tap_depth(pre, cov, xp):
    """pre / cov of a tap where cov > 0 (the division guarded: no 0/0), else +inf."""
    m = cov > 0
    return xp.select(m, pre / xp.select(m, cov, 1.0), xp.inf), m


def max_levels(height: int, width: int) -> int:
    """Number of MIP levels down to 1x1: 1 + ceil(log2(max(h, w)))."""
    return 1 + math.ceil(math.log2(max(height, width, 1)))


def _as_hwc(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a)
    return a[..., None] if a.ndim == 2 else a


def _planes(name: str, a: np.ndarray) -> np.ndarray:
    """HxWxC float64 planes that are filtered linearly (depth -> premultiplied + coverage)."""
    a = sanitize_channel(name, a)
    if is_depth(name):
        cov = np.isfinite(a).astype(np.float64)
        return np.stack([np.where(cov > 0, a, 0.0).astype(np.float64), cov], axis=-1)
    return _as_hwc(a).astype(np.float64)


def mip_downsample(a: np.ndarray) -> np.ndarray:
    """One MIP step of an HxWxC array: ceil(h/2) x ceil(w/2), mean of the valid texels per 2x2 block."""
    h, w = a.shape[:2]
    h2, w2 = (h + 1) // 2, (w + 1) // 2
    pad = ((0, 2 * h2 - h), (0, 2 * w2 - w), (0, 0))
    s = np.pad(a, pad)
    c = np.pad(np.ones((h, w, 1)), pad)
    s = s[0::2, 0::2] + s[1::2, 0::2] + s[0::2, 1::2] + s[1::2, 1::2]
    c = c[0::2, 0::2] + c[1::2, 0::2] + c[0::2, 1::2] + c[1::2, 1::2]
    return s / c


def build_mip(planes: np.ndarray, levels: int) -> list[np.ndarray]:
    """MIP pyramid of HxWxC planes: `levels` arrays, level 0 = the input."""
    out = [planes]
    for _ in range(levels - 1):
        out.append(mip_downsample(out[-1]))
    return out


def mip_downsample_edge(a: np.ndarray) -> np.ndarray:
    """`mip_downsample` of a depth channel's HxWx2 (pre, cov) planes with the edge filter:
    coverage = the plain mean of the in-bounds children's, depth = the mean of the children
    within EDGE_TOLERANCE of the nearest covered child (`_nearest_cluster`, equal weights),
    stored as (depth * coverage, coverage). Float64; the device's `_mip_edge_device` bitwise."""
    h, w = a.shape[:2]
    h2, w2 = (h + 1) // 2, (w + 1) // 2
    pad = ((0, 2 * h2 - h), (0, 2 * w2 - w), (0, 0))
    s = np.pad(np.asarray(a, dtype=np.float64), pad)
    c = np.pad(np.ones((h, w, 1)), pad)
    n = (c[0::2, 0::2] + c[1::2, 0::2] + c[0::2, 1::2] + c[1::2, 1::2])[..., 0]
    taps = [s[0::2, 0::2], s[1::2, 0::2], s[0::2, 1::2], s[1::2, 1::2]]
    pres, covs = [t[..., 0] for t in taps], [t[..., 1] for t in taps]
    cov = (covs[0] + covs[1] + covs[2] + covs[3]) / n
    zs = [_tap_depth(p, q, _NpOps) for p, q in zip(pres, covs)]
    num, den, full = _nearest_cluster([z for z, _ in zs], [m for _, m in zs], pres, covs,
                                      [0, 1, 2, 3], _NpOps)
    pre = np.where(full, num / n, (num / np.where(den > 0, den, 1.0)) * cov)
    return np.stack([pre, cov], axis=-1)


def build_mip_edge(planes: np.ndarray, levels: int) -> list[np.ndarray]:
    """Edge-aware MIP pyramid of a depth channel's HxWx2 (pre, cov) planes (float64, the host
    twin of `_mip_edge_device`): `levels` arrays, level 0 = the input."""
    out = [np.asarray(planes, dtype=np.float64)]
    for _ in range(levels - 1):
        out.append(mip_downsample_edge(out[-1]))
    return out


def gaussian_sigma(k: int) -> float:
    """Sigma (level-0 pixels) of Gaussian slice k: 0 for k = 0, else 2^(k-1)."""
    return 0.0 if k == 0 else float(2 ** (k - 1))


def gaussian_matrix(n: int, sigma: float) -> np.ndarray:
    """n x n matrix of a 1-D Gaussian blur, truncated at ceil(3 sigma), clamp-to-edge."""
    m = np.zeros((n, n))
    if sigma <= 0:
        np.fill_diagonal(m, 1.0)
        return m
    r = int(math.ceil(3 * sigma))
    d = np.arange(-r, r + 1)
    w = np.exp(-0.5 * (d / sigma) ** 2)
    w /= w.sum()
    rows = np.repeat(np.arange(n), d.size)
    cols = np.clip(np.arange(n)[:, None] + d[None, :], 0, n - 1).ravel()
    np.add.at(m, (rows, cols), np.tile(w, n))
    return m


def build_gaussian(planes: np.ndarray, levels: int) -> list[np.ndarray]:
    """Gaussian stack of HxWxC planes: slice k blurred with `gaussian_sigma(k)`, the kernel
    truncated at ceil(3 sigma) (the old host construction; the oracle of the device's)."""
    h, w = planes.shape[:2]
    out = []
    for k in range(levels):
        s = gaussian_sigma(k)
        if s == 0:
            out.append(planes)
            continue
        out.append(_blur_axis(_blur_axis(np.asarray(planes, dtype=np.float64), s, 0), s, 1))
    return out


def _blur_axis(a: np.ndarray, sigma: float, axis: int) -> np.ndarray:
    """Clamp-to-edge Gaussian blur along one axis, with gaussian_matrix's weights: a direct
    convolution (scipy, 'nearest' repeats the edge texel) for short kernels, the dense matrix
    (BLAS) for long ones, where it is faster (measured at 256x192: 8 vs 28 ms at sigma 4,
    25 vs 40 ms at sigma 32)."""
    wts = gaussian_weights(sigma)
    if wts.size <= 65:
        from scipy.ndimage import correlate1d
        return correlate1d(a, wts, axis=axis, mode="nearest")
    m = gaussian_matrix(a.shape[axis], sigma)
    if axis == 0:
        return (m @ a.reshape(a.shape[0], -1)).reshape(a.shape)
    return np.moveaxis(np.tensordot(m, a, axes=([1], [1])), 0, 1)


def gaussian_weights(sigma: float) -> np.ndarray:
    """Normalised 1-D Gaussian weights truncated at ceil(3 sigma) (length 2 ceil(3 sigma) + 1)."""
    r = int(math.ceil(3 * sigma))
    d = np.arange(-r, r + 1)
    w = np.exp(-0.5 * (d / sigma) ** 2)
    return w / w.sum()


# --------------------------------------------------------------------------- Gaussian cascade (host)
GAUSS_TAPS_FIRST = 3        # tap radius of slice 1 (sigma 1, spacing 1: +-3 sigma)
GAUSS_TAPS = 5              # tap radius of slices k >= 2 (residual sigma sqrt(3) taps: +-2.9 sigma)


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


def _cascade_axis(x: np.ndarray, w: np.ndarray, spacing: int, axis: int) -> np.ndarray:
    n = x.shape[axis]
    i = np.arange(n)
    r = (w.size - 1) // 2
    out = np.zeros_like(x, dtype=np.float64)
    for j, wj in zip(range(-r, r + 1), w):
        out += wj * np.take(x, np.clip(i + j * spacing, 0, n - 1), axis)
    return out


def build_gaussian_cascade(planes: np.ndarray, levels: int, variance_scale: float = 1.0) -> list[np.ndarray]:
    """The device's Gaussian stack on the host (float64): slice 0 = the input, slice k >= 1 =
    slice k - 1 blurred along x, then y, with `cascade_step(k)` (clamp-to-edge on each pass's
    input). The test oracle of `prefilter_device` (`variance_scale` only for tests)."""
    out = [np.asarray(planes, dtype=np.float64)]
    for k in range(1, levels):
        w, spacing = cascade_step(k, variance_scale)
        out.append(_cascade_axis(_cascade_axis(out[-1], w, spacing, 1), w, spacing, 0))
    return out


def _cascade_axis_edge(x: np.ndarray, w: np.ndarray, spacing: int, axis: int) -> np.ndarray:
    """One pass of `_cascade_axis` on HxWx2 (pre, cov) planes with the edge filter: coverage
    plain, depth the cluster of the taps around the centre tap's depth (around the nearest
    covered tap where the centre is not covered). Float64, the twin of `_gaussian_edge_device`'s passes."""
    n = x.shape[axis]
    i = np.arange(n)
    r = (w.size - 1) // 2
    taps = [np.take(x, np.clip(i + j * spacing, 0, n - 1), axis) for j in range(-r, r + 1)]
    cov = np.zeros(taps[0].shape[:-1], dtype=np.float64)
    for wj, t in zip(w, taps):
        cov += wj * t[..., 1]
    zs = [_tap_depth(t[..., 0], t[..., 1], _NpOps) for t in taps]
    num, den, full = _nearest_cluster([z for z, _ in zs], [m for _, m in zs],
                                      [wj * t[..., 0] for wj, t in zip(w, taps)],
                                      [wj * t[..., 1] for wj, t in zip(w, taps)],
                                      [r], _NpOps, fallback=list(range(2 * r + 1)))
    pre = np.where(full, num, (num / np.where(den > 0, den, 1.0)) * cov)
    return np.stack([pre, cov], axis=-1)


def build_gaussian_cascade_edge(planes: np.ndarray, levels: int) -> list[np.ndarray]:
    """`build_gaussian_cascade` of a depth channel's HxWx2 (pre, cov) planes with the edge
    filter in each pass (`_cascade_axis_edge`): the host float64 twin of `_gaussian_edge_device`."""
    out = [np.asarray(planes, dtype=np.float64)]
    for k in range(1, levels):
        w, spacing = cascade_step(k)
        out.append(_cascade_axis_edge(_cascade_axis_edge(out[-1], w, spacing, 1), w, spacing, 0))
    return out


@dataclass(frozen=True)
class FilterMethod:
    """A pre-filter: how to build its levels and how wide a level's texels are.

    `device` builds the atlas on the device (`prefilter_device`); `build` is the old host
    construction (`build_prefilter_host`, the oracle: for the Gaussian the truncated
    Gaussian); `twin` is the host float64 twin of what `device` builds (for the MIP the
    same function as `build`; for the Gaussian the cascade of `cascade_step`). `edge_device` /
    `edge_twin`: the same for a depth channel's (pre, cov) planes with depth_filter 'edge'
    (device build, host float64 twin; `build_prefilter_host` uses `edge_twin`). The registry,
    `PREFILTERS`, follows the device builders below.
    """
    name: str
    build: Callable[[np.ndarray, int], list[np.ndarray]]
    texel_size: Callable[[int], float]      # level k -> texel width in level-0 pixels
    sigma: Callable[[int], float]           # level k -> nominal blur (level-0 pixels), documentation
    twin: Callable[[np.ndarray, int], list[np.ndarray]]
    device: Callable                        # (planes, h, w, levels, types) -> atlas (types.Float)
    edge_twin: Callable | None = None       # depth_filter 'edge': host twin on (pre, cov) planes
    edge_device: Callable | None = None     # depth_filter 'edge': device build of (pre, cov) planes


def level_sizes(method: str, height: int, width: int, levels: int) -> tuple[tuple[int, int], ...]:
    """(h_k, w_k) of each level: halving (rounded up) for the MIP, full size for the Gaussian."""
    if method == "gaussian":
        return ((height, width),) * levels
    sizes = [(height, width)]
    for _ in range(levels - 1):
        h, w = sizes[-1]
        sizes.append(((h + 1) // 2, (w + 1) // 2))
    return tuple(sizes)


@dataclass
class Prefiltered:
    """Pre-filtered channels of one frame, in one flat Dr.Jit atlas per channel.

    `levels` is the number of levels/slices built (0 .. levels-1). Level k of
    channel c starts at texel `offsets[k]` of `atlas[c]` (C floats per texel);
    `host[c][k]` is the same level as an h_k x w_k x C numpy array of the precision's
    dtype, read back from the atlas on first access (per level, then cached): building
    creates no host copy. Coordinates are level-0 pixels (u right, v down, (0, 0) =
    top-left corner).
    """
    method: str
    levels: int
    height: int
    width: int
    channels: tuple[str, ...]
    sizes: tuple[tuple[int, int], ...]      # (h_k, w_k) per level
    texel_sizes: tuple[float, ...]          # texel width of level k in level-0 pixels
    sigmas: tuple[float, ...]               # nominal blur of level k (level-0 pixels)
    offsets: tuple[int, ...]                # first texel of level k in the atlas
    components: dict[str, int]              # floats per texel (depth: 2 = premultiplied, coverage)
    atlas: dict[str, object] = field(repr=False)      # name -> types.Float
    tables: dict[str, object] = field(repr=False)     # offset/width/height (UInt32), inv_texel (Float)
    build_s: float = 0.0
    precision: str = "float32"                        # of host, atlas, inv_texel and every lookup
    depth_filter: str = "plain"                       # DEPTH_FILTERS: how depth-like channels were built
    _host_cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def types(self):
        """The Dr.Jit types of this pre-filter's precision (`jit_types`)."""
        return jit_types(self.precision)

    @property
    def host(self) -> "_HostLevels":
        """name -> levels (a sequence of h_k x w_k x C arrays), read back lazily (see class doc)."""
        return _HostLevels(self)

    def _host_level(self, name: str, k: int) -> np.ndarray:
        cache = self._host_cache.setdefault(name, [None] * self.levels)
        if cache[k] is None:
            import drjit as dr
            T = self.types
            c = self.components[name]
            h, w = self.sizes[k]
            idx = dr.arange(T.UInt32, h * w * c) + dr.opaque(T.UInt32, self.offsets[k] * c)
            vals = dr.gather(T.Float, self.atlas[name], idx)
            cache[k] = np.array(vals, dtype=T.numpy).reshape(h, w, c)
        return cache[k]


class _HostLevels(Mapping):
    """`Prefiltered.host`: channel name -> `_ChannelLevels`."""

    def __init__(self, pref: Prefiltered):
        self._pref = pref

    def __getitem__(self, name):
        if name not in self._pref.atlas:
            raise KeyError(name)
        return _ChannelLevels(self._pref, name)

    def __iter__(self):
        return iter(self._pref.channels)

    def __len__(self):
        return len(self._pref.channels)


class _ChannelLevels(Sequence):
    """The levels of one channel as numpy arrays, each read back on first access."""

    def __init__(self, pref: Prefiltered, name: str):
        self._pref, self._name = pref, name

    def __len__(self):
        return self._pref.levels

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        k = int(k)
        if k < 0:
            k += len(self)
        if not 0 <= k < len(self):
            raise IndexError(k)
        return self._pref._host_level(self._name, k)


def _arrays_of(src, channels) -> dict[str, np.ndarray]:
    if isinstance(src, dict):
        missing = [c for c in channels if c not in src]
        if missing:
            raise SSCTError(f"channels: {missing} not among the given arrays {sorted(src)}")
        return {c: src[c] for c in channels}
    return {c: getattr(src, c) for c in channels}


def _check_method(method: str) -> FilterMethod:
    if method not in PREFILTERS:
        raise SSCTError(f"filter: unknown pre-filter '{method}', choose one of {', '.join(PREFILTERS)}")
    return PREFILTERS[method]


def _check_levels(levels, h: int, w: int) -> int:
    if h < 1 or w < 1:
        raise SSCTError(f"channels: image size {h}x{w} is empty")
    top = max_levels(h, w)
    if levels is None:
        return top
    if int(levels) < 1:
        raise SSCTError(f"levels: must be >= 1, got {levels}")
    return min(int(levels), top)


def _host_arrays(gbuffer_or_arrays, channels) -> tuple[dict[str, np.ndarray], int, int]:
    arrays = _arrays_of(gbuffer_or_arrays, channels)
    shapes = {np.shape(a)[:2] for a in arrays.values()}
    if len(shapes) != 1:
        raise SSCTError(f"channels: all channels must share one HxW size, got {sorted(shapes)}")
    h, w = shapes.pop()
    return arrays, h, w


def _tables(T, sizes, offsets, texel) -> dict[str, object]:
    import drjit as dr
    return {
        "max_level": dr.opaque(T.Float, float(len(sizes) - 1)),   # levels - 1, opaque: not in the code
        "offset": T.UInt32([int(o) for o in offsets]),
        "width": T.UInt32([int(s[1]) for s in sizes]),
        "height": T.UInt32([int(s[0]) for s in sizes]),
        "inv_texel": T.Float([1.0 / t for t in texel]),
    }


def _offsets(sizes) -> tuple[int, ...]:
    out, o = [], 0
    for hh, ww in sizes:
        out.append(o)
        o += hh * ww
    return tuple(out)


def build_prefilter(gbuffer_or_arrays, method: str = "mip", levels: int | None = None,
                    channels: tuple[str, ...] = DEFAULT_CHANNELS,
                    precision: str = "float32", depth_filter: str = "plain") -> Prefiltered:
    """Pre-filter `channels` of a GBuffer (or a dict name -> HxW / HxWxC array) on the device.

    `levels`: number of levels to build (None = down to 1x1, see `max_levels`;
    larger values are clamped to that). Inputs are sanitised with
    `sanitize_channel` first (to float32), uploaded as one flat array per component in
    `precision` ('float32' | 'float64', the precision of the atlas and of `sample`), and
    filtered by `prefilter_device`. `depth_filter` ('plain' | 'edge', see module doc): how
    the depth-like channels are filtered.
    """
    check_precision(precision)
    T = jit_types(precision)
    _check_method(method)
    check_depth_filter(depth_filter)
    t0 = time.perf_counter()
    arrays, h, w = _host_arrays(gbuffer_or_arrays, channels)
    levels = _check_levels(levels, h, w)
    planes = {}
    for name, a in arrays.items():
        a = sanitize_channel(name, a)
        a = a[..., None] if a.ndim == 2 else a
        planes[name] = [upload(T.Float, np.ascontiguousarray(a[..., c], dtype=T.numpy))
                        for c in range(a.shape[2])]
    pref = prefilter_device(planes, h, w, method, levels, precision, depth_filter)
    pref.build_s = time.perf_counter() - t0
    return pref


def build_prefilter_host(gbuffer_or_arrays, method: str = "mip", levels: int | None = None,
                         channels: tuple[str, ...] = DEFAULT_CHANNELS,
                         precision: str = "float32", depth_filter: str = "plain") -> Prefiltered:
    """`build_prefilter` the old way, on the host (numpy, float64; the Gaussian truncated at
    ceil(3 sigma), `build_gaussian`), then uploaded: the oracle of the device build. Same
    arguments and result type; `host` is filled from the numpy levels. With `depth_filter`
    'edge' the depth-like channels are built by the method's edge twin (`build_mip_edge`,
    `build_gaussian_cascade_edge`: for the Gaussian the cascade, not the truncated Gaussian);
    the other channels as with 'plain'."""
    check_precision(precision)
    T = jit_types(precision)
    fm = _check_method(method)
    check_depth_filter(depth_filter)
    t0 = time.perf_counter()
    arrays, h, w = _host_arrays(gbuffer_or_arrays, channels)
    levels = _check_levels(levels, h, w)
    host, atlas, comps = {}, {}, {}
    sizes = None
    for name, a in arrays.items():
        build = fm.edge_twin if (depth_filter == "edge" and is_depth(name)) else fm.build
        lv = [x.astype(T.numpy) for x in build(_planes(name, a), levels)]
        host[name] = lv
        comps[name] = lv[0].shape[2]
        atlas[name] = T.Float(np.concatenate([x.ravel() for x in lv]))
        sizes = tuple((x.shape[0], x.shape[1]) for x in lv)
    offsets = _offsets(sizes)
    texel = tuple(fm.texel_size(k) for k in range(levels))
    pref = Prefiltered(method=method, levels=levels, height=h, width=w, channels=tuple(arrays),
                       sizes=sizes, texel_sizes=texel, sigmas=tuple(fm.sigma(k) for k in range(levels)),
                       offsets=offsets, components=comps, atlas=atlas, tables=_tables(T, sizes, offsets, texel),
                       build_s=time.perf_counter() - t0, precision=precision, depth_filter=depth_filter)
    pref._host_cache.update(host)
    return pref


# --------------------------------------------------------------------------- device build


def prefilter_device(planes: dict[str, list], height: int, width: int, method: str, levels: int,
                     precision: str = "float32", depth_filter: str = "plain") -> Prefiltered:
    """Pre-filter flat Dr.Jit planes on the device; no per-pixel host work, no host copy.

    `planes[name]`: a list of `jit_types(precision).Float` arrays of width height * width
    (row-major), one per component, already sanitised (`sanitize_channel`'s rule); for
    `depth` ONE array (+inf = sky), from which the (depth * coverage, coverage) pair is
    formed here. `levels` is clamped to `max_levels` (None = all). Returns the same
    `Prefiltered` (atlas layout, tables) as `build_prefilter_host`; `host` reads back lazily.
    The filtering computes in Float64 in both precisions (the MIP bitwise like the host's
    float64 `build_mip`, rounded once into the atlas). `depth_filter` 'edge': the depth-like
    channels are built by the method's `edge_device` (module doc), the others as with 'plain'.
    """
    import drjit as dr

    check_precision(precision)
    T = jit_types(precision)
    fm = _check_method(method)
    check_depth_filter(depth_filter)
    h, w = int(height), int(width)
    levels = _check_levels(levels, h, w)
    t0 = time.perf_counter()
    atlas, comps = {}, {}
    for name, arrs in planes.items():
        arrs = [arrs] if dr.is_array_v(arrs) else list(arrs)
        if is_depth(name) and len(arrs) != 1:
            raise SSCTError(f"channels: depth takes one plane (the sanitised depth), got {len(arrs)}")
        if not 1 <= len(arrs) <= 3:
            raise SSCTError(f"channels: {name} has {len(arrs)} planes, expected 1 to 3")
        for a in arrs:
            if not isinstance(a, T.Float):
                raise SSCTError(f"channels: {name} planes must be {T.Float.__name__} ({precision}), "
                                f"got {type(a).__name__}")
            if dr.width(a) != h * w:
                raise SSCTError(f"channels: {name} plane has {dr.width(a)} values, expected {h}x{w} = {h * w}")
        if is_depth(name):
            cov = dr.isfinite(arrs[0])
            arrs = [dr.select(cov, arrs[0], 0.0), T.Float(cov)]
        comps[name] = len(arrs)
        build = fm.edge_device if (depth_filter == "edge" and is_depth(name)) else fm.device
        atlas[name] = build(arrs, h, w, levels, T)
    dr.eval(*atlas.values())
    dr.sync_thread()
    sizes = level_sizes(method, h, w, levels)
    offsets = _offsets(sizes)
    texel = tuple(fm.texel_size(k) for k in range(levels))
    return Prefiltered(method=method, levels=levels, height=h, width=w, channels=tuple(planes),
                       sizes=sizes, texel_sizes=texel, sigmas=tuple(fm.sigma(k) for k in range(levels)),
                       offsets=offsets, components=comps, atlas=atlas,
                       tables=_tables(T, sizes, offsets, texel),
                       build_s=time.perf_counter() - t0, precision=precision, depth_filter=depth_filter)


def _f64():
    return jit_types("float64")


def _divmod(i, n, inv_n):
    """(i // n, i % n) for UInt32 i and an opaque UInt32 n with Float64 inv_n = 1 / n: the
    quotient is floor((i + 1/2) / n), whose fraction lies >= 1/(2n) from an integer, so the
    float64 product cannot round across one (for i < 2^32). No integer division in the kernel."""
    import drjit as dr
    F = _f64()
    q = F.UInt32(dr.floor((F.Float(i) + 0.5) * inv_n))
    return q, i - q * n


def _opaque_size(n: int):
    """An opaque size and its float64 inverse (sizes stay out of the kernels' source)."""
    import drjit as dr
    F = _f64()
    return dr.opaque(F.UInt32, n), dr.opaque(F.Float, 1.0 / n)


def _scatter_planes(atlas, arrs: list, offset: int = 0):
    """Write C planes into `atlas` from texel `offset` on, components interleaved (one kernel)."""
    import drjit as dr
    F = _f64()
    C = len(arrs)
    lane = dr.arange(F.UInt32, dr.width(arrs[0])) * C + dr.opaque(F.UInt32, offset * C)
    for c, a in enumerate(arrs):
        dr.scatter(atlas, type(atlas)(a), lane + c)


def _mip_device(arrs: list, h: int, w: int, levels: int, T):
    """MIP atlas of C planes: level k+1 = mean of the in-bounds texels of each 2x2 block of
    level k (as `mip_downsample`, in the same order, in Float64: bitwise the host's), one
    gather kernel per level on interleaved texels; each level is then scattered into the
    T.Float atlas (rounded once). Level sizes are opaque: one kernel serves all levels."""
    import drjit as dr
    F = _f64()
    C = len(arrs)
    sizes = level_sizes("mip", h, w, levels)
    offsets = _offsets(sizes)
    total = offsets[-1] + sizes[-1][0] * sizes[-1][1]
    atlas = dr.empty(T.Float, C * total)
    _scatter_planes(atlas, arrs)
    if levels == 1:
        return atlas
    prev = dr.empty(F.Float, C * h * w)
    _scatter_planes(prev, arrs)
    for k in range(1, levels):
        (hp, wp), (hk, wk) = sizes[k - 1], sizes[k]
        wk_op, inv_wk = _opaque_size(wk)
        hp_op, _ = _opaque_size(hp)
        wp_op, _ = _opaque_size(wp)
        lane = dr.arange(F.UInt32, C * hk * wk)
        p = lane // C
        c = lane - p * C
        i, j = _divmod(p, wk_op, inv_wk)
        y0, x0 = 2 * i, 2 * j
        my, mx = y0 + 1 < hp_op, x0 + 1 < wp_op

        def tap(y, x, m):
            return dr.gather(F.Float, prev, (y * wp_op + x) * C + c, m)

        s = tap(y0, x0, True) + tap(y0 + 1, x0, my) + tap(y0, x0 + 1, mx) + tap(y0 + 1, x0 + 1, my & mx)
        prev = s / ((1.0 + F.Float(my)) * (1.0 + F.Float(mx)))
        dr.eval(prev)
        dr.scatter(atlas, T.Float(prev), lane + dr.opaque(F.UInt32, offsets[k] * C))
        dr.eval(atlas)
    return atlas


def _texel_grid(h: int, w: int, T):
    """One lane per texel of an h x w slice: (lane, x, y, x and y as Int32, y * w, w, h), the
    sizes opaque (every slice and resolution reuses the kernels)."""
    import drjit as dr
    w_op, inv_w = _opaque_size(w)
    h_op, _ = _opaque_size(h)
    p = dr.arange(T.UInt32, h * w)
    y, x = _divmod(p, w_op, inv_w)
    y, x, w_u, h_u = T.UInt32(y), T.UInt32(x), T.UInt32(w_op), T.UInt32(h_op)
    return p, x, y, T.Int32(x), T.Int32(y), y * w_u, w_u, h_u


def _cascade_taps(k: int, hw: int, T):
    """Slice k's pass as opaque kernel inputs: (tap radius, weights, tap spacing, first texel
    of slice k - 1 in the atlas)."""
    import drjit as dr
    wts, spacing = cascade_step(k)
    return ((wts.size - 1) // 2, [dr.opaque(T.Float, float(v)) for v in wts],
            dr.opaque(T.Int32, spacing), dr.opaque(T.UInt32, (k - 1) * hw))


def _gaussian_device(arrs: list, h: int, w: int, levels: int, T):
    """Gaussian-stack atlas of C planes: slice 0 = the input, slice k >= 1 = slice k - 1
    blurred along x then y by `cascade_step(k)`: 2 GAUSS_TAPS + 1 taps every 2^(k-2) pixels,
    so the cost per slice is the same whatever sigma. One lane per texel carries all C
    components (a C-vector gather per tap along x; one gather per component along y, from
    planar scratch arrays); two kernels per slice (x pass into the scratch planes, y pass
    into the atlas), computed in the atlas precision. Sizes, spacing,
    weights and offsets are opaque: the same two kernels serve every slice and resolution."""
    import drjit as dr
    C = len(arrs)
    V = {1: T.Float, 2: T.Vector2f, 3: T.Vector3f}[C]
    hw = h * w
    atlas = dr.empty(T.Float, levels * C * hw)
    _scatter_planes(atlas, arrs)
    dr.eval(atlas)
    if levels == 1:
        return atlas
    p, x, y, xi, yi, row, w_u, h_u = _texel_grid(h, w, T)
    for k in range(1, levels):
        r, wo, step, src = _cascade_taps(k, hw, T)
        acc = V(0)
        for j in range(-r, r + 1):
            xx = T.UInt32(dr.clip(xi + j * step, 0, T.Int32(w_u) - 1))
            acc += wo[j + r] * dr.gather(V, atlas, src + row + xx)
        tmp = [acc[c] for c in range(C)] if C > 1 else [acc]    # one plane per component
        dr.eval(tmp)
        out = [T.Float(0)] * C
        for j in range(-r, r + 1):
            yy = T.UInt32(dr.clip(yi + j * step, 0, T.Int32(h_u) - 1))
            src_i = yy * w_u + x
            out = [o + wo[j + r] * dr.gather(T.Float, t, src_i) for o, t in zip(out, tmp)]
        dst = (p + dr.opaque(T.UInt32, k * hw)) * C
        for c in range(C):
            dr.scatter(atlas, out[c], dst + c)
        dr.eval(atlas)
    return atlas


def _mip_edge_device(arrs: list, h: int, w: int, levels: int, T):
    """Edge-aware MIP atlas of a depth channel's (pre, cov) planes: level k+1's coverage is the
    plain mean of its in-bounds 2x2 children's (the plain `_mip_device`'s, bitwise), its depth
    the mean of the children in the nearest cluster (`mip_downsample_edge`, bitwise: Float64,
    same order, rounded once into the atlas). One lane per texel, the two components in two
    Float64 planes; sizes opaque: one kernel serves all levels."""
    import drjit as dr
    F = _f64()
    ops = _DrOps()
    if len(arrs) != 2:
        raise SSCTError(f"channels: the edge depth filter takes (pre, cov) planes, got {len(arrs)}")
    sizes = level_sizes("mip", h, w, levels)
    offsets = _offsets(sizes)
    total = offsets[-1] + sizes[-1][0] * sizes[-1][1]
    atlas = dr.empty(T.Float, 2 * total)
    _scatter_planes(atlas, arrs)
    if levels == 1:
        return atlas
    pre_p, cov_p = F.Float(arrs[0]), F.Float(arrs[1])
    for k in range(1, levels):
        (hp, wp), (hk, wk) = sizes[k - 1], sizes[k]
        wk_op, inv_wk = _opaque_size(wk)
        hp_op, _ = _opaque_size(hp)
        wp_op, _ = _opaque_size(wp)
        lane = dr.arange(F.UInt32, hk * wk)
        i, j = _divmod(lane, wk_op, inv_wk)
        y0, x0 = 2 * i, 2 * j
        my, mx = y0 + 1 < hp_op, x0 + 1 < wp_op
        idx = [(y0, x0, F.Bool(True)), (y0 + 1, x0, my), (y0, x0 + 1, mx), (y0 + 1, x0 + 1, my & mx)]
        pres = [dr.gather(F.Float, pre_p, yy * wp_op + xx, m) for yy, xx, m in idx]
        covs = [dr.gather(F.Float, cov_p, yy * wp_op + xx, m) for yy, xx, m in idx]
        n = (1.0 + F.Float(my)) * (1.0 + F.Float(mx))
        cov = (covs[0] + covs[1] + covs[2] + covs[3]) / n
        zs = [_tap_depth(pp, cc, ops) for pp, cc in zip(pres, covs)]
        num, den, full = _nearest_cluster([z for z, _ in zs], [m for _, m in zs], pres, covs,
                                          [0, 1, 2, 3], ops)
        pre = dr.select(full, num / n, (num / dr.select(den > 0, den, 1.0)) * cov)
        dst = 2 * lane + dr.opaque(F.UInt32, offsets[k] * 2)
        dr.scatter(atlas, T.Float(pre), dst)
        dr.scatter(atlas, T.Float(cov), dst + 1)
        pre_p, cov_p = pre, cov
        dr.eval(pre_p, cov_p, atlas)
    return atlas


def _gaussian_edge_device(arrs: list, h: int, w: int, levels: int, T):
    """Edge-aware Gaussian-stack atlas of a depth channel's (pre, cov) planes: the cascade of
    `_gaussian_device` (same taps, weights, spacing, two kernels per slice, atlas precision),
    each pass's coverage plain (bitwise `_gaussian_device`'s), its depth the nearest cluster
    of the taps around the centre tap's depth (`_cascade_axis_edge`, the host twin).
    Sizes, spacing, weights and offsets opaque."""
    import drjit as dr
    ops = _DrOps()
    if len(arrs) != 2:
        raise SSCTError(f"channels: the edge depth filter takes (pre, cov) planes, got {len(arrs)}")
    hw = h * w
    atlas = dr.empty(T.Float, levels * 2 * hw)
    _scatter_planes(atlas, arrs)
    dr.eval(atlas)
    if levels == 1:
        return atlas
    p, x, y, xi, yi, row, w_u, h_u = _texel_grid(h, w, T)

    def reduce(wo, pres, covs, r):
        cov = T.Float(0)
        for wj, cj in zip(wo, covs):
            cov += wj * cj                  # the plain pass's coverage, same order
        zs = [_tap_depth(pp, cc, ops) for pp, cc in zip(pres, covs)]
        num, den, full = _nearest_cluster([z for z, _ in zs], [m for _, m in zs],
                                          [wj * pp for wj, pp in zip(wo, pres)],
                                          [wj * cc for wj, cc in zip(wo, covs)],
                                          [r], ops, fallback=list(range(2 * r + 1)))
        return dr.select(full, num, (num / dr.select(den > 0, den, 1.0)) * cov), cov

    for k in range(1, levels):
        r, wo, step, src = _cascade_taps(k, hw, T)
        g = []
        for j in range(-r, r + 1):
            xx = T.UInt32(dr.clip(xi + j * step, 0, T.Int32(w_u) - 1))
            g.append(dr.gather(T.Vector2f, atlas, src + row + xx))
        tmp = list(reduce(wo, [t[0] for t in g], [t[1] for t in g], r))   # (pre, cov) planes
        dr.eval(tmp)
        pres, covs = [], []
        for j in range(-r, r + 1):
            yy = T.UInt32(dr.clip(yi + j * step, 0, T.Int32(h_u) - 1))
            src_i = yy * w_u + x
            pres.append(dr.gather(T.Float, tmp[0], src_i))
            covs.append(dr.gather(T.Float, tmp[1], src_i))
        out = reduce(wo, pres, covs, r)
        dst = (p + dr.opaque(T.UInt32, k * hw)) * 2
        for c in range(2):
            dr.scatter(atlas, out[c], dst + c)
        dr.eval(atlas)
    return atlas


PREFILTERS: dict[str, FilterMethod] = {
    "mip": FilterMethod("mip", build_mip, lambda k: float(2 ** k), lambda k: 0.0 if k == 0 else 2.0 ** (k - 1),
                        twin=build_mip, device=_mip_device, edge_twin=build_mip_edge,
                        edge_device=_mip_edge_device),
    "gaussian": FilterMethod("gaussian", build_gaussian, lambda k: 1.0, gaussian_sigma,
                             twin=build_gaussian_cascade, device=_gaussian_device,
                             edge_twin=build_gaussian_cascade_edge, edge_device=_gaussian_edge_device),
}


# --------------------------------------------------------------------------- lookups (Dr.Jit)


def footprint_level(radius_px, levels):
    """Continuous level for a cone footprint of `radius_px` (level-0 pixels, Dr.Jit Float).

    mip_level = log2(max(2 * radius_px, 1)), clamped to [0, levels - 1]. `levels`: an int, or
    a `Prefiltered`/view whose opaque `tables["max_level"]` (levels - 1) keeps the level
    count out of the kernel's code.
    """
    import drjit as dr
    top = _max_level(levels)
    return dr.clip(dr.log2(dr.maximum(2.0 * radius_px, 1.0)), 0.0, top)


def _max_level(levels):
    if isinstance(levels, int):
        return float(levels - 1)
    return levels.tables["max_level"]


def _bilinear(pref: Prefiltered, name: str, vtype, k, u, v, active):
    """Bilinear sample of level `k` (UInt32 per lane) at level-0 pixel coords (u, v),
    in the pre-filter's precision (`pref.types`)."""
    return _lerp_taps(*_bilinear_taps(pref, name, vtype, k, u, v, active))


def _lerp_taps(c00, c10, c01, c11, fx, fy):
    top = c00 + (c10 - c00) * fx
    bot = c01 + (c11 - c01) * fx
    return top + (bot - top) * fy


def _bilinear_taps(pref: Prefiltered, name: str, vtype, k, u, v, active):
    """The 4 texels (c00, c10, c01, c11: x then y) and fractions (fx, fy) of `_bilinear`."""
    import drjit as dr
    T = pref.types       # float32: exactly mi.Float, mi.UInt32, ...; float64: Float64, ...
    t = pref.tables
    offset = dr.gather(T.UInt32, t["offset"], k, active)
    w = dr.gather(T.UInt32, t["width"], k, active)
    h = dr.gather(T.UInt32, t["height"], k, active)
    inv = dr.gather(T.Float, t["inv_texel"], k, active)
    x = u * inv - 0.5                      # continuous texel coordinates of level k
    y = v * inv - 0.5
    x0f, y0f = dr.floor(x), dr.floor(y)
    fx, fy = x - x0f, y - y0f
    wm1, hm1 = T.Int32(w) - 1, T.Int32(h) - 1
    x0 = dr.clip(T.Int32(x0f), 0, wm1)
    x1 = dr.clip(T.Int32(x0f) + 1, 0, wm1)
    y0 = dr.clip(T.Int32(y0f), 0, hm1)
    y1 = dr.clip(T.Int32(y0f) + 1, 0, hm1)
    row0 = T.UInt32(y0) * w + offset
    row1 = T.UInt32(y1) * w + offset
    data = pref.atlas[name]
    c00 = dr.gather(vtype, data, row0 + T.UInt32(x0), active)
    c10 = dr.gather(vtype, data, row0 + T.UInt32(x1), active)
    c01 = dr.gather(vtype, data, row1 + T.UInt32(x0), active)
    c11 = dr.gather(vtype, data, row1 + T.UInt32(x1), active)
    return c00, c10, c01, c11, fx, fy


def sample(pref: Prefiltered, name: str, u, v, mip_level, active=True, guide=None):
    """Trilinear lookup of channel `name` at level-0 pixel coords (u, v) and continuous `mip_level`.

    Returns a Dr.Jit Float for depth (view-space z, +inf = sky, see module
    doc) and a Vector3f for 3-component channels, of the pre-filter's precision
    (`pref.types`; u, v and mip_level are converted to it). Lanes with `active` False
    read nothing and return 0 (depth: +inf). A depth-like channel of a pre-filter built with
    depth_filter 'edge' (`getattr(pref, "depth_filter", "plain")`: a `Prefiltered` or a view)
    returns one cluster of the 8 taps (module doc), the sky rule unchanged: the nearest, or
    with `guide` (view z where the querying ray's step starts; ignored by 'plain') the first
    surface at or behind it.
    """
    import drjit as dr
    if is_depth(name) and check_depth_filter(getattr(pref, "depth_filter", "plain")) == "edge":
        return _sample_depth_edge(pref, name, u, v, mip_level, active, guide)
    vtype, active, u, v, blend, k0, k1 = _lookup_setup(pref, name, u, v, mip_level, active)
    s0 = _bilinear(pref, name, vtype, k0, u, v, active)
    # the upper level only where it is blended in: a mirror's cone (level 0) and the last
    # level read one level, and masked gathers touch no memory (the result is the same:
    # s1 = 0 there and (0 - s0) * 0 adds a zero)
    s1 = _bilinear(pref, name, vtype, k1, u, v, active & (blend > 0) & (k1 != k0))
    s = s0 + (s1 - s0) * blend
    if is_depth(name):
        pre, cov = s[0], s[1]
        return dr.select(active & (cov >= SKY_COVERAGE), pre / dr.maximum(cov, SKY_COVERAGE), dr.inf)
    return s


def _lookup_setup(pref, name: str, u, v, mip_level, active):
    """What both lookups start from: (vector type, active, u, v, blend, k0, k1) in the
    pre-filter's precision, k0 / k1 the two levels around the clamped continuous level."""
    import drjit as dr
    T = pref.types
    vtype = {1: T.Float, 2: T.Vector2f, 3: T.Vector3f}[pref.components[name]]
    active = T.Bool(active)
    u, v = T.Float(u), T.Float(v)
    top = pref.tables["max_level"] if "max_level" in pref.tables else float(pref.levels - 1)
    lod = dr.clip(T.Float(mip_level), 0.0, top)
    k0f = dr.floor(lod)
    blend = lod - k0f
    k0 = T.UInt32(k0f)
    return vtype, active, u, v, blend, k0, dr.minimum(k0 + 1, T.UInt32(top))


def _sample_depth_edge(pref, name: str, u, v, mip_level, active=True, guide=None):
    """`sample` of a depth-like channel with depth_filter 'edge': the same 8 taps (4 per level;
    the upper level's masked where it is not blended in: weight 0) with weights W_i = bilinear
    x level weight; coverage = the plain trilinear one (bitwise `sample`'s: the sky rule is
    unchanged), depth = one cluster of the taps (`_nearest_cluster`, weights W_i cov_i: z_ref the
    nearest tap with W_i cov_i > 0, or with a `guide` the first at or behind it), the plain
    result where the cluster holds every weighted tap. Divisions guarded: no NaN; inactive
    lanes +inf."""
    import drjit as dr
    T = pref.types
    vtype, active, u, v, blend, k0, k1 = _lookup_setup(pref, name, u, v, mip_level, active)
    t0 = _bilinear_taps(pref, name, vtype, k0, u, v, active)
    t1 = _bilinear_taps(pref, name, vtype, k1, u, v, active & (blend > 0) & (k1 != k0))
    s0, s1 = _lerp_taps(*t0), _lerp_taps(*t1)
    s = s0 + (s1 - s0) * blend
    pre, cov = s[0], s[1]
    plain = pre / dr.maximum(cov, SKY_COVERAGE)
    ops = _DrOps()
    z, covered, wpre, wcov = [], [], [], []
    for (c00, c10, c01, c11, fx, fy), lw in ((t0, 1.0 - blend), (t1, blend)):
        gx, gy = 1.0 - fx, 1.0 - fy
        for c, bw in ((c00, gx * gy), (c10, fx * gy), (c01, gx * fy), (c11, fx * fy)):
            wt = bw * lw
            zi, _ = _tap_depth(c[0], c[1], ops)
            wc = wt * c[1]
            z.append(zi)
            covered.append(wc > 0)
            wpre.append(wt * c[0])
            wcov.append(wc)
    num, den, full = _nearest_cluster(z, covered, wpre, wcov, list(range(8)), ops,
                                      guide=None if guide is None else T.Float(guide))
    edge = dr.select(full | ~(den > 0), plain, num / dr.select(den > 0, den, 1.0))
    return dr.select(active & (cov >= SKY_COVERAGE), edge, dr.inf)
