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
    the original, slice k >= 1 is a separable Gaussian blur with
    sigma_k = 2^(k-1) level-0 pixels (kernel truncated at ceil(3 sigma),
    normalised, clamp-to-edge). Bilinear lookup in MIP level k is a box of
    width 2^k convolved with a tent of half-width 2^k, whose variance is
    4^k/12 + 4^k/6 = (2^(k-1))^2: slice k has the same spatial variance as
    bilinear-sampled MIP level k. Each slice is built with two dense
    clamp-folded blur matrices (H x H and W x W, BLAS), O(H W (H + W)) per
    slice and channel: fine up to ~1024^2, slow beyond.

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

All levels of one channel live in ONE flat Dr.Jit Float array (the atlas),
level after level, row-major, components interleaved; lookups are manual
bilinear `dr.gather`s (measured ~6x faster than one Texture2f per level).
Building happens on the host (numpy, float64), stored in the precision of the build
(`precision`: 'float32', the default, or 'float64'; `jit_types`): host levels, atlas and
`inv_texel` table are then float32 / float64 arrays, and `sample` computes in that precision.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .errors import SSCTError
from .jit_types import check_precision, jit_types

DEFAULT_CHANNELS = ("depth", "normal", "direct")
SKY_COVERAGE = 0.5          # filtered depth coverage below this reads as sky (+inf)

# --------------------------------------------------------------------------- host side


def sanitize_channel(name: str, a: np.ndarray) -> np.ndarray:
    """The sanitisation rule applied to every GBuffer channel before filtering/tracing.

    depth: NaN, <= 0 and -inf become sky (+inf). Other channels: non-finite
    values become 0; colour channels (not `normal`) are also clamped to >= 0.
    Returns a new float32 array.
    """
    a = np.array(a, dtype=np.float32, copy=True)
    if name == "depth":
        a[~(a > 0)] = np.inf            # NaN, <= 0, -inf -> sky
        return a
    a[~np.isfinite(a)] = 0.0
    if name != "normal":
        np.maximum(a, 0.0, out=a)
    return a


def max_levels(height: int, width: int) -> int:
    """Number of MIP levels down to 1x1: 1 + ceil(log2(max(h, w)))."""
    return 1 + math.ceil(math.log2(max(height, width, 1)))


def _as_hwc(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a)
    return a[..., None] if a.ndim == 2 else a


def _planes(name: str, a: np.ndarray) -> np.ndarray:
    """HxWxC float64 planes that are filtered linearly (depth -> premultiplied + coverage)."""
    a = sanitize_channel(name, a)
    if name == "depth":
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
    """Gaussian stack of HxWxC planes: slice k blurred with `gaussian_sigma(k)`."""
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


@dataclass(frozen=True)
class FilterMethod:
    """A pre-filter: how to build its levels and how wide a level's texels are."""
    name: str
    build: Callable[[np.ndarray, int], list[np.ndarray]]
    texel_size: Callable[[int], float]      # level k -> texel width in level-0 pixels
    sigma: Callable[[int], float]           # level k -> nominal blur (level-0 pixels), documentation


PREFILTERS: dict[str, FilterMethod] = {
    "mip": FilterMethod("mip", build_mip, lambda k: float(2 ** k), lambda k: 0.0 if k == 0 else 2.0 ** (k - 1)),
    "gaussian": FilterMethod("gaussian", build_gaussian, lambda k: 1.0, gaussian_sigma),
}


@dataclass
class Prefiltered:
    """Pre-filtered channels of one frame, in one flat Dr.Jit atlas per channel.

    `levels` is the number of levels/slices built (0 .. levels-1). Level k of
    channel c is `host[c][k]` (h_k x w_k x C float32) and starts at texel
    `offsets[k]` of `atlas[c]` (C floats per texel). Coordinates are level-0
    pixels (u right, v down, (0, 0) = top-left corner).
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
    host: dict[str, list[np.ndarray]] = field(repr=False)
    atlas: dict[str, object] = field(repr=False)      # name -> types.Float
    tables: dict[str, object] = field(repr=False)     # offset/width/height (UInt32), inv_texel (Float)
    build_s: float = 0.0
    precision: str = "float32"                        # of host, atlas, inv_texel and every lookup

    @property
    def types(self):
        """The Dr.Jit types of this pre-filter's precision (`jit_types`)."""
        return jit_types(self.precision)


def _arrays_of(src, channels) -> dict[str, np.ndarray]:
    if isinstance(src, dict):
        missing = [c for c in channels if c not in src]
        if missing:
            raise SSCTError(f"channels: {missing} not among the given arrays {sorted(src)}")
        return {c: src[c] for c in channels}
    return {c: getattr(src, c) for c in channels}


