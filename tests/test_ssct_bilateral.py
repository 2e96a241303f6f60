"""SSCT whose hit colour keeps to the hit's surface (`method='ssct-bilateral'`, issue 26 item 3):
the lookup on step edges and flat depth, and the method against plain SSCT."""
import numpy as np
import pytest

from ssct_drjit import SSCTError, use_variant

mi = use_variant()

from ssct_drjit import prefilter as pf  # noqa: E402
from ssct_drjit.pipeline import CI_GBUFFER, FrameSpec, prepare_frame  # noqa: E402
from ssct_drjit.testing.numpy_tracer import np_trace  # noqa: E402
from ssct_drjit.trace import TraceParams, trace  # noqa: E402

H, W = 32, 48


def _edge(method, near=1.0, far=2.0):
    """Depth `near` (colour red) left of column W/2, `far` (blue) right of it."""
    depth = np.full((H, W), far, np.float32)
    depth[:, : W // 2] = near
    direct = np.zeros((H, W, 3), np.float32)
    direct[:, : W // 2, 0] = 1.0
    direct[:, W // 2:, 2] = 1.0
    return pf.build_prefilter({"depth": depth, "direct": direct}, method, channels=("depth", "direct"))


def _at(p, fn, u, lod, **kw):
    n = len(u)
    args = (mi.Float(u), mi.Float(np.full(n, H / 2)), mi.Float(np.full(n, lod)))
    return np.array(fn(p, "direct", *args, **kw)).T          # n x 3


@pytest.mark.parametrize("method", list(pf.PREFILTERS))
@pytest.mark.parametrize("lod", [1.0, 2.5, 3.0])
def test_a_hit_reads_less_colour_of_the_other_side_of_a_step_edge(method, lod):
    """Lookups within a footprint of the edge, on either side, at that side's depth: the plain
    lookup mixes in the other side's colour; the bilateral one keeps to taps whose depth is
    within 10% of the hit's. MIP's texels are pure here (the edge lies on their boundaries):
    none of the other colour. A Gaussian texel is blurred across the edge, depth and colour
    alike: a kept tap holds at most 10% of the other side's colour, and where no tap with a
    weight is in the band the lookup is the plain one: never more than the plain lookup's, and
    where the taps are mixed alike (the stack at sigma 4 near the edge) no less either."""
    p = _edge(method)
    for side, z, other in ((-1, 1.0, 2), (1, 2.0, 0)):
        u = W / 2 + side * np.array([0.75, 1.5, 2.5, 4.5, 6.5, 8.5])
        plain = _at(p, pf.sample, u, lod)
        kept = _at(p, lambda *a: pf.sample_bilateral(*a, mi.Float(np.full(len(u), z))), u, lod)
        assert plain[:, other].max() > 0.1                          # the plain lookup mixes
        np.testing.assert_allclose(kept.sum(1), 1.0, rtol=1e-5)     # normalised
        if method == "mip":
            assert kept[:, other].max() <= 1e-6, (side, kept)
        else:
            assert (kept[:, other] <= plain[:, other] + 1e-6).all(), (side, kept, plain)
            if lod < 3:           # at sigma 4 every tap the stack has here is mixed alike: no gain
                assert (kept[:, other] < plain[:, other] - 0.01).any(), (side, kept, plain)


@pytest.mark.parametrize("method", list(pf.PREFILTERS))
def test_on_a_smooth_surface_it_is_the_plain_lookup(method):
    rng = np.random.default_rng(3)
    depth = (2.0 + 0.01 * rng.random((H, W))).astype(np.float32)     # within 10% everywhere
    direct = rng.random((H, W, 3)).astype(np.float32)
    p = pf.build_prefilter({"depth": depth, "direct": direct}, method, channels=("depth", "direct"))
    n = 200
    u, v, lod = rng.uniform(0, W, n), rng.uniform(0, H, n), rng.uniform(0, p.levels - 1, n)
    a = np.array(pf.sample(p, "direct", mi.Float(u), mi.Float(v), mi.Float(lod))).T
    b = np.array(pf.sample_bilateral(p, "direct", mi.Float(u), mi.Float(v), mi.Float(lod), mi.Float(np.full(n, 2.0)))).T
    np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6)


def test_no_tap_at_the_hit_depth_falls_back_to_the_plain_lookup():
    p = _edge("mip")
    u = np.array([10.0, 30.0])
    plain = _at(p, pf.sample, u, 2.0)
    none = _at(p, lambda *a: pf.sample_bilateral(*a, mi.Float([5.0, 5.0])), u, 2.0)
    np.testing.assert_array_equal(none, plain)
    off = np.array(pf.sample_bilateral(p, "direct", mi.Float(u), mi.Float([16.0, 16.0]), mi.Float([2.0, 2.0]),
                                       mi.Float([1.0, 1.0]), mi.Bool([False, False])))
    assert not off.any()


@pytest.mark.parametrize("scene", ["occluders", "spheres"])
def test_the_method_marches_as_ssct_and_shades_apart_at_edges(scene):
    g = prepare_frame(FrameSpec(scene, 0.2, (64, 48), gbuffer=CI_GBUFFER), with_reference=False).gbuffer
    a, b = trace(g, TraceParams()), trace(g, TraceParams(method="ssct-bilateral"))
    np.testing.assert_array_equal(a.hit, b.hit)
    np.testing.assert_array_equal(a.hit_u, b.hit_u)
    np.testing.assert_array_equal(a.confidence, b.confidence)
    assert np.isfinite(b.reflection).all() and (b.reflection >= 0).all()
    differ = (np.abs(a.reflection - b.reflection).max(-1) > 1e-4 * max(a.reflection.max(), 1e-30)) & a.hit
    assert 0 < differ.sum() < a.hit.sum()           # some hits straddle an edge, most do not


def test_the_method_is_validated_and_the_numpy_twin_refuses_it():
    with pytest.raises(SSCTError, match="^rays: "):
        TraceParams(method="ssct-bilateral", rays=2).validate()
    with pytest.raises(SSCTError, match="^resolve: "):
        TraceParams(method="ssct-bilateral", resolve="ratio").validate()
    g = prepare_frame(FrameSpec("spheres", 0.2, (16, 12), gbuffer=CI_GBUFFER), with_reference=False).gbuffer
    with pytest.raises(SSCTError, match="method"):
        np_trace(g, TraceParams(method="ssct-bilateral"))
