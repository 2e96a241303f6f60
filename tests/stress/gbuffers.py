"""The invariants every trace of the stress suite must keep (`check_all`): sane outputs,
bitwise repeatable, mirror-symmetric. The synthetic GBuffers themselves are tests/synthetic.py's
(view space, camera at the origin, x left, y up, z forward).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ssct_drjit.gbuffer import LAYERS, GBuffer
from ssct_drjit import prefilter as pf
from ssct_drjit.trace import MISS_UV, trace

# Horizontal mirroring is exact in the maths but not in float32: the pixel centre's view x
# is (1 - 2 px / W) tan_x z, and fl(1 - fl(2 px / W)) is not always -fl(1 - fl(2 (W - px) / W));
# the projection u = W/2 (1 - x / (z tan_x)) and the bilinear weights round differently on the
# two sides as well. So mirrored outputs agree to a few float32 ulps, and a comparison that
# an ulp decides (z_ray > z_scene, the thickness slab, the epsilon test) can flip a hit:
# The MIP pyramid itself is only mirror-symmetric while every level's width is even: level k+1
# averages columns (2j, 2j+1) of level k, and on an odd width the lone last column sits on the
# right only. So for `mip` with a width W that is not a power of two the mirror check uses
# levels <= 1 + (number of trailing zero bits of W) (`mirror_params`); the Gaussian stack is
# symmetric at every size (clamp-to-edge, centred kernels). The Gaussian pyramid's slice k >= 3
# sits on MIP level k - 2's grid, each made from the level below by pairs, so it is symmetric
# for levels <= 3 + (trailing zero bits of W). `mirror_params` reads both rules off the levels'
# texel sizes.
MIRROR_MAX_FLIPS = 0.02        # share of traced pixels whose hit flag may differ (ties), >= 1 pixel
MIRROR_RTOL = 1e-3             # reflection / confidence on common hits, relative ...
MIRROR_ATOL = 1e-5             # ... plus absolute, in units of the radiance bound
MIRROR_UV_TOL = 1e-2           # hit positions (level-0 pixels): u' = W - u, v' = v
BOUND_RTOL = 1e-5              # filtering/bilinear rounding over the radiance bound


def mirrored(g: GBuffer) -> GBuffer:
    """The GBuffer mirrored left-right: every HxW array flipped, normal.x negated (x points left)."""
    flip = {k: np.ascontiguousarray(g.layer(k)[:, ::-1]) for k in LAYERS}
    flip["normal"] = flip["normal"].copy()
    flip["normal"][..., 0] = -flip["normal"][..., 0]
    return GBuffer(camera=g.camera, **flip)


def radiance_bound(g: GBuffer) -> float:
    """max sanitised direct radiance x max sanitised directional albedo."""
    d = pf.sanitize_channel("direct", g.direct)
    a = pf.sanitize_channel("glossy_albedo", g.glossy_albedo)
    return float(d.max(initial=0.0)) * float(a.max(initial=0.0))


OUTPUTS = ("reflection", "confidence", "hit_u", "hit_v", "steps", "traced")


def assert_sane(g: GBuffer, res, params):
    """Finite outputs, reflection in [0, bound], confidence in [0, 1], misses marked."""
    for k in ("reflection", "confidence", "hit_u", "hit_v"):
        a = getattr(res, k)
        assert np.isfinite(a).all(), f"{k}: {int((~np.isfinite(a)).sum())} non-finite value(s)"
    bound = radiance_bound(g)
    assert (res.reflection >= 0).all(), f"reflection min {res.reflection.min()} < 0"
    assert res.reflection.max(initial=0) <= bound * (1 + BOUND_RTOL), \
        f"reflection max {res.reflection.max()} > bound {bound}"
    assert ((res.confidence >= 0) & (res.confidence <= 1)).all()
    assert (res.steps <= params.max_steps).all()
    assert not res.confidence[~res.traced].any() and not res.steps[~res.traced].any()
    miss = ~res.hit
    assert (res.hit_u[miss] == MISS_UV).all() and (res.hit_v[miss] == MISS_UV).all()
    assert not res.reflection[miss].any()


def assert_identical(a, b, what="second run"):
    for k in OUTPUTS:
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=False), f"{what}: '{k}' differs"
    assert a.levels == b.levels


def assert_mirrored(g: GBuffer, res, res_m):
    """res_m (of the mirrored GBuffer), flipped back, equals res within the documented tolerance."""
    W = g.width
    flip = {k: getattr(res_m, k)[:, ::-1] for k in OUTPUTS}
    np.testing.assert_array_equal(flip["traced"], res.traced)
    hit_m = flip["confidence"] > 0
    differ = (hit_m != res.hit) & res.traced
    allowed = max(1, int(MIRROR_MAX_FLIPS * res.traced.sum()))
    assert differ.sum() <= allowed, f"mirror: {int(differ.sum())} hit flags differ (> {allowed})"
    both = hit_m & res.hit
    scale = max(radiance_bound(g), 1e-30)
    np.testing.assert_allclose(flip["reflection"][both], res.reflection[both],
                               rtol=MIRROR_RTOL, atol=MIRROR_ATOL * scale)
    np.testing.assert_allclose(flip["confidence"][both], res.confidence[both],
                               rtol=MIRROR_RTOL, atol=MIRROR_ATOL)
    np.testing.assert_allclose(W - flip["hit_u"][both], res.hit_u[both], atol=MIRROR_UV_TOL)
    np.testing.assert_allclose(flip["hit_v"][both], res.hit_v[both], atol=MIRROR_UV_TOL)


def mirror_params(params, W: int):
    """`params` with `levels` capped so that the pre-filter is mirror-symmetric (see above):
    the levels whose texels (the filter record's `texel_size`) tile W exactly or span it in one (a level
    is built from the ones below it, so the first that does neither ends the symmetric ones)."""
    from ssct_drjit.prefilter import PREFILTERS
    texel = PREFILTERS[params.filter].texel_size
    even_levels = next((k for k in range(64) if W % int(texel(k)) and texel(k) < W), None)
    if even_levels is None:
        return params
    return replace(params, levels=min(params.levels or even_levels, even_levels))


def check_all(g: GBuffer, params, mirror: bool = True):
    """Trace g: sane, bitwise identical on a second run, mirror-symmetric. Returns the result."""
    res = trace(g, params)
    assert_sane(g, res, params)
    assert_identical(res, trace(g, params))
    if mirror:
        pm = mirror_params(params, g.width)
        base = res if pm is params else trace(g, pm)
        gm = mirrored(g)
        res_m = trace(gm, pm)
        assert_sane(gm, res_m, pm)
        assert_mirrored(g, base, res_m)
    return res
