"""Host builds of the pre-filters (numpy, float64): the oracles of the device builds in
`ssct_drjit.prefilter` (tests and bench/ only).

Each build takes HxWxC float64 planes (`planes`: a channel sanitised, depth as (depth *
coverage, coverage)) and a level count, and returns the levels as arrays, level 0 = the
input. Per method (`HOST_BUILDS`): `build`, the reference construction (the MIP; the
Gaussian truncated at ceil(3 sigma) with one clamp to the edge, through dense blur matrices
or direct convolution); `twin`, what the device build computes, in float64 (the MIP; the
Gaussian cascade of `prefilter.cascade_step`; for the Gaussian pyramid, whose slices above
2 sit between the full-size grid's pixels, `build` is the twin too); `edge_twin`, the same for a depth channel with
depth_filter 'edge' (`prefilter.cluster.nearest_cluster` on numpy). `build_prefilter_host`
makes a `prefilter.Prefiltered` from them.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..prefilter import (DEFAULT_CHANNELS, Prefiltered, cascade_step, gaussian_sigma, host_inputs,
                         is_depth, pyramid_step, sanitize_channel)
from ..prefilter.cluster import NpOps, nearest_cluster, tap_depth
from ..prefilter.gaussian import centre_taps


def planes(name: str, a: np.ndarray) -> np.ndarray:
    """HxWxC float64 planes that are filtered linearly (depth -> premultiplied + coverage)."""
    a = sanitize_channel(name, a)
    if is_depth(name):
        cov = np.isfinite(a).astype(np.float64)
        return np.stack([np.where(cov > 0, a, 0.0).astype(np.float64), cov], axis=-1)
    return (a[..., None] if a.ndim == 2 else a).astype(np.float64)


# --------------------------------------------------------------------------- MIP


def _blocks_2x2(a: np.ndarray):
    """The 2x2 blocks of an HxWxC array: its four children [(2i, 2j), (2i + 1, 2j), (2i, 2j + 1),
    (2i + 1, 2j + 1)], each ceil(h/2) x ceil(w/2) x C and 0 past an odd edge, and how many of
    them are in bounds (ceil(h/2) x ceil(w/2) x 1)."""
    h, w = a.shape[:2]
    h2, w2 = (h + 1) // 2, (w + 1) // 2
    pad = ((0, 2 * h2 - h), (0, 2 * w2 - w), (0, 0))
    s = np.pad(a, pad)
    c = np.pad(np.ones((h, w, 1)), pad)
    return ([s[0::2, 0::2], s[1::2, 0::2], s[0::2, 1::2], s[1::2, 1::2]],
            c[0::2, 0::2] + c[1::2, 0::2] + c[0::2, 1::2] + c[1::2, 1::2])


def mip_downsample(a: np.ndarray) -> np.ndarray:
    """One MIP step of an HxWxC array: ceil(h/2) x ceil(w/2), mean of the valid texels per 2x2 block."""
    t, n = _blocks_2x2(a)
    return (t[0] + t[1] + t[2] + t[3]) / n


def build_mip(planes: np.ndarray, levels: int) -> list[np.ndarray]:
    """MIP pyramid of HxWxC planes: `levels` arrays, level 0 = the input."""
    out = [planes]
    for _ in range(levels - 1):
        out.append(mip_downsample(out[-1]))
    return out


def mip_downsample_edge(a: np.ndarray) -> np.ndarray:
    """`mip_downsample` of a depth channel's HxWx2 (pre, cov) planes with the edge filter:
    coverage = the plain mean of the in-bounds children's, depth = the mean of the children
    within EDGE_TOLERANCE of the nearest covered child (`nearest_cluster`, equal weights),
    stored as (depth * coverage, coverage). Float64; the device's `mip_edge_device` bitwise."""
    taps, n = _blocks_2x2(np.asarray(a, dtype=np.float64))
    n = n[..., 0]
    pres, covs = [t[..., 0] for t in taps], [t[..., 1] for t in taps]
    cov = (covs[0] + covs[1] + covs[2] + covs[3]) / n
    zs = [tap_depth(p, q, NpOps) for p, q in zip(pres, covs)]
    num, den, full = nearest_cluster([z for z, _ in zs], [m for _, m in zs], pres, covs,
                                     [0, 1, 2, 3], NpOps)
    pre = np.where(full, num / n, (num / np.where(den > 0, den, 1.0)) * cov)
    return np.stack([pre, cov], axis=-1)