def build_prefilter(gbuffer_or_arrays, method: str = "mip", levels: int | None = None,
                    channels: tuple[str, ...] = DEFAULT_CHANNELS,
                    precision: str = "float32") -> Prefiltered:
    """Pre-filter `channels` of a GBuffer (or a dict name -> HxW / HxWxC array).

    `levels`: number of levels to build (None = down to 1x1, see `max_levels`;
    larger values are clamped to that). Inputs are sanitised with
    `sanitize_channel` first (to float32). `precision` ('float32' | 'float64'): the dtype
    the float64 filtering is stored in and the precision of the atlas and of `sample`.
    """
    import drjit as dr  # noqa: F401 - the variant must already be set

    check_precision(precision)
    T = jit_types(precision)
    if method not in PREFILTERS:
        raise SSCTError(f"filter: unknown pre-filter '{method}', choose one of {', '.join(PREFILTERS)}")
    t0 = time.perf_counter()
    fm = PREFILTERS[method]
    arrays = _arrays_of(gbuffer_or_arrays, channels)
    shapes = {np.shape(a)[:2] for a in arrays.values()}
    if len(shapes) != 1:
        raise SSCTError(f"channels: all channels must share one HxW size, got {sorted(shapes)}")
    h, w = shapes.pop()
    if h < 1 or w < 1:
        raise SSCTError(f"channels: image size {h}x{w} is empty")
    top = max_levels(h, w)
    if levels is None:
        levels = top
    if int(levels) < 1:
        raise SSCTError(f"levels: must be >= 1, got {levels}")
    levels = min(int(levels), top)

    host, atlas, comps = {}, {}, {}
    sizes = None
    for name, a in arrays.items():
        lv = [x.astype(T.numpy) for x in fm.build(_planes(name, a), levels)]
        host[name] = lv
        comps[name] = lv[0].shape[2]
        atlas[name] = T.Float(np.concatenate([x.ravel() for x in lv]))
        sizes = tuple((x.shape[0], x.shape[1]) for x in lv)
    offsets = tuple(int(o) for o in np.cumsum([0] + [hh * ww for hh, ww in sizes[:-1]]))
    texel = tuple(fm.texel_size(k) for k in range(levels))
    tables = {
        "offset": T.UInt32(np.array(offsets, dtype=np.uint32)),
        "width": T.UInt32(np.array([s[1] for s in sizes], dtype=np.uint32)),
        "height": T.UInt32(np.array([s[0] for s in sizes], dtype=np.uint32)),
        "inv_texel": T.Float(np.array([1.0 / t for t in texel], dtype=T.numpy)),
    }
    return Prefiltered(method=method, levels=levels, height=h, width=w, channels=tuple(arrays),
                       sizes=sizes, texel_sizes=texel, sigmas=tuple(fm.sigma(k) for k in range(levels)),
                       offsets=offsets, components=comps, host=host, atlas=atlas, tables=tables,
                       build_s=time.perf_counter() - t0, precision=precision)


# --------------------------------------------------------------------------- Dr.Jit side


def footprint_level(radius_px, levels: int):
    """Continuous level for a cone footprint of `radius_px` (level-0 pixels, Dr.Jit Float).

    mip_level = log2(max(2 * radius_px, 1)), clamped to [0, levels - 1].
    """
    import drjit as dr
    return dr.clip(dr.log2(dr.maximum(2.0 * radius_px, 1.0)), 0.0, float(levels - 1))


def _bilinear(pref: Prefiltered, name: str, vtype, k, u, v, active):
    """Bilinear sample of level `k` (UInt32 per lane) at level-0 pixel coords (u, v),
    in the pre-filter's precision (`pref.types`)."""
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
    top = c00 + (c10 - c00) * fx
    bot = c01 + (c11 - c01) * fx
    return top + (bot - top) * fy


def sample(pref: Prefiltered, name: str, u, v, mip_level, active=True):
    """Trilinear lookup of channel `name` at level-0 pixel coords (u, v) and continuous `mip_level`.

    Returns a Dr.Jit Float for depth (view-space z, +inf = sky, see module
    doc) and a Vector3f for 3-component channels, of the pre-filter's precision
    (`pref.types`; u, v and mip_level are converted to it). Lanes with `active` False
    read nothing and return 0 (depth: +inf).
    """
    import drjit as dr
    T = pref.types       # float32: exactly mi.Float, mi.Vector3f, ...; float64: Float64, ...
    ncomp = pref.components[name]
    vtype = {1: T.Float, 2: T.Vector2f, 3: T.Vector3f}[ncomp]
    active = T.Bool(active)
    u, v = T.Float(u), T.Float(v)
    lod = dr.clip(T.Float(mip_level), 0.0, float(pref.levels - 1))
    k0f = dr.floor(lod)
    blend = lod - k0f
    k0 = T.UInt32(k0f)
    k1 = dr.minimum(k0 + 1, pref.levels - 1)
    s0 = _bilinear(pref, name, vtype, k0, u, v, active)
    s1 = _bilinear(pref, name, vtype, k1, u, v, active)
    s = s0 + (s1 - s0) * blend
    if name == "depth":
        pre, cov = s[0], s[1]
        return dr.select(active & (cov >= SKY_COVERAGE), pre / dr.maximum(cov, SKY_COVERAGE), dr.inf)
    return s
