"""Glossy references: the right quantity (furnace, direct agreement), converged, cached."""
import time

import numpy as np
import pytest
from scipy import stats

from ssct_drjit.gbuffer import render_gbuffer
from ssct_drjit.gbuffer import pixel_centre_rays
from ssct_drjit.reference import ReferenceParams, get_reference, render_reference
from ssct_drjit.reference.batches import _Moments, _neighbour_mean, plan_batches
from ssct_drjit.scenes import BUILTIN, load_scene

from conftest import skip_without_assets


def sidak_t(n_tests, dof, alpha=0.01):
    """Two-sided critical |t| for n_tests tests at family-wise significance alpha (Sidak)."""
    per_test = 1 - (1 - alpha) ** (1 / max(n_tests, 1))
    return stats.t.ppf(1 - per_test / 2, dof)


@pytest.mark.slow       # reference renders / Dask infrastructure: `make test-all` (CI) runs it
@pytest.mark.parametrize("name", list(BUILTIN))
def test_furnace_equals_glossy_albedo(mi, name):
    """L_direct := 1 turns the reference into the lobe's directional albedo, which the GBuffer
    computes on its own code path (the ssct_gbuffer integrator)."""
    skip_without_assets(name)
    loaded = load_scene(name)
    albedo_spp = 1024
    g = render_gbuffer(loaded, 24, 24, direct_spp=1, albedo_spp=albedo_spp, seed=3)
    p = ReferenceParams(spp_batch=16, min_batches=16, spp_max=256, target_rel_error=1e-9,
                        full_spp=0, furnace=True, seed=5)
    ref = render_reference(loaded, g, p)
    m = g.glossy_mask
    assert ref.info["spp"] == 256 and m.sum() >= 10
    diff = (ref.radiance - g.glossy_albedo).astype(np.float64)
    # Per-pixel batch variances are unreliable here: GGX sends ~alpha^2 of its samples below
    # the horizon (weight 0), a rare event a 256-sample pixel often never sees. So test each
    # material (same roughness and F0) as a whole, with the spread across its pixels.
    materials = np.unique(np.concatenate([g.roughness[m][:, None], g.f0[m]], 1).round(5), axis=0)
    assert len(materials) >= 1
    for mat in materials:
        sel = m & np.all(np.isclose(np.concatenate([g.roughness[..., None], g.f0], -1), mat, atol=1e-5), -1)
        d = diff[sel]
        if mat[0] == 0:                                   # delta lobe: no noise at all
            assert np.abs(d).max() < 1e-5, (name, mat, np.abs(d).max())
            continue
        assert np.abs(d).max() < 0.05, (name, mat, np.abs(d).max())
        if sel.sum() >= 8:
            se = d.std(0, ddof=1) / np.sqrt(sel.sum()) + 1e-7
            assert (np.abs(d.mean(0)) < 4.5 * se).all(), (name, mat, d.mean(0), se)


@pytest.mark.slow       # reference renders / Dask infrastructure: `make test-all` (CI) runs it
def test_halving_and_variance_prediction(mi):
    loaded = load_scene("spheres")
    g = render_gbuffer(loaded, 32, 32, direct_spp=1, albedo_spp=1)

    # the same batch size throughout: the 1/N law holds in the number of independent batches
    # (a low-discrepancy batch's own variance falls faster than 1/N in its samples)
    def ref(spp, seed):
        return render_reference(loaded, g, ReferenceParams(
            spp_batch=16, min_batches=spp // 16, spp_max=spp, target_rel_error=1e-9,
            full_spp=0, seed=seed))

    hi, lo1, lo4 = ref(8192, 1), ref(128, 2), ref(512, 3)
    m = g.glossy_mask
    rmse1 = np.sqrt(np.mean((lo1.radiance[m] - hi.radiance[m]) ** 2))
    rmse4 = np.sqrt(np.mean((lo4.radiance[m] - hi.radiance[m]) ** 2))
    assert 1.7 <= rmse1 / rmse4 <= 2.3, (rmse1, rmse4)
    for lo, rmse in ((lo1, rmse1), (lo4, rmse4)):
        predicted = np.sqrt(np.mean(lo.variance[m] + hi.variance[m]))
        assert abs(predicted / rmse - 1) < 0.3, (predicted, rmse)


@pytest.mark.slow       # reference renders / Dask infrastructure: `make test-all` (CI) runs it
def test_cache_second_call_is_fast_and_identical(mi, tmp_path):
    loaded = load_scene("mirror-wall", roughness=0.05)
    g = render_gbuffer(loaded, 32, 24, direct_spp=1, albedo_spp=1)
    p = ReferenceParams(spp_batch=32, spp_max=512, target_rel_error=0.01, full_spp=16)
    t0 = time.perf_counter()
    a, cached_a = get_reference(loaded, g, p, cache_dir=tmp_path)
    t1 = time.perf_counter()
    b, cached_b = get_reference(loaded, g, p, cache_dir=tmp_path)
    t2 = time.perf_counter()
    assert not cached_a and cached_b
    assert (t1 - t0) > 20 * (t2 - t1), (t1 - t0, t2 - t1)
    assert np.array_equal(a.radiance, b.radiance) and np.array_equal(a.variance, b.variance)
    assert np.array_equal(a.onscreen, b.onscreen) and np.array_equal(a.full, b.full)
    # another roughness is another reference
    loaded2 = load_scene("mirror-wall", roughness=0.1)
    _, cached_c = get_reference(loaded2, render_gbuffer(loaded2, 32, 24, 1, 1), p, cache_dir=tmp_path)
    assert not cached_c


