"""Stochastic SSR (`method='sssr'`): the seed's march at alpha 0, and convergence to the
path-traced reference where every reflected surface is on screen."""
import numpy as np
import pytest

from ssct_drjit import SSCTError, use_variant

mi = use_variant()

from ssct_drjit.pipeline import CI_GBUFFER, FrameSpec, prepare_frame  # noqa: E402
from ssct_drjit.reference import ReferenceParams  # noqa: E402
from ssct_drjit.sweeps import load_config  # noqa: E402
from sweep_configs import write_sweep  # noqa: E402
from ssct_drjit.trace import TraceParams, trace  # noqa: E402


@pytest.mark.parametrize("scene", ["mirror-wall", "occluders", "spheres"])
@pytest.mark.parametrize("march", ["growing", "hiz"])
def test_sssr_at_alpha_0_is_the_seed_march(scene, march):
    """A delta lobe: every sampled direction is the mirror direction, weight 1."""
    g = prepare_frame(FrameSpec(scene, 0.0, (48, 36), gbuffer=CI_GBUFFER), with_reference=False).gbuffer
    ssct = trace(g, TraceParams(march=march))
    one = trace(g, TraceParams(march=march, method="sssr", rays=1, ray_seed=7))
    np.testing.assert_array_equal(one.reflection, ssct.reflection)
    np.testing.assert_array_equal(one.hit_u, ssct.hit_u)
    np.testing.assert_array_equal(one.confidence, ssct.confidence)
    four = trace(g, TraceParams(march=march, method="sssr", rays=4))
    np.testing.assert_allclose(four.reflection, ssct.reflection, rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(four.steps, 4 * ssct.steps)
    resolved = trace(g, TraceParams(march=march, method="sssr", rays=2, resolve="ratio"))
    np.testing.assert_allclose(resolved.reflection, ssct.reflection, rtol=1e-6, atol=1e-7)


def test_the_ratio_resolve_lowers_the_error_of_few_rays():
    """Stachowiak's resolve reuses the 3x3 neighbours' rays: at 1 ray per pixel on mirror-wall,
    alpha 0.2, it cuts relMSE several-fold (measured at 96x72: 0.74 -> 0.09; 4 rays without
    it: 0.20)."""
    from ssct_drjit.pipeline import CI_REFERENCE, evaluate_result
    frame = prepare_frame(FrameSpec("mirror-wall", 0.2, (64, 48), gbuffer=CI_GBUFFER, reference=CI_REFERENCE),
                          with_probe=False)

    def err(**kw):
        r = trace(frame.gbuffer, TraceParams(method="sssr", **kw))
        assert np.isfinite(r.reflection).all()
        return evaluate_result(frame, r, ("relmse",), ("glossy",))[0].value

    plain, resolved = err(rays=1), err(rays=1, resolve="ratio")
    assert resolved < 0.5 * plain, (plain, resolved)
    assert err(rays=4, resolve="ratio") < err(rays=4)


def test_sssr_converges_to_the_reference_where_reflections_are_on_screen():
    """mirror-wall at alpha 0.1 (F0 constant, so the estimator has no Fresnel approximation):
    over the floor pixels whose reflected radiance comes from the visible wall, the mean of
    16 seeds x 8 rays agrees with Mitsuba's reference within the noise of both (measured at
    80x60: bias -0.9%, mean z^2 2.2, the excess over 1 from the GBuffer's sampled albedo and
    pixel-sized screen-space lookups), where SSCT's single filtered cone is off by -12%,
    mean z^2 17."""
    ref = ReferenceParams(target_rel_error=0.03, spp_max=1024, spp_batch=32, min_batches=4, full_spp=0)
    frame = prepare_frame(FrameSpec("mirror-wall", 0.1, (80, 60), gbuffer=CI_GBUFFER, reference=ref),
                          with_probe=False)
    R, g = frame.reference, frame.gbuffer
    lum = R.radiance.mean(-1)
    wall_z = float(np.nanmax(np.where(np.isfinite(g.depth), g.depth, np.nan)))
    sel = R.glossy & (R.onscreen > 0.99) & (lum > 0.2 * lum[R.glossy].max()) & (g.depth < 0.9 * wall_z)
    assert sel.sum() > 500
    outs = np.stack([trace(g, TraceParams(method="sssr", rays=8, ray_seed=s, edge_fade=0.0)).reflection
                     for s in range(16)])
    mean, var = outs.mean(0), outs.var(0, ddof=1) / len(outs)

    def judge(img, v):
        bias = (img[sel].sum() - R.radiance[sel].sum()) / R.radiance[sel].sum()
        z2 = (((img - R.radiance) ** 2) / (v + R.variance + 1e-12))[sel].mean()
        return bias, z2

    bias, z2 = judge(mean, var)
    assert abs(bias) < 0.03 and z2 < 4.0, (bias, z2)
    bias_ssct, z2_ssct = judge(trace(g, TraceParams(edge_fade=0.0)).reflection, var)
    assert z2_ssct > 2 * z2, "the check separates a converging estimator from a biased one"


def test_sssr_seeds_change_the_samples_and_are_reproducible():
    g = prepare_frame(FrameSpec("spheres", 0.2, (32, 24), gbuffer=CI_GBUFFER), with_reference=False).gbuffer
    a = trace(g, TraceParams(method="sssr", rays=2, ray_seed=1)).reflection
    b = trace(g, TraceParams(method="sssr", rays=2, ray_seed=1)).reflection
    c = trace(g, TraceParams(method="sssr", rays=2, ray_seed=2)).reflection
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.isfinite(a).all()


def test_stratified_rays_keep_the_mean_and_lower_the_noise():
    """ray_sampling 'stratified' (a pixel's 16 rays jittered over a 4 x 4 grid of the sample
    square): the mean of independent runs agrees with 'random' runs' (z^2 near 1 per pixel),
    and a run's variance is lower (measured 2.4-3.0x at 64 rays, 128x96, three scenes)."""
    from ssct_drjit.trace.ggx import strata
    assert strata(16) == (4, 4) and strata(64) == (8, 8) and strata(8) == (2, 4) and strata(7) == (1, 7)
    g = prepare_frame(FrameSpec("spheres", 0.2, (48, 36), gbuffer=CI_GBUFFER), with_reference=False).gbuffer
    m = g.glossy_mask
    runs = {s: np.stack([trace(g, TraceParams(method="sssr", rays=16, ray_seed=k, edge_fade=0.0,
                                              ray_sampling=s)).reflection.astype(np.float64)
                         for k in range(12)]) for s in ("random", "stratified")}
    (mr, vr), (ms, vs) = [(r.mean(0), r.var(0, ddof=1)) for r in runs.values()]
    z2 = ((mr - ms) ** 2 / ((vr + vs) / 12 + 1e-12))[m].mean()
    assert 0.7 < z2 < 1.5, z2
    assert vr[m].sum() > 1.5 * vs[m].sum(), (vr[m].sum(), vs[m].sum())


@pytest.mark.parametrize("kw, match", [
    ({"method": "sssr", "rays": 0}, "rays: must be an integer in"),
    ({"method": "sssr", "rays": 65}, "rays: must be an integer in"),
    ({"rays": 4}, "rays: only method 'sssr'"),
    ({"method": "ssr"}, "method: unknown method 'ssr'"),
    ({"fallback": "env"}, "fallback: unknown fallback 'env'"),
    ({"method": "sssr", "ray_seed": -1}, "ray_seed: must be >= 0"),
    ({"resolve": "ratio"}, "resolve: only method 'sssr' reads it, not 'ssct'"),
    ({"method": "sssr", "resolve": "temporal"}, "resolve: unknown resolve 'temporal'"),
    ({"method": "sssr", "ray_sampling": "sobol"}, "ray_sampling: unknown sampling 'sobol'"),
    ({"ray_sampling": "stratified"}, "ray_sampling: only method 'sssr' reads it"),
])
def test_bad_method_parameters_name_the_parameter(kw, match):
    with pytest.raises(SSCTError, match=match):
        TraceParams(**kw).validate()


def test_a_sweep_grid_over_methods_holds_each_distinct_configuration_once(tmp_path):
    grid = {"roughness": [0.1], "filters": ["mip", "gaussian"], "res": ["16x12"]}
    quality = {"method": ["ssct", "sssr"], "rays": [1, 4], "fallback": ["none", "probe"], "probe_parallax": [True, False]}
    configs = load_config(write_sweep(tmp_path, grid=grid, quality=quality, probe={"res": 16})).configs
    keys = [(c.filter, dict(c.quality)["method"], dict(c.quality)["rays"], dict(c.quality)["fallback"],
             dict(c.quality)["probe_parallax"]) for c in configs]
    assert len(keys) == len(set(keys))
    # ssct: 2 filters x (none + probe x 2 parallax) = 6; sssr: 2 rays x 3 = 6, one filter
    assert len(configs) == 12
    assert {k[0] for k in keys if k[1] == "sssr"} == {"mip"}
    assert {k[2] for k in keys if k[1] == "ssct"} == {1}
    bad = write_sweep(tmp_path, filename="bad.toml", grid=grid, quality=quality, probe={"res": 2})
    with pytest.raises(SSCTError, match=r"bad.toml: \[probe\] probe res: must be >= 4"):
        load_config(bad)


@pytest.mark.parametrize("alpha", [0.1, 0.4, 0.8])
def test_the_ray_weights_average_to_one(alpha):
    """Under a constant probe and nothing on screen (dome), every ray returns the same radiance,
    so reflection / glossy albedo is the mean ray weight G1(l) / A(alpha, mu): 1 in expectation
    (measured within 1% over 8 x 8 rays at 40x30)."""
    from ssct_drjit.probe import Probe
    const = Probe(radiance=np.ones((16, 32, 3), np.float32), distance=np.full((16, 32), np.inf, np.float32),
                  position=np.zeros(3))
    g = prepare_frame(FrameSpec("dome", alpha, (40, 30), gbuffer=CI_GBUFFER), with_reference=False).gbuffer
    out = np.mean([trace(g, TraceParams(method="sssr", rays=8, ray_seed=s, fallback="probe"), probe=const).reflection
                   for s in range(8)], 0)
    ratio = out[..., 1].sum() / g.glossy_albedo[..., 1].sum()
    assert abs(ratio - 1.0) < 0.02, ratio
