"""Lookups in a pre-filter's atlas (Dr.Jit): the footprint rule and the trilinear sample.

Coordinates are level-0 pixels (u right, v down, (0, 0) = the top-left corner). A lookup is
bilinear inside a level or slice (texel centres at i + 0.5, clamp to the edge) and linear
between the two levels around a continuous `mip_level`; the footprint rule of both methods
(`footprint_level`) picks the level whose texels are as wide as the cone footprint's
diameter. Each tap is a manual `dr.gather` from the flat atlas, in the pre-filter's precision.
Depth-like channels return view z (+inf = sky, `channels`); with depth_filter 'edge' a depth
lookup returns one cluster of its 8 taps (`cluster`).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from .channels import SKY_COVERAGE, check_depth_filter, is_depth
from .cluster import DrOps, nearest_cluster, tap_depth

if TYPE_CHECKING:
    from .registry import Prefiltered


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

    Returns a Dr.Jit Float for depth (view-space z, +inf = sky) and a Vector3f for
    3-component channels, of the pre-filter's precision (`pref.types`; u, v and mip_level are
    converted to it). Lanes with `active` False
    read nothing and return 0 (depth: +inf). A depth-like channel of a pre-filter built with
    depth_filter 'edge' (`getattr(pref, "depth_filter", "plain")`: a `Prefiltered` or a view)
    returns one cluster of the 8 taps (`cluster`), the sky rule unchanged: the nearest, or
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


def _trilinear_taps(t0, t1, blend):
    """The 8 taps of a trilinear lookup (`_bilinear_taps` of the two levels) with their weights,
    bilinear x level weight, in tap order: [(value, weight), ...]."""
    out = []
    for (c00, c10, c01, c11, fx, fy), lw in ((t0, 1.0 - blend), (t1, blend)):
        gx, gy = 1.0 - fx, 1.0 - fy
        out += [(c, bw * lw) for c, bw in ((c00, gx * gy), (c10, fx * gy), (c01, gx * fy), (c11, fx * fy))]
    return out


def _sample_depth_edge(pref, name: str, u, v, mip_level, active=True, guide=None):
    """`sample` of a depth-like channel with depth_filter 'edge': the same 8 taps (4 per level;
    the upper level's masked where it is not blended in: weight 0) with weights W_i = bilinear
    x level weight; coverage = the plain trilinear one (bitwise `sample`'s: the sky rule is
    unchanged), depth = one cluster of the taps (`nearest_cluster`, weights W_i cov_i: z_ref the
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
    ops = DrOps()
    z, covered, wpre, wcov = [], [], [], []
    for c, wt in _trilinear_taps(t0, t1, blend):
        zi, _ = tap_depth(c[0], c[1], ops)
        wc = wt * c[1]
        z.append(zi)
        covered.append(wc > 0)
        wpre.append(wt * c[0])
        wcov.append(wc)
    num, den, full = nearest_cluster(z, covered, wpre, wcov, list(range(8)), ops,
                                     guide=None if guide is None else T.Float(guide))
    edge = dr.select(full | ~(den > 0), plain, num / dr.select(den > 0, den, 1.0))
    return dr.select(active & (cov >= SKY_COVERAGE), edge, dr.inf)


def sample_bilateral(pref: Prefiltered, name: str, u, v, mip_level, z_ref, active=True):
    """`sample` of a colour channel that keeps to the surface at view depth `z_ref`: the same 8
    taps (4 per level, the upper level's only where it is blended in), each weighted by its
    trilinear weight x the depth channel's coverage at that texel x whether the texel's
    depth (pre / cov) lies within EDGE_TOLERANCE of z_ref, then normalised. Where no tap
    qualifies, the plain trilinear sample. Returns the channel's vector type; inactive lanes 0.
    The colour and depth atlases share the level layout (one pre-filter method)."""
    import drjit as dr
    from .cluster import EDGE_TOLERANCE
    T = pref.types
    vtype, active, u, v, blend, k0, k1 = _lookup_setup(pref, name, u, v, mip_level, active)
    upper = active & (blend > 0) & (k1 != k0)
    c0 = _bilinear_taps(pref, name, vtype, k0, u, v, active)
    c1 = _bilinear_taps(pref, name, vtype, k1, u, v, upper)
    d0 = _bilinear_taps(pref, "depth", T.Vector2f, k0, u, v, active)
    d1 = _bilinear_taps(pref, "depth", T.Vector2f, k1, u, v, upper)
    s0 = _lerp_taps(*c0)
    plain = s0 + (_lerp_taps(*c1) - s0) * blend
    z_ref = T.Float(z_ref)
    band = EDGE_TOLERANCE * dr.abs(z_ref)
    ops = DrOps()
    acc, wsum = vtype(0), T.Float(0)
    for (c, _), (d, wt) in zip(_trilinear_taps(c0, c1, blend), _trilinear_taps(d0, d1, blend)):
        z, covered = tap_depth(d[0], d[1], ops)
        w = dr.select(covered & (dr.abs(z - z_ref) <= band), wt * d[1], 0.0)
        acc += w * c
        wsum += w
    out = dr.select(wsum > 0, acc / dr.select(wsum > 0, wsum, 1.0), plain)
    return dr.select(active, out, 0.0)



def level_info(pref: Prefiltered, k, active=True) -> tuple:
    """(offset, width, height, 1 / texel size) of level `k` (UInt32 per lane), for `texel`."""
    import drjit as dr
    T = pref.types
    t = pref.tables
    active = T.Bool(active)
    return (dr.gather(T.UInt32, t["offset"], k, active), dr.gather(T.UInt32, t["width"], k, active),
            dr.gather(T.UInt32, t["height"], k, active), dr.gather(T.Float, t["inv_texel"], k, active))


def texel(pref: Prefiltered, name: str, level: tuple, u, v, active=True):
    """The texel of a level (`level_info`) that holds level-0 pixel coords (u, v), clamped to
    the level's edge: no interpolation. Returns the channel's vector type in the pre-filter's
    precision; for a depth-like channel the texel's view z (pre / cov, +inf where its coverage
    is below SKY_COVERAGE). Inactive lanes read nothing (0; depth +inf)."""
    import drjit as dr
    T = pref.types
    offset, w, h, inv = level
    active = T.Bool(active)
    vtype = {1: T.Float, 2: T.Vector2f, 3: T.Vector3f}[pref.components[name]]
    x = dr.clip(T.Int32(dr.floor(T.Float(u) * inv)), 0, T.Int32(w) - 1)
    y = dr.clip(T.Int32(dr.floor(T.Float(v) * inv)), 0, T.Int32(h) - 1)
    c = dr.gather(vtype, pref.atlas[name], T.UInt32(y) * w + T.UInt32(x) + offset, active)
    if is_depth(name):
        return dr.select(active & (c[1] >= SKY_COVERAGE), c[0] / dr.maximum(c[1], SKY_COVERAGE), dr.inf)
    return c
