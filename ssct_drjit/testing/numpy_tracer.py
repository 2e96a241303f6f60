"""A plain numpy reference of the SSCT tracer (tests and bench only; slow, obviously correct).

It re-implements, without Dr.Jit, the algorithm of `ssct_drjit.trace` (method 'ssct', one
depth layer, no fallback) and `ssct_drjit.prefilter` (depth_filter 'plain'): the same
sanitisation, pre-filters, trilinear lookup and footprint rule (`numpy_twin_prefilter`,
written apart from the package's), the same march / min-depth pyramid walk / refinement /
hit tests and edge fade. All rays advance in lock-step (one numpy array lane per traced pixel; lanes that
stopped keep their state), in the precision of `TraceParams.precision` wherever the Dr.Jit
code computes in it: float32 (`F32`, the default) or float64. Sanitisation is float32 in
both, like the Dr.Jit tracer's. Units: view units for distances and the ray parameter t,
level-0 pixels for screen positions, radians for angles.

Which TraceParams fields it follows: `FOLLOWED`, `ONLY` and `UNUSED` (every field is in one);
`np_trace` raises SSCTError for a setting it does not follow. Its constants are the tracer's
and the pre-filter's (`trace.params`, `trace.hiz`, `prefilter`), not declared again.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..base.errors import SSCTError
from ..trace.hiz import BASE_OFFSET, PROBE_PX
from ..trace import methods as _methods
from ..trace.params import (GGX_ENERGY_SHARE, MAX_SUB_STEPS, MIN_NORMAL_LENGTH, MISS_UV, REFINE_MIN_DEPTH,
                            REFINE_MIN_PX, TraceParams, TraceResult)
from .numpy_twin_prefilter import F32, NpPrefiltered, np_footprint_level, np_num_levels, np_sanitize

# What the twin does with each TraceParams field:
FOLLOWED = ("max_steps", "growth", "refine_steps", "thickness", "epsilon", "edge_fade", "cone_mapping",
            "max_distance", "initial_step_px", "filter", "max_cone_angle", "levels", "max_rejections",
            "min_f0", "max_roughness", "precision", "first_hit", "march")   # any valid value, as `trace` does
ONLY = {"method": "ssct", "rays": 1, "resolve": "none", "fallback": "none",   # this value only; any
        "depth_filter": "plain", "layers": 1}                                 # other raises SSCTError
# not read: `trace` reads it only with this setting, which the twin refuses: the fallback's
# parallax, and every other method's own settings (read from the method records)
UNUSED = {"probe_parallax": "fallback 'probe'",
          **{k: f"method '{m.name}'" for m in _methods.registry().values() if m.name != _methods.DEFAULT
             for k in m.settings if k not in ONLY}}


def check_followed(p: TraceParams) -> TraceParams:
    """Return `p` if the twin follows every setting of it (`ONLY`), else raise SSCTError naming
    the first field it does not follow."""
    for name, value in ONLY.items():
        if getattr(p, name) != value:
            raise SSCTError(f"{name}: the numpy twin traces {name}={value!r} only, got {getattr(p, name)!r}")
    return p


# --------------------------------------------------------------------------- traced mask


def np_traced_mask(g) -> np.ndarray:
    depth = np_sanitize("depth", g.depth)
    normal = np_sanitize("normal", g.normal)
    ga = np_sanitize("glossy_albedo", g.glossy_albedo)
    length = np.sqrt((normal.astype(np.float64) ** 2).sum(-1))
    return (np.isfinite(depth) & (ga.max(-1) > 0) & np.isfinite(np.asarray(g.roughness, F32))
            & (length > MIN_NORMAL_LENGTH))


# --------------------------------------------------------------------------- min-depth pyramid (trace.hiz)


def np_min_pyramid(depth: np.ndarray, F=F32) -> list[np.ndarray]:
    """Level 0 = the sanitised depth (+inf sky); level k+1 = min of the in-bounds 2x2 block."""
    out = [np.asarray(depth, F)]
    while max(out[-1].shape) > 1:
        a = out[-1]
        h, w = a.shape
        b = np.full((2 * ((h + 1) // 2), 2 * ((w + 1) // 2)), np.inf, F)
        b[:h, :w] = a
        out.append(np.minimum(np.minimum(b[0::2, 0::2], b[1::2, 0::2]), np.minimum(b[0::2, 1::2], b[1::2, 1::2])))
    return out


def _pyr_fetch(pyr, level, cy, cx):
    """pyr[level][cy, cx] per lane (levels differ between lanes)."""
    out = np.empty(level.shape, pyr[0].dtype)
    for lv in np.unique(level):
        m = level == lv
        out[m] = pyr[lv][cy[m], cx[m]]
    return out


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
    `trace`'s, and precision 'float64' also fills `reflection64` (uncast). A setting the twin
    does not follow (`ONLY`) raises SSCTError.
    """
    p = check_followed((params or TraceParams()).validate())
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
            pyr = np_min_pyramid(depth_img, F) if (p.first_hit or p.march == "hiz") else None
            frame = NpFrame(W, H, tx, ty, near, far, focal, max_t, pref, pyr, F)
            res = _np_rays(p, frame, idx, depth_img.ravel()[idx].astype(F),
                           normal_img.reshape(-1, 3)[idx].astype(F),
                           albedo_img.reshape(-1, 3)[idx].astype(F), cone_angle)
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


