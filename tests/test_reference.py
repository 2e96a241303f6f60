"""Glossy references: the right quantity (furnace, direct agreement), converged, cached."""
import time

import numpy as np
import pytest
from scipy import stats

from ssct_drjit.gbuffer import render_gbuffer
from ssct_drjit.gbuffer import pixel_centre_rays
from ssct_drjit.reference import ReferenceParams, get_reference, render_reference
from ssct_drjit.scenes import BUILTIN, load_scene


def sidak_t(n_tests, dof, alpha=0.01):
    """Two-sided critical |t| for n_tests tests at family-wise significance alpha (Sidak)."""
    per_test = 1 - (1 - alpha) ** (1 / max(n_tests, 1))
    return stats.t.ppf(1 - per_test / 2, dof)


@pytest.mark.slow       # reference renders / Dask infrastructure: `make test-all` (CI) runs it
@pytest.mark.parametrize("name", list(BUILTIN))
def test_furnace_equals_glossy_albedo(mi, name):
    """L_direct := 1 turns the reference into the lobe's directional albedo, which the GBuffer
    computes on its own code path (the ssct_gbuffer integrator)."""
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

    def ref(spp, seed):
        return render_reference(loaded, g, ReferenceParams(
            spp_batch=spp // 8, min_batches=8, spp_max=spp, target_rel_error=1e-9,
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


def test_only_glossy_pixels_get_samples(mi):
    loaded = load_scene("spheres")
    g = render_gbuffer(loaded, 24, 24, direct_spp=1, albedo_spp=4)
    ref = render_reference(loaded, g, ReferenceParams(spp_batch=8, spp_max=32, full_spp=0))
    assert ref.info["glossy_pixels"] == int(g.glossy_mask.sum()) < g.width * g.height
    assert (ref.radiance[~g.glossy_mask] == 0).all() and (ref.variance[~g.glossy_mask] == 0).all()


def test_gbuffer_direct_matches_reference_l_direct(mi):
    """Same definition, two code paths: the GBuffer's `direct` at a pixel and the reference
    integrator's L_direct for the camera ray through that pixel centre."""
    from ssct_drjit.integrators import SSCTGlossyIntegrator
    loaded = load_scene("spheres")
    g = render_gbuffer(loaded, 24, 24, direct_spp=512, albedo_spp=1, seed=11)
    pixels = np.flatnonzero(g.surface_mask.ravel())
    spp = 512
    integ = SSCTGlossyIntegrator(mi.Properties())
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(17, len(pixels) * spp)
    ray = pixel_centre_rays(g.camera, pixels, spp)
    L, _, _ = integ.l_direct(loaded.scene, sampler, ray)
    L = np.stack([np.array(L[i]) for i in range(3)], -1).reshape(len(pixels), spp, 3)
    ours = L.mean(1)
    err = ours - g.direct.reshape(-1, 3)[pixels]
    se = L.std(1) / np.sqrt(spp) * np.sqrt(2)   # both estimates carry the same noise
    z = err[se > 1e-9] / se[se > 1e-9]
    assert np.abs(z).max() < sidak_t(z.size, dof=spp - 1), np.abs(z).max()
    assert abs(err.mean()) < 0.01 * g.direct[g.surface_mask].mean()


def test_cli_reference_writes_files_and_uses_the_cache(tmp_path):
    import json
    import os
    import subprocess
    import sys
    from ssct_drjit.exr import read_exr
    env = {**os.environ, "SSCT_CACHE_DIR": str(tmp_path / "cache"), "CI": "1"}
    cmd = [sys.executable, "-m", "ssct_drjit.cli", "reference", "spheres", "--res", "16x12",
           "--spp-max", "256", "--spp-batch", "32", "--full-spp", "4", "-o", "ref"]
    first = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    assert first.stdout.startswith("rendered")
    ch, header = read_exr(tmp_path / "ref" / "reference.exr")
    assert {"R", "G", "B", "variance.R", "variance.G", "variance.B", "onscreen", "glossy"} <= set(ch)
    info = json.loads((tmp_path / "ref" / "reference.json").read_text())
    assert {"spp", "seed", "render_s", "mitsuba", "mean_rel_std_error"} <= set(info)
    assert (tmp_path / "ref" / "full.exr").is_file()
    second = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert second.returncode == 0 and second.stdout.startswith("cached"), second.stdout
    bad = subprocess.run(cmd[:-2] + ["--spp-max", "8", "-o", "ref2"], cwd=tmp_path, env=env,
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "--spp-max" in bad.stderr and not (tmp_path / "ref2").exists()