@pytest.mark.slow       # reference renders (7 s): `make test-all` (CI) runs it
def test_only_glossy_pixels_get_samples(mi):
    loaded = load_scene("spheres")
    g = render_gbuffer(loaded, 24, 24, direct_spp=1, albedo_spp=4)
    ref = render_reference(loaded, g, ReferenceParams(spp_batch=8, spp_max=32, full_spp=0))
    assert ref.info["glossy_pixels"] == int(g.glossy_mask.sum()) < g.width * g.height
    assert (ref.radiance[~g.glossy_mask] == 0).all() and (ref.variance[~g.glossy_mask] == 0).all()


@pytest.mark.slow       # reference renders (9 s each): `make test-all` (CI) runs it
@pytest.mark.parametrize("direct_samples", [1, 4])
def test_gbuffer_direct_matches_reference_l_direct(mi, direct_samples):
    """Same definition, two code paths: the GBuffer's `direct` at a pixel and the reference
    integrator's L_direct for the camera ray through that pixel centre (averaging more
    `direct` calls too: the same expectation, less noise)."""
    from ssct_drjit.reference.integrator import SSCTGlossyIntegrator
    loaded = load_scene("spheres")
    g = render_gbuffer(loaded, 24, 24, direct_spp=512, albedo_spp=1, seed=11)
    pixels = np.flatnonzero(g.surface_mask.ravel())
    spp = 512
    props = mi.Properties()
    props["direct_samples"] = direct_samples
    integ = SSCTGlossyIntegrator(props)
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(17, len(pixels) * spp)
    ray = pixel_centre_rays(g.camera, pixels, spp)
    L, _, _ = integ.l_direct(loaded.scene, sampler, ray)
    L = np.stack([np.array(L[i]) for i in range(3)], -1).reshape(len(pixels), spp, 3)
    ours = L.mean(1)
    err = ours - g.direct.reshape(-1, 3)[pixels]
    se = L.std(1) / np.sqrt(spp) * np.sqrt(1 + direct_samples)   # the GBuffer: direct_samples x our variance
    z = err[se > 1e-9] / se[se > 1e-9]
    assert np.abs(z).max() < sidak_t(z.size, dof=spp - 1), np.abs(z).max()
    assert abs(err.mean()) < 0.01 * g.direct[g.surface_mask].mean()