@dataclass(frozen=True)
class NpFrame:
    """What every ray of one `np_trace` call shares."""
    width: int                  # W, pixels
    height: int                 # H, pixels
    tan_x: float                # tan of the horizontal half field of view
    tan_y: float                # tan of the vertical half field of view
    near: float                 # near clip distance (view units)
    far: float                  # far clip distance (view units)
    focal_px: float             # W / (2 tan_x): pixels per view unit at z = 1
    max_t: float                # bound on the ray parameter t (view units)
    pref: NpPrefiltered         # depth, normal and direct, pre-filtered
    pyramid: list | None        # `np_min_pyramid` levels, where the march walks them
    F: type = F32               # arithmetic dtype (np.float32, or np.float64 for precision 'float64')


def _np_rays(p, frame: NpFrame, idx, depth, normal, albedo, cone_angle):
    """The rays of `np_trace` from the traced pixels `idx` (flat indices) with their sanitised
    depth, normal, glossy albedo and cone half-angle, in dtype `frame.F`."""
    W, H, tx, ty = frame.width, frame.height, frame.tan_x, frame.tan_y
    near, far, focal, max_t = frame.near, frame.far, frame.focal_px, frame.max_t
    pref, pyr, F = frame.pref, frame.pyramid, frame.F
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

    top = 0 if pyr is None else len(pyr) - 1
    dims = None if pyr is None else np.array([lv.shape for lv in pyr])      # (h_k, w_k)

    def boundary_t(axis, pos, tan_half, size):
        c = ((F(1.0) - F(2.0) * pos / F(size)) * F(tan_half)).astype(F)
        num = (c * P[:, 2] - P[:, axis]).astype(F)
        den = (R[:, axis] - c * R[:, 2]).astype(F)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(np.abs(den) > 0, num / den, np.inf).astype(F)

    def first_texel(t_a, t_b, active, start_level, max_iter, cone_levels=False):
        """trace.hiz.first_texel: the first level-0 texel the segment [t_a, t_b] crosses."""
        gx = (R[:, 0] * P[:, 2] - P[:, 0] * R[:, 2]).astype(F)
        gy = (R[:, 1] * P[:, 2] - P[:, 1] * R[:, 2]).astype(F)
        su = np.where(gx < 0, 1, np.where(gx > 0, -1, 0))
        sv = np.where(gy < 0, 1, np.where(gy > 0, -1, 0))
        nudge = ((t_b - t_a) * F(1e-5) + F(1e-7) * np.abs(t_b)).astype(F)
        t = t_a.astype(F).copy()
        level = np.asarray(start_level, np.int64).copy()
        it = np.zeros(n, np.int64)
        found = np.zeros(n, bool)
        t_lo, t_hi = t_a.astype(F).copy(), t_b.astype(F).copy()
        walking = active & (t_a < t_b)
        while walking.any():
            a = walking
            Q = (P + t[:, None] * R).astype(F)
            u, v = project(Q)
            size = np.exp2(level.astype(F)).astype(F)
            h_l, w_l = dims[level, 0], dims[level, 1]
            cx = np.clip(np.floor(((u + su.astype(F) * F(PROBE_PX)) / size).astype(F)), -1, None).astype(np.int64)
            cy = np.clip(np.floor(((v + sv.astype(F) * F(PROBE_PX)) / size).astype(F)), -1, None).astype(np.int64)
            cx = np.clip(cx, 0, w_l - 1)
            cy = np.clip(cy, 0, h_l - 1)
            bx = (np.where(su > 0, cx + 1, cx).astype(F) * size).astype(F)
            by = (np.where(sv > 0, cy + 1, cy).astype(F) * size).astype(F)
            t_x = np.where(su != 0, boundary_t(0, bx, tx, W), np.inf).astype(F)
            t_y = np.where(sv != 0, boundary_t(1, by, ty, H), np.inf).astype(F)
            t_x = np.where(t_x > t, t_x, np.inf)
            t_y = np.where(t_y > t, t_y, np.inf)
            t_exit = np.minimum(np.minimum(t_x, t_y), t_b).astype(F)
            t_exit = np.where(t_exit > t, t_exit, t + nudge).astype(F)
            z0 = (P[:, 2] + t * R[:, 2]).astype(F)
            z1 = (P[:, 2] + t_exit * R[:, 2]).astype(F)
            d = _pyr_fetch(pyr, level, cy, cx)
            in_front = np.maximum(z0, z1) < d
            if cone_levels:                  # BASE_OFFSET levels finer than the cone's
                base = np.minimum(np.maximum(np.floor(level_at(t, Q)) - F(BASE_OFFSET), 0).astype(np.int64), top)
            else:
                base = np.zeros(n, np.int64)
            at_texel = level <= base
            check = a & ~in_front & at_texel          # confirmed by the march's test at the exit
            Q1 = (P + t_exit[:, None] * R).astype(F)
            u1, v1 = project(Q1)
            z_f = pref.sample("depth", u1, v1, level_at(t_exit, Q1), check)
            crossing = check & (Q1[:, 2] > z_f) & (np.minimum(z0, Q1[:, 2]) < z_f * F(1.0 + p.thickness))
            z_e = pref.sample("depth", u, v, level_at(t, Q), crossing)   # behind already at entry?
            behind_at_entry = Q[:, 2] > z_e
            advance = a & (in_front | (at_texel & ~crossing))
            found |= crossing
            t_lo = np.where(crossing, np.where(behind_at_entry, t_a, t), t_lo)
            t_hi = np.where(crossing, t_exit, t_hi)
            t = np.where(advance, t_exit, t).astype(F)
            level = np.where(a, np.where(in_front, np.minimum(level + 1, top),
                                         np.where(~at_texel, level - 1, level)), level)
            it = np.where(a, it + 1, it)
            walking = a & ~crossing & (t < t_b) & (it < max_iter)
        return found, t_lo, t_hi, it

    def maybe_occluded(t_a, t_b):
        """trace.march.maybe_occluded without its per-cell test: the 4 cells of the level as
        long as the segment against the ray's deepest point. It flags more steps, whose walks
        find nothing: the same hits, so the twin checks that the tighter test skips no crossing."""
        Qa = (P + t_a[:, None] * R).astype(F)
        Qb = (P + t_b[:, None] * R).astype(F)
        ua, va = project(Qa)
        ub, vb = project(Qb)
        span = np.maximum(np.maximum(np.abs(ub - ua), np.abs(vb - va)), F(1.0))
        level = np.minimum(np.ceil(np.log2(span)).astype(np.int64), top)
        size = np.exp2(level.astype(F)).astype(F)
        h_l, w_l = dims[level, 0], dims[level, 1]
        with np.errstate(invalid="ignore"):
            x0 = np.clip(np.nan_to_num(np.floor(np.minimum(ua, ub) / size), nan=0), 0, w_l - 1).astype(np.int64)
            x1 = np.clip(np.nan_to_num(np.floor(np.maximum(ua, ub) / size), nan=0), 0, w_l - 1).astype(np.int64)
            y0 = np.clip(np.nan_to_num(np.floor(np.minimum(va, vb) / size), nan=0), 0, h_l - 1).astype(np.int64)
            y1 = np.clip(np.nan_to_num(np.floor(np.maximum(va, vb) / size), nan=0), 0, h_l - 1).astype(np.int64)
        d = np.minimum(np.minimum(_pyr_fetch(pyr, level, y0, x0), _pyr_fetch(pyr, level, y0, x1)),
                       np.minimum(_pyr_fetch(pyr, level, y1, x0), _pyr_fetch(pyr, level, y1, x1)))
        return np.maximum(Qa[:, 2], Qb[:, 2]) >= d, level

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
            if p.first_hit:                  # an occluder inside the step: its first texel
                maybe, lvl = maybe_occluded(t_prev, t)
                flagged = a & on & (steps > 1) & maybe
                found, s_lo, s_hi, _ = first_texel(t_prev, t, flagged, np.maximum(lvl, 1) - 1, MAX_SUB_STEPS,
                                                   cone_levels=True)
                crossing = crossing | found
                t_prev = np.where(found, s_lo, t_prev).astype(F)
                t = np.where(found, s_hi, t).astype(F)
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
    if p.march == "hiz":                     # trace.march.find_hit: the walk starts one step away
        t = step0.copy()
        t_end = np.full(n, max_t, F)
        for c, tan_half in ((0, tx), (1, ty)):
            for sign in (1.0, -1.0):
                g0 = (F(sign) * P[:, c] - F(tan_half) * P[:, 2]).astype(F)
                g1 = (F(sign) * R[:, c] - F(tan_half) * R[:, 2]).astype(F)
                with np.errstate(divide="ignore", invalid="ignore"):
                    t_end = np.minimum(t_end, np.where(g1 > 0, np.maximum(-g0 / g1, 0), np.inf)).astype(F)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_near = np.where(R[:, 2] < 0, (F(near) - P[:, 2]) / R[:, 2], np.inf)
            t_far = np.where(R[:, 2] > 0, (F(far) - P[:, 2]) / R[:, 2], np.inf)
        t_end = np.maximum(np.minimum(t_end, np.minimum(t_near, t_far)), 0).astype(F)
        t_end = np.minimum(t_end * F(1.0 - 1e-6), F(max_t)).astype(F)
    for _ in range(p.max_rejections + 1):
        if p.march == "hiz":
            go = marching & (steps < p.max_steps)
            hit, t_prev, t_c, it = first_texel(t, t_end, go, np.zeros(n, np.int64),
                                               p.max_steps - steps.astype(np.int64), cone_levels=True)
            steps = (steps + it).astype(np.uint32)
            t = np.where(hit, t_c, t).astype(F)
        else:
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
