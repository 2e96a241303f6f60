"""SSCT that accumulates the cone's coverage front to back (`method='ssct-coverage'`, issue 26
item 1): a half-occluded lobe gets the occluded share, a lobe filled by one colour that
colour, and the estimator is closer to the exact screen-space integral than one hit."""
import numpy as np
import pytest

from ssct_drjit import SSCTError, use_variant

mi = use_variant()

import synthetic  # noqa: E402
from ssct_drjit.measure import budget  # noqa: E402
from ssct_drjit.measure.metrics import relmse  # noqa: E402
from ssct_drjit.pipeline import CI_GBUFFER, FrameSpec, prepare_frame  # noqa: E402
from ssct_drjit.testing.numpy_tracer import np_trace  # noqa: E402
from ssct_drjit.trace import TraceParams, trace  # noqa: E402
from ssct_drjit.trace.ssct_coverage import POINTS  # noqa: E402

COVERAGE = TraceParams(method="ssct-coverage", edge_fade=0.0)


def test_a_half_occluded_lobe_gets_the_occluded_share():
    """Floor pixels on the centre column in front of a red board that covers the left half of
    the view, a blue wall behind the right half: half the lobe is the board's (symmetry). The
    board's share (red, colour 1 x albedo 1) is 0.5 to within half of one of the footprint's
    12 points (SSCT's one hit: 0.38-0.44); the rest that was found (blue) reached the wall, at most the other half (the
    wider footprint at the wall may leave the screen: not found)."""
    g = synthetic.half_occluded(rough=0.3)
    W = g.width
    r = trace(g, COVERAGE)
    px = r.reflection[43:47, W // 2 - 1:W // 2 + 1]
    conf = r.confidence[43:47, W // 2 - 1:W // 2 + 1]
    assert (conf > 0.75).all()
    np.testing.assert_allclose(px[..., 0], 0.5, atol=0.5 / len(POINTS))
    one = trace(g, TraceParams(edge_fade=0.0)).reflection[43:47, W // 2 - 1:W // 2 + 1, 0]
    assert np.abs(one - 0.5).max() > 1.0 / len(POINTS)     # the seed's one hit does not get it
    assert (px[..., 2] <= 0.5 + 1e-6).all() and (px[..., 2] > 0.25).all()
    np.testing.assert_allclose(px[..., 0] + px[..., 2], conf, rtol=1e-5)    # red + blue = what was found
    assert (px[..., 1] == 0).all()


def test_a_lobe_filled_by_one_colour_reflects_that_colour():
    """floor_wall in one colour (no footprint mixes in another): where the whole cone was found,
    the reflection is that colour times the glossy albedo."""
    g = synthetic.floor_wall(64, 48, rough=0.05)
    wall = g.normal[..., 2] < 0
    g.direct[:] = [0.7, 0.4, 0.2]
    r = trace(g, COVERAGE)
    full = (r.confidence >= 1.0 - 1e-6) & ~wall
    assert full.sum() > 0.3 * (~wall).sum()
    np.testing.assert_allclose(r.reflection[full], np.array([0.7, 0.4, 0.2]) * g.glossy_albedo[full],
                               rtol=2e-5, atol=1e-7)


def test_coverage_comes_closer_to_the_exact_integral_than_one_hit():
    """Against R2 on spheres, alpha 0.2, 64x48 (measured at 128x96: relMSE SSCT MIP 0.62,
    coverage 0.06): less than half."""
    g = prepare_frame(FrameSpec("spheres", 0.2, (64, 48), gbuffer=CI_GBUFFER), with_reference=False).gbuffer
    m = g.glossy_mask
    ex = budget.exact_integral(g, TraceParams(edge_fade=0.0), runs=4)
    one = relmse(trace(g, TraceParams(edge_fade=0.0)).reflection, ex.radiance, m)[0]
    cov = relmse(trace(g, COVERAGE).reflection, ex.radiance, m)[0]
    assert budget.noise_floor(ex.variance, ex.radiance, m) < 0.1 * one
    assert cov < 0.5 * one


@pytest.mark.parametrize("scene", ["occluders", "look-down"])
def test_loop_modes_agree_and_nothing_leaves_unfinite(scene):
    g = prepare_frame(FrameSpec(scene, 0.2, (48, 36), gbuffer=CI_GBUFFER), with_reference=False).gbuffer
    p = TraceParams(method="ssct-coverage")
    a, b = trace(g, p), trace(g, p, mode="evaluated")
    np.testing.assert_allclose(b.reflection, a.reflection, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(b.confidence > 0, a.confidence > 0)
    assert np.isfinite(a.reflection).all() and (a.reflection >= 0).all()
    assert ((a.confidence >= 0) & (a.confidence <= 1)).all()


def test_the_method_reads_one_layer_and_the_numpy_twin_refuses_it():
    with pytest.raises(SSCTError, match="^layers: method 'ssct-coverage' reads one depth layer"):
        TraceParams(method="ssct-coverage", layers=2).validate()
    g = prepare_frame(FrameSpec("spheres", 0.2, (16, 12), gbuffer=CI_GBUFFER), with_reference=False).gbuffer
    with pytest.raises(SSCTError, match="method"):
        np_trace(g, TraceParams(method="ssct-coverage"))