def build_mip_edge(planes: np.ndarray, levels: int) -> list[np.ndarray]:
    """Edge-aware MIP pyramid of a depth channel's HxWx2 (pre, cov) planes (float64, the host
    twin of `mip_edge_device`): `levels` arrays, level 0 = the input."""
    out = [np.asarray(planes, dtype=np.float64)]
    for _ in range(levels - 1):
        out.append(mip_downsample_edge(out[-1]))
    return out


# --------------------------------------------------------------------------- truncated Gaussian


def gaussian_weights(sigma: float) -> np.ndarray:
    """Normalised 1-D Gaussian weights truncated at ceil(3 sigma) (length 2 ceil(3 sigma) + 1)."""
    r = int(math.ceil(3 * sigma))
    d = np.arange(-r, r + 1)
    w = np.exp(-0.5 * (d / sigma) ** 2)
    return w / w.sum()


def gaussian_matrix(n: int, sigma: float) -> np.ndarray:
    """n x n matrix of a 1-D Gaussian blur, truncated at ceil(3 sigma), clamp-to-edge."""
    m = np.zeros((n, n))
    if sigma <= 0:
        np.fill_diagonal(m, 1.0)
        return m
    w = gaussian_weights(sigma)
    r = (w.size - 1) // 2
    rows = np.repeat(np.arange(n), w.size)
    cols = np.clip(np.arange(n)[:, None] + np.arange(-r, r + 1)[None, :], 0, n - 1).ravel()
    np.add.at(m, (rows, cols), np.tile(w, n))
    return m


def _blur_axis(a: np.ndarray, sigma: float, axis: int) -> np.ndarray:
    """Clamp-to-edge Gaussian blur along one axis, with gaussian_matrix's weights: a direct
    convolution (scipy, 'nearest' repeats the edge texel) for short kernels, the dense matrix
    (BLAS) for long ones, where it is faster."""
    wts = gaussian_weights(sigma)
    if wts.size <= 65:
        from scipy.ndimage import correlate1d
        return correlate1d(a, wts, axis=axis, mode="nearest")
    m = gaussian_matrix(a.shape[axis], sigma)
    if axis == 0:
        return (m @ a.reshape(a.shape[0], -1)).reshape(a.shape)
    return np.moveaxis(np.tensordot(m, a, axes=([1], [1])), 0, 1)


def build_gaussian(planes: np.ndarray, levels: int) -> list[np.ndarray]:
    """Gaussian stack of HxWxC planes: slice k blurred with `gaussian_sigma(k)`, the kernel
    truncated at ceil(3 sigma) (the reference the device cascade is measured against)."""
    out = []
    for k in range(levels):
        s = gaussian_sigma(k)
        if s == 0:
            out.append(planes)
            continue
        out.append(_blur_axis(_blur_axis(np.asarray(planes, dtype=np.float64), s, 0), s, 1))
    return out


# --------------------------------------------------------------------------- Gaussian cascade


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


def _edge_taps(taps: list, w: np.ndarray, centre: list[int]) -> np.ndarray:
    """The edge filter's reduction of one pass's (pre, cov) taps: coverage plain, depth the
    cluster of the taps around the `centre` taps' depth (around the nearest covered tap where
    none of them is covered). Float64, the twin of `prefilter.gaussian._edge_blurs`."""
    cov = np.zeros(taps[0].shape[:-1], dtype=np.float64)
    for wj, t in zip(w, taps):
        cov += wj * t[..., 1]
    zs = [tap_depth(t[..., 0], t[..., 1], NpOps) for t in taps]
    num, den, full = nearest_cluster([z for z, _ in zs], [m for _, m in zs],
                                     [wj * t[..., 0] for wj, t in zip(w, taps)],
                                     [wj * t[..., 1] for wj, t in zip(w, taps)],
                                     centre, NpOps, fallback=list(range(len(w))))
    pre = np.where(full, num, (num / np.where(den > 0, den, 1.0)) * cov)
    return np.stack([pre, cov], axis=-1)


def _cascade_axis_edge(x: np.ndarray, w: np.ndarray, spacing: int, axis: int) -> np.ndarray:
    """One pass of `_cascade_axis` on HxWx2 (pre, cov) planes with the edge filter
    (`_edge_taps` around the centre tap): the twin of `gaussian_edge_device`'s passes."""
    n = x.shape[axis]
    i = np.arange(n)
    r = (w.size - 1) // 2
    taps = [np.take(x, np.clip(i + j * spacing, 0, n - 1), axis) for j in range(-r, r + 1)]
    return _edge_taps(taps, w, [r])


