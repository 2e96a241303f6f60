"""Pre-filtering (`prefilter_probe`, Dr.Jit, on the device) is the split-sum approximation as
engines ship it (Karis 2013): level k holds the radiance convolved with the GGX lobe of
alpha_k = (k / (PROBE_LEVELS - 1))^2 under n = v = r, weighted by n.l, by GGX importance
sampling with a fixed Hammersley set per texel (PREFILTER_SAMPLES), read bilinearly from the
image itself. (Filtered importance sampling from box mips, Krivanek & Colbert 2008, was
tried: on the `dome` probe it biased the alpha >= 0.25 levels 3-8% dark against the brute-force
convolution, where plain sampling stays within 2-4%.) The trace multiplies the looked-up radiance by
the pixel's glossy albedo (the split sum's second factor) and blends it by (1 - confidence).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .bake import PREFILTER_SAMPLES, PROBE_LEVELS, Probe
from .equirect import _bilinear, _dir, _to_uv, texel_directions
from ..base import exact


@dataclass
class PrefilteredProbe:
    """GGX-convolved probe levels on the device (flat, level-major, row-major RGB), with the
    level-0 distance; host copies of the levels in `levels_np` (K x H x W x 3) for tests."""
    radiance: object            # Float, K * H * W * 3
    distance: object            # Float, H * W (inf = sky)
    height: int
    width: int
    levels: int
    position: np.ndarray        # (3,) world
    alphas: tuple
    levels_np: np.ndarray
    prefilter_s: float = 0.0
    precision: str = "float32"


def level_alphas(levels: int = PROBE_LEVELS) -> tuple[float, ...]:
    return tuple((k / (levels - 1)) ** 2 for k in range(levels))


def prefilter_probe(probe: Probe, samples: int = PREFILTER_SAMPLES, levels: int = PROBE_LEVELS,
                    precision: str = "float32") -> PrefilteredProbe:
    """GGX-convolve the probe into `levels` levels on the device (see the module doc)."""
    import drjit as dr
    from ..base.jit_types import jit_types
    T = jit_types(precision)
    t0 = time.perf_counter()
    H, W = probe.height, probe.width
    atlas = T.Float(probe.radiance.reshape(-1).astype(T.numpy))
    alphas = level_alphas(levels)
    out = [probe.radiance.astype(np.float64)]
    if levels > 1:
        n_tex = H * W
        k_lane = dr.arange(T.UInt32, (levels - 1) * n_tex)
        level = k_lane // n_tex + 1
        tex = k_lane % n_tex
        alpha = dr.square(T.Float(level) / (levels - 1))
        u = (T.Float(tex % W) + 0.5) / W
        v = (T.Float(tex // W) + 0.5) / H
        n = _dir(T, u, v)
        i = np.arange(int(samples), dtype=np.uint64)
        rev = np.zeros_like(i)                 # Hammersley: (i + 0.5) / M, radical inverse of i
        for b in range(32):
            rev |= ((i >> np.uint64(b)) & np.uint64(1)) << np.uint64(31 - b)
        xi1 = T.Float(((np.arange(int(samples)) + 0.5) / int(samples)).astype(T.numpy))
        xi2 = T.Float((rev / 2.0 ** 32).astype(T.numpy))
        out_rgb = _convolve(T, n, alpha, atlas, H, W, int(samples), xi1, xi2)
        dr.eval(out_rgb)
        arr = np.stack([np.asarray(out_rgb[c], np.float64) for c in range(3)], -1)
        out += list(arr.reshape(levels - 1, H, W, 3))
    levels_np = np.stack(out).astype(np.float32)
    radiance = T.Float(levels_np.ravel().astype(T.numpy))
    dist = T.Float(np.where(np.isfinite(probe.distance), probe.distance, np.inf).ravel().astype(T.numpy))
    dr.eval(radiance, dist)
    return PrefilteredProbe(radiance=radiance, distance=dist, height=H, width=W, levels=levels,
                            position=np.asarray(probe.position, np.float64), alphas=alphas,
                            levels_np=levels_np, prefilter_s=time.perf_counter() - t0, precision=precision)


@__import__("drjit").syntax
def _convolve(T, n, alpha, atlas, H, W, samples, xi1_set, xi2_set):
    """sum L(l) n.l / sum n.l over `samples` GGX half-vectors (Hammersley) about n = v."""
    import drjit as dr
    a2 = dr.square(alpha)
    up = dr.select(dr.abs(n.y) < 0.999, T.Vector3f(0, 1, 0), T.Vector3f(1, 0, 0))
    t_axis = exact.normalize(dr.cross(up, n))
    b_axis = dr.cross(n, t_axis)
    # --- loop state ----------------------------------------------------------
    total = T.Vector3f(0.0)                   # sum of L(l) n.l
    weight = T.Float(0.0)                     # sum of n.l
    i = T.UInt32(0)                           # sample index
    # -------------------------------------------------------------------------
    while i < samples:
        xi1 = dr.gather(T.Float, xi1_set, i)
        xi2 = dr.gather(T.Float, xi2_set, i)
        cos_h = dr.sqrt((1.0 - xi1) / (1.0 + (a2 - 1.0) * xi1))
        sin_h = dr.sqrt(dr.maximum(1.0 - cos_h * cos_h, 0.0))
        phi = 2.0 * dr.pi * xi2
        h = t_axis * (sin_h * dr.cos(phi)) + b_axis * (sin_h * dr.sin(phi)) + n * cos_h
        l = 2.0 * dr.dot(n, h) * h - n
        nl = dr.dot(n, l)
        u, v = _to_uv(l)
        L = _bilinear(T, atlas, 0, W, H, u, v, nl > 0)
        ok = nl > 0
        total += dr.select(ok, L * nl, 0.0)
        weight += dr.select(ok, nl, 0.0)
        i += 1
    return total / dr.maximum(weight, 1e-12)



def ggx_convolve_numpy(radiance: np.ndarray, dirs: np.ndarray, alpha: float) -> np.ndarray:
    """Brute-force split-sum GGX convolution of an equirect image (H x W x 3) at world
    directions `dirs` (N x 3): sum over every texel l of L(l) D(h) n.l dOmega / sum D n.l dOmega,
    h = normalize(n + l), n = v = dir (the definition `prefilter_probe` estimates). float64."""
    H, W = radiance.shape[:2]
    L = texel_directions(H, W).reshape(-1, 3)
    theta = (np.arange(H) + 0.5) / H * np.pi
    omega = np.repeat((2 * np.pi / W) * (np.pi / H) * np.sin(theta), W)
    rad = radiance.reshape(-1, 3).astype(np.float64)
    out = np.zeros((len(dirs), 3))
    a2 = alpha * alpha
    for i, n in enumerate(np.asarray(dirs, np.float64)):
        nl = L @ n
        h = L + n
        h /= np.maximum(np.linalg.norm(h, axis=-1, keepdims=True), 1e-300)
        nh = h @ n
        D = a2 / (np.pi * (nh * nh * (a2 - 1) + 1) ** 2)
        # density of l: D(h) n.h / (4 v.h) = D(h) / 4 with n = v; weighted by n.l
        w = np.where(nl > 0, D * nl, 0.0) * omega
        out[i] = (w[:, None] * rad).sum(0) / max(w.sum(), 1e-300)
    return out
