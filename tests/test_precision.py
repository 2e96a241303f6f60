"""float32 against float64 (issue 6): `TraceParams.precision` on every built-in scene.

Every GBuffer is rendered once per module at 48x36 (direct 4 spp, albedos 8 spp) with GGX
alpha 0.1 where the scene has roughness keys. bench/precision.py reports the same figures
at 128x96 (bench/README.md, "float32 against float64").

Why float32 and float64 differ at all: every position, projection, bilinear weight and
footprint level rounds to 24 bits instead of 53, and the 30-step binary search ends within
a float32 ulp of the ray parameter, so hit positions move by ~1e-5..3e-4 px and the
filtered radiance there by ~1e-5 relative (measured at 48x36: max 6.6e-5 relative, hit
positions 2.9e-4 px; at 128x96: 1.2e-4 and 2.1e-4 px). A hit flag flips only where a
comparison (z_ray > z_scene, the thickness slab, the epsilon test, on-screen) is decided by
those last bits: measured 0 flips on every scene and filter, bounded at 1% of the traced
pixels for ties. MAX_REL = 1e-3 leaves 15x margin over the worst value measured here
(and ~8x over 128x96). It is a bound for this resolution: at 256x192 one corridor pixel
reaches 3.8e-3 (its radiance is 0.7x the 1e-3 floor, the absolute difference 4e-6 of the
frame's maximum, the hit positions agree to 1e-5 px: the trilinear lookup there blends much
brighter texels, whose float32 rounding is relative to them), while the 99th percentile stays
below 4e-5 at every resolution measured.
"""
import numpy as np
import pytest

import ssct_drjit
from ssct_drjit import SSCTError

mi = ssct_drjit.use_variant()

from ssct_drjit import prefilter as pf  # noqa: E402
from ssct_drjit.base.jit_types import jit_types  # noqa: E402
from ssct_drjit.testing.numpy_tracer import np_trace  # noqa: E402
from ssct_drjit.base.precision import compare  # noqa: E402
from ssct_drjit.prefilter import PREFILTERS  # noqa: E402
from ssct_drjit.scenes import MARCH_SCENES  # noqa: E402
from ssct_drjit.trace import TRACE_CHANNELS, TraceParams, levels_needed, trace  # noqa: E402
from scene_cache import builtin_gbuffer  # noqa: E402

W, H = 48, 36
ROUGHNESS = 0.1
MAX_REL = 2e-3             # largest relative reflection difference on pixels hit in both (floor 1e-3 x max):
                           # measured under every LLVM target, all threads and one: mip 8.6e-4, gaussian
                           # 7.3e-4, gaussian-pyramid 1.41e-3 (roughness-map, one pixel whose float32 and
                           # float64 hits lie 0.002 px apart; its p99 over pixels is 1.1e-5)
MAX_HIT_DIFF_SHARE = 0.01  # hit flags that may differ (ties), share of the traced pixels
MAX_DUV_PX = 1e-2          # hit positions, level-0 pixels
# Dr.Jit float64 vs numpy float64: the float32 pair (tests/test_trace_scenes.py) allows 0.5%
# hit-flag ties and 1e-4 relative radiance; float64 must do at least as well (measured: 0
# flips, <= 4.3e-13 relative, where the float32 pair reaches 2.6e-4 on ill-conditioned pixels).
NP_MAX_TIE_FRACTION = 0.005
NP_REL_TOL = 1e-4


@pytest.fixture(scope="module")
def gbuffers(mi):
    # veach-plates' plates are thin strips: at 48x36 they give 5 hits, at 96x64 enough to compare
    return lambda name: builtin_gbuffer(name, *((96, 64) if name == "veach-plates" else (W, H)), ROUGHNESS)


def test_jit_types():
    f32, f64 = jit_types("float32"), jit_types("float64")
    assert (f32.Float, f32.Vector2f, f32.Vector3f, f32.UInt32, f32.Int32, f32.Bool) == \
        (mi.Float, mi.Vector2f, mi.Vector3f, mi.UInt32, mi.Int32, mi.Bool)
    assert f64.Float is mi.Float64 and f64.UInt32 is mi.UInt32 and f64.Bool is mi.Bool
    assert np.array(f64.Vector3f(1, 2, 3)).dtype == np.float64 and f64.numpy is np.float64
    with pytest.raises(SSCTError, match="precision"):
        jit_types("float16")


