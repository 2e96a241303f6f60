"""SSCT with the lobe split into sub-cones (`method='ssct-subcones'`, issue 26 item 2): the
seed's cone at alpha 0, the lobe's integral where one colour fills it, closer to the exact
screen-space integral than one cone, and a sweep axis."""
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


def _frame(scene, alpha, res=(48, 36)):
    return prepare_frame(FrameSpec(scene, alpha, res, gbuffer=CI_GBUFFER), with_reference=False).gbuffer


@pytest.mark.parametrize("scene", ["mirror-wall", "spheres"])
def test_at_alpha_0_it_is_the_seed_cone(scene):
    """A delta lobe: sub-cone 0 alone, along the mirror direction, with a cone of angle 0."""
    g = _frame(scene, 0.0)
    ssct = trace(g, TraceParams())
    sub = trace(g, TraceParams(method="ssct-subcones", sub_cones=4))
    np.testing.assert_array_equal(sub.reflection, ssct.reflection)
    np.testing.assert_array_equal(sub.hit_u, ssct.hit_u)
    np.testing.assert_array_equal(sub.confidence, ssct.confidence)
    np.testing.assert_array_equal(sub.steps, ssct.steps)


@pytest.mark.parametrize("k", [1, 3, 8])
def test_a_lobe_filled_by_one_colour_reflects_that_colour(k):
    """A glossy floor before a wall, both of one colour (so no footprint mixes in another):
    where every sub-cone hits, the normalised weights give exactly that colour times the
    glossy albedo."""
    g = synthetic.floor_wall(64, 48, rough=0.05)
    wall = g.normal[..., 2] < 0
    g.direct[:] = [0.7, 0.4, 0.2]
    r = trace(g, TraceParams(method="ssct-subcones", sub_cones=k, edge_fade=0.0))
    full = (r.confidence >= 1.0 - 1e-6) & ~wall      # floor pixels whose every sub-cone hit the wall
    assert full.sum() > 0.3 * (~wall).sum()
    np.testing.assert_allclose(r.reflection[full], (np.array([0.7, 0.4, 0.2]) * g.glossy_albedo[full]),
                               rtol=2e-5, atol=1e-7)
    assert np.isfinite(r.reflection).all() and (r.reflection >= 0).all()


def test_sub_cones_come_closer_to_the_exact_integral_than_one_cone():
    """Against R2 (the converged screen-space integral, no fade) on mirror-wall, alpha 0.2,
    64x48: measured relMSE SSCT MIP 0.28, 4 sub-cones 0.06 (128x96, 4 R2 runs); the test asks
    for less than half, and for 8 sub-cones no worse than 4 by more than the R2 noise."""
    g = _frame("mirror-wall", 0.2, (64, 48))
    m = g.glossy_mask
    base = TraceParams(edge_fade=0.0)
    ex = budget.exact_integral(g, base, runs=4)
    floor = budget.noise_floor(ex.variance, ex.radiance, m)
    one = relmse(trace(g, base).reflection, ex.radiance, m)[0]
    four = relmse(trace(g, TraceParams(edge_fade=0.0, method="ssct-subcones", sub_cones=4)).reflection,
                  ex.radiance, m)[0]
    eight = relmse(trace(g, TraceParams(edge_fade=0.0, method="ssct-subcones", sub_cones=8)).reflection,
                   ex.radiance, m)[0]
    assert floor < 0.1 * one
    assert four < 0.5 * one
    assert eight < four + 3 * floor


def test_loop_modes_and_precisions_agree():
    g = _frame("occluders", 0.2)
    p = TraceParams(method="ssct-subcones", sub_cones=3)
    a = trace(g, p)
    b = trace(g, p, mode="evaluated")
    c = trace(g, TraceParams(method="ssct-subcones", sub_cones=3, precision="float64"))
    np.testing.assert_allclose(b.reflection, a.reflection, rtol=1e-5, atol=1e-6)
    close = np.abs(c.reflection - a.reflection).max(-1) <= 1e-3 * max(a.reflection.max(), 1e-30)
    assert close.mean() > 0.99                # float64 may move a hit across a texel here and there
    assert np.isfinite(c.reflection).all()


@pytest.mark.parametrize("bad", [0, 17, 2.5, True])
def test_sub_cones_is_validated(bad):
    with pytest.raises(SSCTError, match="^sub_cones: must be an integer in \\[1, 16\\]"):
        TraceParams(method="ssct-subcones", sub_cones=bad).validate()


def test_the_numpy_twin_refuses_the_method():
    with pytest.raises(SSCTError, match="method"):
        np_trace(_frame("spheres", 0.2, (16, 12)), TraceParams(method="ssct-subcones"))


def test_sub_cones_is_a_sweep_axis_of_its_method_only(tmp_path):
    from ssct_drjit.sweeps import load_config
    from sweep_configs import write_sweep
    cfg = write_sweep(tmp_path, grid={"roughness": [0.2]}, quality={"method": ["ssct", "ssct-subcones"], "sub_cones": [2, 4]})
    configs = load_config(cfg).configs
    got = sorted((dict(c.quality)["method"], dict(c.quality)["sub_cones"]) for c in configs)
    assert got == [("ssct", 4), ("ssct-subcones", 2), ("ssct-subcones", 4)]
