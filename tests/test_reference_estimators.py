"""The reference's two estimators of the direct light at a glossy ray's hit have one expectation:
'split' (every emitter sampled, the default) against 'direct' (Mitsuba's `direct`, one emitter
chosen at random) drawn with independent samples, per 8x8 tile and over the image, on scenes
with area, sphere, directional, point, constant-sky and sunsky emitters (render_check.reference_z,
Sidak over the tiles at alpha 1e-3). A planted error (no MIS weight on the BSDF sample) fails
the same test. 'direct' is compared with independent samples: with the low-discrepancy sampler
it read 2% high on veach-plates at alpha 0.5 (6.94 +- 0.017 against 6.80 +- 0.012 summed over
64x48, 5 seeds; bench/results/reference_cost.md)."""
from __future__ import annotations

import pytest

from ssct_drjit.ci import render_check as rc

RES = (32, 24)
CASES = [("spheres", 0.3), ("veach-plates", 0.5), ("cbox-glossy", 0.2), ("occluders", 0.2),
         ("window", 0.2), ("outdoor", 0.2)]


def _reference(loaded, g, estimator, sampler, seed, spp=2048):
    from ssct_drjit.reference import ReferenceParams
    from ssct_drjit.reference.render import render_reference
    p = ReferenceParams(target_rel_error=1e-9, spp_max=spp, spp_batch=64, min_batches=2, adaptive=False,
                        full_spp=0, estimator=estimator, sampler=sampler, seed=seed,
                        direct_samples=2 if estimator == "direct" else 1)
    return render_reference(loaded, g, p)


def _frame(scene, alpha):
    from ssct_drjit.gbuffer import render_gbuffer
    from ssct_drjit.scenes import load_scene
    loaded = load_scene(scene, {}, alpha)
    return loaded, render_gbuffer(loaded, *RES, direct_spp=1, albedo_spp=8)


@pytest.mark.slow       # 12 references of 2048 spp at 32x24 (about 1 min): `make test-all` (CI) runs it
@pytest.mark.parametrize("scene, alpha", CASES)
def test_split_has_the_expectation_of_mitsubas_direct(mi, scene, alpha):
    loaded, g = _frame(scene, alpha)
    split = _reference(loaded, g, "split", "ldsampler", seed=1)
    direct = _reference(loaded, g, "direct", "independent", seed=2)
    z = rc.reference_z(split, direct)
    limit = rc.reference_limit(3 * z["n_tiles"] + 3)
    assert z["n_tiles"] >= 4, z
    assert z["image"] <= limit and z["tiles"] <= limit, f"{scene}: {z}, limit {limit:.2f}"
    assert split.info["noise_level"] <= direct.info["noise_level"] * 1.05, (split.info, direct.info)


@pytest.mark.slow
def test_a_planted_mis_error_fails(mi, monkeypatch):
    """Both strategies at full weight (the balance heuristic replaced by 1) count the light that
    the BSDF sample reaches twice: the same z-test must fail."""
    from ssct_drjit.reference import integrator as integ
    loaded, g = _frame("cbox-glossy", 0.2)
    direct = _reference(loaded, g, "direct", "independent", seed=2)
    monkeypatch.setattr(integ, "balance", lambda p, q: 1.0)
    wrong = _reference(loaded, g, "split", "ldsampler", seed=1)
    z = rc.reference_z(wrong, direct)
    limit = rc.reference_limit(3 * z["n_tiles"] + 3)
    assert max(z["image"], z["tiles"]) > limit, f"no MIS weights passes: {z}"
