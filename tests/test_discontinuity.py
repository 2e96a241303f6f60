"""The discontinuity mask (issue 27 item 4, `ssct_drjit/measure/discontinuity.py`): footprints that
straddle a depth step, sky next to a surface, and the half-occluded lobe's pixels."""
import numpy as np

from ssct_drjit import use_variant

mi = use_variant()

import synthetic  # noqa: E402
from ssct_drjit.measure.discontinuity import cone_half_angle, straddles  # noqa: E402
from ssct_drjit.pipeline import CI_GBUFFER, CI_REFERENCE, FrameSpec, evaluate_result, prepare_frame  # noqa: E402
from ssct_drjit.trace import TraceParams, trace  # noqa: E402
from ssct_drjit.trace.cones import cone_ggx_energy, cone_roughness  # noqa: E402


def test_a_footprint_over_a_depth_step_straddles_it():
    depth = np.full((48, 64), 5.0)
    depth[:, 32:] = 2.0
    u = np.array([[30.0, 10.0, 30.5, 40.0]])
    v = np.full_like(u, 20.0)
    r = np.array([[4.0, 2.0, 1.0, 3.0]])
    np.testing.assert_array_equal(straddles(depth, u, v, r), [[True, False, False, False]])
    depth[:10, :] = np.inf                            # sky above a surface
    assert straddles(depth, np.array([20.0]), np.array([10.0]), np.array([3.0]))[0]
    assert not straddles(depth, np.array([np.nan]), np.array([10.0]), np.array([3.0]))[0]


def test_the_cone_angle_is_the_tracers():
    a = np.linspace(0.0, 1.0, 11)
    import drjit as dr
    np.testing.assert_allclose(cone_half_angle(a), np.array(cone_ggx_energy(dr.llvm.Float(a))), rtol=1e-6)
    np.testing.assert_allclose(cone_half_angle(a, "roughness"), np.array(cone_roughness(dr.llvm.Float(a))), rtol=1e-6)


def test_the_half_occluded_lobe_is_in_the_mask_and_open_floor_is_not():
    from ssct_drjit.measure.discontinuity import discontinuity_mask
    g = synthetic.half_occluded(rough=0.3)
    p = TraceParams()
    m = discontinuity_mask(g, trace(g, p))
    W = g.width
    assert m[43:47, W // 2 - 1:W // 2 + 1].all()      # the board's edge splits their footprints
    assert 0 < m.mean() < 0.5


def test_the_frame_mask_scores_as_any_mask():
    frame = prepare_frame(FrameSpec("occluders", 0.2, (48, 36), gbuffer=CI_GBUFFER, reference=CI_REFERENCE),
                          with_probe=False)
    r = trace(frame.gbuffer, TraceParams())
    rows = evaluate_result(frame, r, ["relmse"], ["glossy", "discontinuity"])
    d = frame.masks["discontinuity"]
    assert d.any() and not (d & ~frame.masks["glossy"]).any()
    assert {x.mask for x in rows} == {"glossy", "discontinuity"}
    assert [x.pixels for x in rows if x.mask == "discontinuity"] == [int(d.sum())]