@pytest.mark.slow       # reference renders (11 s): `make test-all` (CI) runs it
def test_cli_reference_writes_files_and_uses_the_cache(tmp_path):
    import json
    import os
    import subprocess
    import sys
    from ssct_drjit.base.exr import read_exr
    env = {**os.environ, "SSCT_CACHE_DIR": str(tmp_path / "cache"), "CI": "1"}
    cmd = [sys.executable, "-m", "ssct_drjit.cli", "reference", "spheres", "--res", "16x12",
           "--spp-max", "256", "--spp-batch", "32", "--full-spp", "4", "-o", "ref"]
    first = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    assert first.stdout.startswith("rendered")
    ch, header = read_exr(tmp_path / "ref" / "reference.exr")
    assert {"R", "G", "B", "variance.R", "variance.G", "variance.B", "onscreen", "glossy"} <= set(ch)
    info = json.loads((tmp_path / "ref" / "reference.json").read_text())
    assert {"spp", "seed", "render_s", "mitsuba", "noise_level"} <= set(info)
    assert (tmp_path / "ref" / "full.exr").is_file()
    second = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert second.returncode == 0 and second.stdout.startswith("cached"), second.stdout
    bad = subprocess.run(cmd[:-2] + ["--spp-max", "8", "-o", "ref2"], cwd=tmp_path, env=env,
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "--spp-max" in bad.stderr and not (tmp_path / "ref2").exists()


def test_moments_match_numpy_with_repeats_in_any_order():
    rng = np.random.default_rng(0)
    idx = rng.permutation(np.repeat(np.arange(5), [2, 3, 7, 2, 4]))
    x = rng.normal(1e4, 1.0, (len(idx), 3))            # a large mean: no cancellation
    m = _Moments(5)
    m.add(idx[:12][np.argsort(idx[:12], kind="stable")], x[:12][np.argsort(idx[:12], kind="stable")])
    m.add(idx[12:], x[12:])
    for i in range(5):
        xi = x[idx == i]
        assert m.count[i] == len(xi)
        assert np.allclose(m.mean()[i], xi.mean(0), rtol=0, atol=1e-9)
        assert np.allclose(m.batch_variance()[i], xi.var(0, ddof=1), rtol=1e-6)
        assert np.allclose(m.variance_of_mean()[i], xi.var(0, ddof=1) / len(xi), rtol=1e-6)


def test_neighbour_mean_leaves_the_pixel_out():
    H, W = 3, 4
    pixels = np.array([0, 1, 5, 11])                    # (0,0) (0,1) (1,1) (2,3): the last alone
    v = np.array([1.0, 2.0, 4.0, 100.0])
    out = _neighbour_mean(v, pixels, H, W)
    assert np.allclose(out[:3], [(2 + 4) / 2, (1 + 4) / 2, (1 + 2) / 2])
    assert out[3] == pytest.approx(v.mean())            # no glossy neighbour: the image's mean


def test_plan_batches_goes_where_the_variance_is():
    """n_i proportional to sigma_i: a pixel with 100x the variance wants 10x the batches; a
    round at most doubles a pixel, respects the cap, and fills a launch by marginal gain."""
    n = 1000
    var = np.ones(n)
    var[:10] = 100.0                                  # sigma 10 on 10 pixels, 1 elsewhere
    sigma_sum = np.sqrt(var).sum()
    four = np.full(n, 4.0)
    # c = sigma_sum / target = 4: the noisy pixels want 40 batches, the rest the 4 they have
    add = plan_batches(four, var, sigma_sum / 4, max_batches=64, min_launch=0)
    assert (add[:10] == 4).all() and (add[10:] == 0).all()        # doubling: 4 of the 36
    add = plan_batches(np.full(n, 40.0), var, sigma_sum / 8, max_batches=1000, min_launch=0)
    assert (add[:10] == 40).all() and (add[10:] == 0).all()       # 80 wanted, 40 had
    capped = plan_batches(four, var, 1e-9, max_batches=6, min_launch=0)
    assert (four + capped).max() == 6
    # target already met: the launch is filled with the pixels of largest marginal gain
    fill = plan_batches(four, var, 1e9, max_batches=64, min_launch=10)
    assert fill.sum() == 10 and (fill[:10] == 1).all()
    assert plan_batches(np.full(n, 64.0), var, 1e-9, max_batches=64).sum() == 0


@pytest.mark.slow       # reference renders / Dask infrastructure: `make test-all` (CI) runs it
def test_adaptive_reference_is_honest_and_concentrates_samples(mi):
    """veach-plates (small bright emitters: most of the noise in few pixels) at a 5% target:
    two adaptive references of different seeds, and the estimator before adaptive allocation,
    low-discrepancy batches and extra emitter samples (uniform, independent, one emitter
    sample). The differences in units of their stated standard errors must look like N(0,1)
    (their spread, and their mean over the image), and the same test must see a 25% bias; the
    adaptive run must spend more samples where the uniform one shows more spread."""
    loaded = load_scene("veach-plates", roughness=0.1)
    g = render_gbuffer(loaded, 48, 32, direct_spp=1, albedo_spp=1)
    m = g.glossy_mask

    def ref(seed, **kw):
        return render_reference(loaded, g, ReferenceParams(**{
            "target_rel_error": 0.05, "spp_max": 4096, "spp_batch": 16, "full_spp": 0,
            "seed": seed, **kw}))

    a, b = ref(1), ref(2)
    u = ref(3, adaptive=False, sampler="independent", direct_samples=1, spp_max=512,
            target_rel_error=1e-9)
    assert a.info["converged"] and a.info["sampler"] == "ldsampler"

    def zscores(x, y, field="radiance", scale=1.0):
        vfield = {"radiance": "variance", "screen": "screen_variance"}[field]
        var = scale ** 2 * getattr(x, vfield)[m] + getattr(y, vfield)[m]
        d = scale * getattr(x, field)[m] - getattr(y, field)[m]
        ok = var > 0
        return d[ok] / np.sqrt(var[ok])

    for x, y in ((a, b), (a, u)):
        for field in ("radiance", "screen"):
            z = zscores(x, y, field)
            assert z.size > 300
            assert 0.55 < np.median(np.abs(z)) < 0.8, (field, np.median(np.abs(z)))   # N(0,1): 0.674
            zp = z.reshape(-1, 3).mean(1)          # a pixel's channels are correlated: one per pixel
            assert abs(zp.mean()) < 4 * zp.std() / np.sqrt(zp.size), (field, zp.mean())
    z_bias = zscores(a, b, scale=1.25).reshape(-1, 3).mean(1)
    assert abs(z_bias.mean()) > 4 * z_bias.std() / np.sqrt(z_bias.size), "cannot see a 25% bias"
    spp, sigma = a.spp[m], np.sqrt(u.variance[m].mean(1))
    assert spp.max() >= 4 * spp.min() and spp.min() >= 4 * 16        # never below min_batches
    top = sigma >= np.quantile(sigma, 0.9)
    assert spp[top].mean() > 2 * spp[~top].mean(), (spp[top].mean(), spp[~top].mean())
