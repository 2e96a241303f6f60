"""Per-process caches are keyed by the content they were built from: a GBuffer of the same frame
spec with other content (rendered again on another CPU, or read from the committed inputs) never
gets a pre-filter, an exact rung or a probe convolution built for another."""
import copy

import numpy as np
import pytest

import ssct_drjit
from ssct_drjit import pipeline
from ssct_drjit.ci import golden
from ssct_drjit.trace import trace

ssct_drjit.use_variant()


def _case(cid):
    return next(c for c in golden.cases() if c.id == cid)


def _moved_by_an_ulp(frame):
    """The frame with one depth texel one float32 ulp further: what a render on another CPU gives."""
    other = copy.copy(frame)
    other.gbuffer = copy.deepcopy(frame.gbuffer)
    d = other.gbuffer.depth
    iy, ix = np.argwhere(np.isfinite(d))[len(np.argwhere(np.isfinite(d))) // 2]
    d[iy, ix] = np.nextafter(d[iy, ix], np.float32(np.inf))
    return other


def test_a_gbuffer_of_the_same_spec_with_other_content_gets_its_own_prefilter():
    case = _case("mirror-wall-medium-mip")
    committed = golden.case_frame(case)
    params = case.params()
    first, _, _ = pipeline.shared_prefilter(committed, params)
    again, _, reused = pipeline.shared_prefilter(copy.deepcopy(committed), params)
    assert reused and again is first                      # equal content: shared
    other = _moved_by_an_ulp(committed)
    assert other.spec.key == committed.spec.key
    pref, _, reused = pipeline.shared_prefilter(other, params)
    assert not reused and pref is not first
    trace(other.gbuffer, params, prefiltered=pref)        # built on its own GBuffer: the check passes
    # and the committed frame, asked again after the other, still gets its own
    assert pipeline.shared_prefilter(committed, params)[0] is first


def test_the_probe_convolution_is_keyed_by_the_probe_content():
    from ssct_drjit.trace.fallback import prefiltered_probe
    probe = golden.case_frame(_case("mirror-wall-medium-mip-probe")).probe
    a = prefiltered_probe(probe)
    assert prefiltered_probe(copy.deepcopy(probe)) is a
    other = copy.deepcopy(probe)
    other.radiance[0, 0, 0] = np.nextafter(other.radiance[0, 0, 0], np.float32(np.inf))
    assert prefiltered_probe(other) is not a


def test_an_exact_rung_is_keyed_by_the_gbuffer_and_mask_content():
    from ssct_drjit.ci import case_inputs, thresholds as th
    from ssct_drjit.sweeps import score as sc
    case = _case("mirror-wall-medium-mip")
    frame = case_inputs.frame(th.inputs_file(), case, seed=0)
    params = case.params()
    result = trace(frame.gbuffer, params)
    sc.budget_columns(frame, params, result)
    n = len(sc._EXACT)
    sc.budget_columns(copy.copy(frame), params, result)
    assert len(sc._EXACT) == n                            # the same content: the same rung
    sc.budget_columns(_moved_by_an_ulp(frame), params, result)
    assert len(sc._EXACT) == min(n + 1, sc.EXACT_KEPT)    # another GBuffer: a rung of its own (the oldest out)
    assert _moved_by_an_ulp(frame).gbuffer.content_key() in {k[0] for k in sc._EXACT}


@pytest.mark.slow
def test_a_rerendered_gbuffer_shares_a_prefilter_with_the_committed_one_only_if_equal():
    """The issue's case: the committed inputs and a render of the same spec on this CPU in one
    process. They share a pre-filter exactly when their content is bitwise equal."""
    from ssct_drjit.ci.case_inputs import needs, spec_of
    from ssct_drjit.gbuffer import render_gbuffer
    from ssct_drjit.scenes import load_scene
    case = _case("mirror-wall-medium-mip")
    committed = golden.case_frame(case)
    n = needs([case])["mirror-wall-medium"]
    spec = spec_of(n, golden.GOLDEN_RES)
    g = render_gbuffer(load_scene(n.scene, {}, n.roughness), *spec.res, direct_spp=spec.gbuffer.direct_spp,
                       albedo_spp=spec.gbuffer.albedo_spp, seed=spec.gbuffer.seed)
    rendered = copy.copy(committed)
    rendered.gbuffer = g
    params = case.params()
    a = pipeline.shared_prefilter(committed, params)[0]
    b = pipeline.shared_prefilter(rendered, params)[0]
    equal = g.content_key() == committed.gbuffer.content_key()
    assert (a is b) == equal
    trace(g, params, prefiltered=b)