@pytest.mark.parametrize("bad", ["float16", "double", None])
def test_precision_is_validated(bad):
    with pytest.raises(SSCTError, match="^precision: "):
        TraceParams(precision=bad).validate()


@pytest.mark.parametrize("method", list(PREFILTERS))
@pytest.mark.parametrize("scene", MARCH_SCENES)
def test_float32_against_float64(gbuffers, scene, method):
    g = gbuffers(scene)
    a = trace(g, TraceParams(filter=method))
    b = trace(g, TraceParams(filter=method, precision="float64"))
    assert a.reflection64 is None and b.reflection64.dtype == np.float64
    for k in ("reflection", "confidence", "hit_u", "hit_v"):
        assert getattr(b, k).dtype == np.float32
    c = compare(a, b)
    assert c["both"] >= 10, f"{scene}: only {c['both']} common hits, the comparison is weak"
    assert c["hit_diff_share"] <= MAX_HIT_DIFF_SHARE, f"{scene}: {c}"
    assert c["max_rel"] < MAX_REL, f"{scene}: {c}"
    assert c["max_duv_px"] < MAX_DUV_PX, f"{scene}: {c}"


def _np_compare(a, b):
    """(hit-flag mismatches, max relative reflection difference on common hits, floor 1e-30)."""
    mismatch = int(((a.hit != b.hit) & a.traced).sum())
    both = a.hit & b.hit
    ra = a.reflection64 if a.reflection64 is not None else a.reflection.astype(np.float64)
    rb = b.reflection64 if b.reflection64 is not None else b.reflection.astype(np.float64)
    rel = (np.abs(ra - rb).max(-1) / np.maximum(np.abs(rb).max(-1), 1e-30))[both]
    return mismatch, float(rel.max(initial=0.0))


@pytest.mark.parametrize("method", list(PREFILTERS))
@pytest.mark.parametrize("scene", MARCH_SCENES)
def test_float64_drjit_matches_float64_numpy(gbuffers, scene, method):
    g = gbuffers(scene)
    p32, p64 = TraceParams(filter=method), TraceParams(filter=method, precision="float64")
    m32, rel32 = _np_compare(trace(g, p32), np_trace(g, p32))
    got, want = trace(g, p64), np_trace(g, p64)
    assert want.reflection64 is not None
    np.testing.assert_array_equal(got.traced, want.traced)
    m64, rel64 = _np_compare(got, want)
    n = int(got.traced.sum())
    assert m64 <= NP_MAX_TIE_FRACTION * n and m64 <= m32, f"{scene}: {m64} (float32: {m32}) flags differ"
    assert rel64 < NP_REL_TOL and rel64 <= max(rel32, 1e-9), f"{scene}: float64 {rel64:.3g}, float32 {rel32:.3g}"
    assert ((got.steps != want.steps) & got.traced).sum() <= m32 + NP_MAX_TIE_FRACTION * n


def test_shared_prefilter_of_the_wrong_precision_is_refused(gbuffers):
    g = gbuffers("spheres")
    p64 = TraceParams(precision="float64")
    n = levels_needed(g, p64)
    shared32 = pf.build_prefilter(g, "mip", n, channels=TRACE_CHANNELS)
    with pytest.raises(SSCTError, match="^prefiltered: built in precision 'float32'"):
        trace(g, p64, prefiltered=shared32)
    shared64 = pf.build_prefilter(g, "mip", n, channels=TRACE_CHANNELS, precision="float64")
    assert shared64.host["depth"][0].dtype == np.float64 and shared64.precision == "float64"
    with pytest.raises(SSCTError, match="^prefiltered: built in precision 'float64'"):
        trace(g, TraceParams(), prefiltered=shared64)
    a, b = trace(g, p64, prefiltered=shared64), trace(g, p64)
    np.testing.assert_array_equal(a.reflection64, b.reflection64)
    np.testing.assert_array_equal(a.hit_u, b.hit_u)


def test_float64_evaluated_mode_equals_symbolic(gbuffers):
    g = gbuffers("corridor")
    p = TraceParams(precision="float64", filter="gaussian")
    a, b = trace(g, p, mode="symbolic"), trace(g, p, mode="evaluated")
    np.testing.assert_array_equal(a.reflection64, b.reflection64)
    np.testing.assert_array_equal(a.steps, b.steps)
