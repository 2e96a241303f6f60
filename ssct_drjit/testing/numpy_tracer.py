"""A plain numpy reference of the SSCT tracer (tests and bench only; slow, obviously correct).

It re-implements, without Dr.Jit, exactly the algorithm documented in
`ssct_drjit.trace` and `ssct_drjit.prefilter`: the same sanitisation, the same
pre-filters (written differently: separable pair averages for the MIP
pyramid, edge-padded shifted sums for the Gaussian cascade), the same
trilinear lookup and footprint rule, the same march / refinement / hit tests
and edge fade. All rays advance in lock-step (one numpy array lane per
traced pixel; lanes that stopped keep their state), in the precision of
`TraceParams.precision` wherever the Dr.Jit code computes in it: float32 (`F32`,
the default) or float64. Sanitisation is float32 in both, like the Dr.Jit tracer's.
"""
from __future__ import annotations

import math

import numpy as np

F32 = np.float32                 # the default arithmetic dtype (TraceParams.precision 'float32')
SKY_COVERAGE = 0.5
MIN_NORMAL_LENGTH = 1e-6
MISS_UV = -1.0
GGX_ENERGY_SHARE = 0.5
REFINE_MIN_PX = 1.0 / 256.0     # trace.params.REFINE_MIN_PX (a test checks they agree)
REFINE_MIN_DEPTH = 1.0 / 256.0  # trace.params.REFINE_MIN_DEPTH


# --------------------------------------------------------------------------- sanitisation


def np_sanitize(name: str, a) -> np.ndarray:
    """depth: NaN / <= 0 -> +inf; others: non-finite -> 0, colours clamped >= 0."""
    a = np.asarray(a, dtype=F32)
    if name == "depth":
        return np.where(a > 0, a, np.inf).astype(F32)
    a = np.where(np.isfinite(a), a, 0).astype(F32)
    return a if name == "normal" else np.maximum(a, 0).astype(F32)


def np_traced_mask(g) -> np.ndarray:
    depth = np_sanitize("depth", g.depth)
    normal = np_sanitize("normal", g.normal)
    ga = np_sanitize("glossy_albedo", g.glossy_albedo)
    length = np.sqrt((normal.astype(np.float64) ** 2).sum(-1))
    return (np.isfinite(depth) & (ga.max(-1) > 0) & np.isfinite(np.asarray(g.roughness, F32))
            & (length > MIN_NORMAL_LENGTH))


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


GAUSS_TAPS_FIRST, GAUSS_TAPS = 3, 5   # prefilter.GAUSS_TAPS_FIRST / GAUSS_TAPS (tap radii)


def _np_gauss_weights(variance: float, radius: int) -> np.ndarray:
    """Weights exp(-j^2 / 2 s^2), |j| <= radius, normalised, with s chosen (Newton's method on
    the variance, written apart from prefilter's bisection) so that sum j^2 w_j = variance."""
    j2 = np.arange(-radius, radius + 1, dtype=np.float64) ** 2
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