def build_gaussian_cascade_edge(planes: np.ndarray, levels: int) -> list[np.ndarray]:
    """`build_gaussian_cascade` of a depth channel's HxWx2 (pre, cov) planes with the edge
    filter in each pass (`_cascade_axis_edge`): the host float64 twin of `gaussian_edge_device`."""
    out = [np.asarray(planes, dtype=np.float64)]
    for k in range(1, levels):
        w, spacing = cascade_step(k)
        out.append(_cascade_axis_edge(_cascade_axis_edge(out[-1], w, spacing, 1), w, spacing, 0))
    return out


# --------------------------------------------------------------------------- Gaussian pyramid


def _pyramid_axis(x: np.ndarray, k: int, axis: int, edge: bool = False) -> np.ndarray:
    """One pass of `pyramid_step(k)` along `axis`: output texel i reads source texels
    dec * i + offset (clamped to the edge), float64; `edge`: the edge filter's reduction."""
    w, offs, dec = pyramid_step(k)
    n = x.shape[axis]
    i = np.arange(-(-n // dec))
    taps = [np.take(x, np.clip(dec * i + o, 0, n - 1), axis) for o in offs]
    if not edge:
        out = np.zeros_like(taps[0], dtype=np.float64)
        for wj, t in zip(w, taps):
            out += wj * t
        return out
    return _edge_taps(taps, w, centre_taps(offs, dec))


def build_gaussian_pyramid(planes: np.ndarray, levels: int, edge: bool = False) -> list[np.ndarray]:
    """The device's Gaussian pyramid on the host (float64): slice k >= 1 = slice k - 1 passed
    along x, then y, with `pyramid_step(k)` (`edge`: a depth channel's (pre, cov) planes with
    the edge filter). The test oracle of the 'gaussian-pyramid' device builds."""
    out = [np.asarray(planes, dtype=np.float64)]
    for k in range(1, levels):
        out.append(_pyramid_axis(_pyramid_axis(out[-1], k, 1, edge), k, 0, edge))
    return out


def build_gaussian_pyramid_edge(planes: np.ndarray, levels: int) -> list[np.ndarray]:
    """`build_gaussian_pyramid` with the edge filter: the twin of `pyramid_edge_device`."""
    return build_gaussian_pyramid(planes, levels, edge=True)


# --------------------------------------------------------------------------- registry


Build = Callable[[np.ndarray, int], list]     # (HxWxC planes, levels) -> levels


@dataclass(frozen=True)
class HostMethod:
    """The host builds of one pre-filter method (see module doc)."""
    build: Build
    twin: Build
    edge_twin: Build


HOST_BUILDS: dict[str, HostMethod] = {
    "mip": HostMethod(build=build_mip, twin=build_mip, edge_twin=build_mip_edge),
    "gaussian": HostMethod(build=build_gaussian, twin=build_gaussian_cascade,
                           edge_twin=build_gaussian_cascade_edge),
    "gaussian-pyramid": HostMethod(build=build_gaussian_pyramid, twin=build_gaussian_pyramid,
                                   edge_twin=build_gaussian_pyramid_edge),
}


def build_prefilter_host(gbuffer_or_arrays, method: str = "mip", levels: int | None = None,
                         channels: tuple[str, ...] = DEFAULT_CHANNELS,
                         precision: str = "float32", depth_filter: str = "plain") -> Prefiltered:
    """`prefilter.build_prefilter` on the host: each channel's levels built in float64 by the
    method's `build` (depth-like channels with depth_filter 'edge': its `edge_twin`), rounded
    to `precision` and uploaded. Same arguments and result type; `host` holds the numpy
    levels."""
    t0 = time.perf_counter()
    T, _, arrays, h, w, levels = host_inputs(gbuffer_or_arrays, method, levels, channels, precision,
                                             depth_filter)
    hm = HOST_BUILDS[method]
    host, atlas, comps = {}, {}, {}
    sizes = None
    for name, a in arrays.items():
        build = hm.edge_twin if (depth_filter == "edge" and is_depth(name)) else hm.build
        lv = [x.astype(T.numpy) for x in build(planes(name, a), levels)]
        host[name] = lv
        comps[name] = lv[0].shape[2]
        atlas[name] = T.Float(np.concatenate([x.ravel() for x in lv]))
        sizes = tuple((x.shape[0], x.shape[1]) for x in lv)
    pref = Prefiltered.from_atlas(method, sizes, atlas, comps, precision, depth_filter,
                                  build_s=time.perf_counter() - t0)
    pref._host_cache.update(host)
    return pref
