"""The march finds the first surface (issue 11): no occluder skipped, for both marches.

On the built-in `occluders` scene at alpha 0 every floor pixel's exact mirror hit is a ray
cast (`ssct_drjit.testing.mirror`); the tracer must land within 1 px of it on >= 99.5% of the
checkable pixels (hit visible on screen, away from depth edges). The seed's march as written
(`first_hit=False`) takes the wall behind a box on several percent of them, which is what
makes the check able to fail.
"""
import numpy as np
import pytest

import ssct_drjit

mi = ssct_drjit.use_variant()

from ssct_drjit.gbuffer import render_gbuffer  # noqa: E402
from ssct_drjit.scenes import load_scene  # noqa: E402
from ssct_drjit.testing.mirror import exact_mirror_hits, first_hit_stats  # noqa: E402
from ssct_drjit.testing.numpy_tracer import np_trace  # noqa: E402
from ssct_drjit.trace import TraceParams, trace  # noqa: E402
from ssct_drjit.trace import hiz  # noqa: E402

RES = (128, 96)
TARGET = 0.995


@pytest.fixture(scope="module")
def occluders():
    loaded = load_scene("occluders", roughness=0.0)
    g = render_gbuffer(loaded, *RES, direct_spp=1, albedo_spp=1)
    exact = exact_mirror_hits(loaded, g, trace(g, TraceParams()).traced)
    assert exact.checkable.sum() > 1500, "too few checkable pixels for a 0.5% criterion"
    return loaded, g, exact


@pytest.mark.parametrize("march", ["growing", "hiz"])
@pytest.mark.parametrize("method", ["mip", "gaussian"])
def test_first_surface_within_one_pixel(occluders, march, method):
    _, g, exact = occluders
    stats = first_hit_stats(trace(g, TraceParams(filter=method, march=march)), exact)
    assert stats["share_within"] >= TARGET, stats


@pytest.mark.parametrize("method", ["mip", "gaussian"])
def test_the_seed_march_as_written_skips_occluders_here(occluders, method):
    """The scene exposes the failure: without the first-hit walk several percent hit far away."""
    _, g, exact = occluders
    stats = first_hit_stats(trace(g, TraceParams(filter=method, first_hit=False)), exact)
    assert stats["share_far"] > 0.02, stats


@pytest.mark.parametrize("kw", [{}, {"march": "hiz"}, {"march": "hiz", "max_rejections": 0},
                                {"first_hit": False}])
def test_marches_match_the_numpy_twin_on_occluders(occluders, kw):
    _, g, _ = occluders
    a, b = trace(g, TraceParams(**kw)), np_trace(g, TraceParams(**kw))
    assert a.hit.sum() > 1000
    assert ((a.hit != b.hit) & a.traced).sum() <= 0.005 * a.traced.sum()
    both = a.hit & b.hit
    np.testing.assert_allclose(a.hit_u[both], b.hit_u[both], atol=2.0 / 256)
    np.testing.assert_allclose(a.hit_v[both], b.hit_v[both], atol=2.0 / 256)


def test_min_pyramid_is_the_min_of_each_block():
    rng = np.random.default_rng(3)
    for h, w in ((37, 23), (1, 9), (16, 16), (5, 1)):
        depth = rng.uniform(1, 10, (h, w)).astype(np.float32)
        depth[rng.random((h, w)) < 0.2] = np.inf
        pyr = hiz.min_pyramid(mi.Float(depth.ravel()), h, w)
        atlas, offs = np.array(pyr.atlas), np.array(pyr.offset)
        ws, hs = (np.array(x) for x in hiz.level_size(pyr, mi.UInt32(np.arange(len(offs)))))   # the walk's sizes
        level = depth
        for k in range(len(offs)):
            got = atlas[offs[k]:offs[k] + ws[k] * hs[k]].reshape(hs[k], ws[k])
            np.testing.assert_array_equal(got, level)
            hh, ww = level.shape
            pad = np.full((2 * ((hh + 1) // 2), 2 * ((ww + 1) // 2)), np.inf, np.float32)
            pad[:hh, :ww] = level
            level = np.minimum(np.minimum(pad[0::2, 0::2], pad[1::2, 0::2]),
                               np.minimum(pad[0::2, 1::2], pad[1::2, 1::2]))
        assert hs[-1] == ws[-1] == 1 and np.isclose(atlas[offs[-1]], depth.min())


def test_march_is_validated():
    from ssct_drjit import SSCTError
    with pytest.raises(SSCTError, match="march"):
        TraceParams(march="linear").validate()
    with pytest.raises(SSCTError, match="first_hit"):
        TraceParams(first_hit="yes").validate()