NP_PREFILTERS = {
    "mip": (np_mip, lambda k: 2.0 ** k),
    "gaussian": (np_gaussian, lambda k: 1.0),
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


# --------------------------------------------------------------------------- cone mappings


def np_cone_angle(mapping: str, alpha, max_angle: float, F=F32):
    alpha = np.asarray(alpha, F)
    if mapping == "roughness":
        return np.clip(alpha, 0, max_angle).astype(F)
    if mapping == "ggx-energy":
        p = GGX_ENERGY_SHARE
        return np.clip(F(2.0) * np.arctan(alpha * F(math.sqrt(p / (1 - p)))), 0, max_angle).astype(F)
    raise ValueError(mapping)


# --------------------------------------------------------------------------- tracer


def np_trace(g, params=None):
    """Reference SSCT of GBuffer `g` with `trace.TraceParams` `params`; returns a `trace.TraceResult`.

    The arithmetic runs in `params.precision` (float32 or float64); outputs are float32 like
    `trace`'s, and precision 'float64' also fills `reflection64` (uncast).
    """
    from ..trace import TraceParams, TraceResult
    p = (params or TraceParams()).validate()
    F = np.dtype(p.precision).type
    cam = g.camera
    H, W = g.height, g.width
    tx, ty = float(cam.tan_half_fov_x), float(cam.tan_half_fov_y)
    near, far = float(cam.near_clip), float(cam.far_clip)
    focal = float(W / (2.0 * cam.tan_half_fov_x))
    max_t = float(p.max_distance) if p.max_distance is not None else far

    depth_img = np_sanitize("depth", g.depth)
    normal_img = np_sanitize("normal", g.normal)
    albedo_img = np_sanitize("glossy_albedo", g.glossy_albedo)
    rough = np.asarray(g.roughness, F32)
    rough = np.clip(np.where(np.isfinite(rough), rough, 0), 0, 1).astype(F32)
    mask = np_traced_mask(g)
    if p.min_f0 > 0:                         # skips (trace.skipped_pixels)
        f0 = np.asarray(g.f0, F32)
        mask &= np.where(np.isfinite(f0), f0, 0).max(-1) > p.min_f0
    if p.max_roughness is not None:
        mask &= ~(rough > p.max_roughness)
    idx = np.flatnonzero(mask)

    cone_angle = np_cone_angle(p.cone_mapping, rough.ravel()[idx].astype(F), p.max_cone_angle, F)
    levels = 1 if (cone_angle.size == 0 or cone_angle.max() <= 0) else p.levels
    pref = NpPrefiltered({"depth": g.depth, "normal": g.normal, "direct": g.direct}, p.filter, levels,
                         precision=p.precision)

    refl = np.zeros((H * W, 3), F)
    conf = np.zeros(H * W, F32)
    hu = np.full(H * W, MISS_UV, F32)
    hv = np.full(H * W, MISS_UV, F32)
    steps_out = np.zeros(H * W, np.uint32)
    if idx.size:
        err = np.seterr(all="ignore")
        try:
            res = _np_rays(p, pref, idx, W, H, tx, ty, near, far, focal, max_t,
                           depth_img.ravel()[idx].astype(F), normal_img.reshape(-1, 3)[idx].astype(F),
                           albedo_img.reshape(-1, 3)[idx].astype(F), cone_angle, F)
        finally:
            np.seterr(**err)
        refl[idx], conf[idx], hu[idx], hv[idx], steps_out[idx] = res
    return TraceResult(reflection=refl.reshape(H, W, 3).astype(F32), confidence=conf.reshape(H, W),
                       hit_u=hu.reshape(H, W), hit_v=hv.reshape(H, W),
                       steps=steps_out.reshape(H, W), traced=mask,
                       params={**p.to_dict(), "mode": "numpy", "max_distance_used": max_t},
                       timings={}, levels=pref.levels, levels_full=np_num_levels(H, W),
                       levels_needed=pref.levels,
                       reflection64=refl.reshape(H, W, 3).astype(np.float64) if F is np.float64 else None)


def _np_rays(p, pref, idx, W, H, tx, ty, near, far, focal, max_t, depth, normal, albedo, cone_angle,
             F=F32):
    """The rays of `np_trace`, in dtype F (np.float32, or np.float64 for precision 'float64')."""
    n = idx.size
    px = (idx % W).astype(F) + F(0.5)
    py = (idx // W).astype(F) + F(0.5)
    P = np.stack([(F(1.0) - F(2.0) * px / F(W)) * F(tx) * depth,
                  (F(1.0) - F(2.0) * py / F(H)) * F(ty) * depth,
                  depth], -1).astype(F)

    def normalize(x):
        return (x / np.sqrt((x * x).sum(-1, keepdims=True))).astype(F)

    def dot(a, b):
        return (a * b).sum(-1).astype(F)

    V = normalize(P)
    N = normalize(normal)
    N = np.where((dot(N, -V) < 0)[:, None], -N, N)
    R = (V - F(2.0) * dot(V, N)[:, None] * N).astype(F)
    tan_cone = np.tan(cone_angle).astype(F)

    dxy = np.stack([R[:, 0] * P[:, 2] - P[:, 0] * R[:, 2], R[:, 1] * P[:, 2] - P[:, 1] * R[:, 2]], -1)
    px_per_unit = F(focal) * np.sqrt((dxy * dxy).sum(-1)) / (P[:, 2] * P[:, 2])
    step0 = (F(p.initial_step_px) / np.maximum(px_per_unit, F(1e-8))).astype(F)
    valid = (P[:, 2] < far) & np.isfinite(step0)

    def project(Q):
        u = F(W * 0.5) * (F(1.0) - Q[:, 0] / (Q[:, 2] * F(tx)))
        v = F(H * 0.5) * (F(1.0) - Q[:, 1] / (Q[:, 2] * F(ty)))
        return u.astype(F), v.astype(F)

    def inside(Q, u, v):
        return (Q[:, 2] > near) & (Q[:, 2] <= far) & (u >= 0) & (u < W) & (v >= 0) & (v < H)

    def level_at(t, Q):
        return np_footprint_level(t * tan_cone * F(focal) / Q[:, 2], pref.levels, F)

    def march(t, step, steps, active):
        """Lanes advance in lock-step from t; stopped lanes keep their state."""
        t_prev = t.copy()
        hit = np.zeros(n, bool)
        active = active & (steps < p.max_steps)
        while active.any():
            a = active
            t_prev = np.where(a, t, t_prev)
            t = np.where(a, t + step, t).astype(F)
            step = np.where(a, step * F(p.growth), step).astype(F)
            steps = np.where(a, steps + 1, steps).astype(np.uint32)
            Q = (P + t[:, None] * R).astype(F)
            u, v = project(Q)
            on = inside(Q, u, v) & (t <= max_t)
            z_scene = pref.sample("depth", u, v, level_at(t, Q), on & a)
            z_prev = (P[:, 2] + t_prev * R[:, 2]).astype(F)
            crossing = on & (Q[:, 2] > z_scene) & (np.minimum(z_prev, Q[:, 2]) < z_scene * F(1.0 + p.thickness))
            hit = np.where(a, crossing, hit)
            active = a & on & ~crossing & (steps < p.max_steps)
        return t, t_prev, step, steps, hit

    def refine(t, t_prev, hit):
        """Binary search between Q_{N-1} and Q_N."""
        dt = (F(0.5) * (t - t_prev)).astype(F)
        t_hit = (t_prev + dt).astype(F)
        live = hit.copy()                    # lanes still searching
        for _ in range(p.refine_steps):
            if not live.any():
                break
            Q = (P + t_hit[:, None] * R).astype(F)
            u, v = project(Q)
            z_scene = pref.sample("depth", u, v, level_at(t_hit, Q), live)
            dt = np.where(live, dt * F(0.5), dt).astype(F)
            behind = Q[:, 2] > z_scene
            t_hit = np.where(live, np.where(behind, t_hit - dt, t_hit + dt), t_hit).astype(F)
            # stop once the bracket moves the projection by < REFINE_MIN_PX pixels and the
            # ray's depth by < REFINE_MIN_DEPTH epsilon z
            gx = (R[:, 0] * Q[:, 2] - Q[:, 0] * R[:, 2]).astype(F)
            gy = (R[:, 1] * Q[:, 2] - Q[:, 1] * R[:, 2]).astype(F)
            ppu = (F(focal) * np.sqrt((gx * gx + gy * gy).astype(F)) / (Q[:, 2] * Q[:, 2])).astype(F)
            dz = F(REFINE_MIN_DEPTH * p.epsilon) * Q[:, 2]
            live &= (((dt * ppu).astype(F) >= F(REFINE_MIN_PX))
                     | ((dt * np.abs(R[:, 2])).astype(F) >= dz.astype(F)))
        return t_hit

    def accept(t_hit, hit):
        Q = (P + t_hit[:, None] * R).astype(F)
        u, v = project(Q)
        lvl = level_at(t_hit, Q)
        ok = hit & inside(Q, u, v)
        z_scene = pref.sample("depth", u, v, lvl, ok)
        ok &= np.isfinite(z_scene) & (np.abs(Q[:, 2] - z_scene) < F(p.epsilon) * z_scene)
        n_hit = pref.sample("normal", u, v, lvl, ok)
        return ok & (dot(n_hit, R) <= 0)

    # march -> refine -> validate; a rejected candidate resumes the march (max_rejections times)
    t = np.zeros(n, F)
    step = step0.copy()
    steps = np.zeros(n, np.uint32)
    marching = valid.copy()
    ok = np.zeros(n, bool)
    t_ok = np.zeros(n, F)
    for _ in range(p.max_rejections + 1):
        t, t_prev, step, steps, hit = march(t, step, steps, marching)
        t_hit = refine(t, t_prev, hit)
        accepted = accept(t_hit, hit)
        t_ok = np.where(accepted, t_hit, t_ok).astype(F)
        ok |= accepted
        marching = hit & ~accepted & (steps < p.max_steps)

    Q = (P + t_ok[:, None] * R).astype(F)
    u, v = project(Q)
    lvl = level_at(t_ok, Q)
    direct = pref.sample("direct", u, v, lvl, ok)

    def fade(s):
        if p.edge_fade <= 0:
            return np.ones_like(s)
        x = np.clip(np.minimum(s, F(1.0) - s) / F(p.edge_fade), 0, 1).astype(F)
        return x * x * (F(3.0) - F(2.0) * x)

    confidence = np.where(ok, fade(u / F(W)) * fade(v / F(H)), 0).astype(F)
    reflection = (confidence[:, None] * direct * albedo).astype(F)
    reflection = np.where(np.isfinite(reflection), reflection, 0)
    confidence = np.clip(np.where(np.isfinite(confidence), confidence, 0), 0, 1)
    hu = np.where(ok & np.isfinite(u), u, MISS_UV).astype(F)
    hv = np.where(ok & np.isfinite(v), v, MISS_UV).astype(F)
    return reflection, confidence, hu, hv, steps
