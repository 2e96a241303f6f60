"""The seeds floor of a path (issue 38 item 4, `paths.reference_seeds`): no two references of a
path share a seed, and on a near-static path the reference's own change is its floor."""
import numpy as np
import pytest

from ssct_drjit.paths import reference_seeds


def test_every_reference_of_a_path_has_its_own_seed():
    """Frame 0 keeps the path's seed and the next; no seed repeats along the path."""
    assert reference_seeds(7, 0) == (7, 8)
    seeds = [s for k in range(64) for s in reference_seeds(7, k)]
    assert len(set(seeds)) == len(seeds)


@pytest.mark.slow
def test_near_static_path_scores_its_floor():
    """spheres, drift 0.01 px x 6 frames at 64x48 (the issue's path), glossy pixels: the
    reference's change over the seeds floor is 1 +- 0.1 (path mean; each pair 1 +- 0.2), and the
    floor is the references' uncorrelated noise (one seed for every frame gave 0.004x of it and
    ratios 1.2-1.4)."""
    from ssct_drjit import use_variant
    use_variant()
    from ssct_drjit.paths import PathParams, PathSpec, prepare_path
    from ssct_drjit.pipeline import RUN_REFERENCE, FrameSpec
    from ssct_drjit.measure.temporal import temporal_score, warp
    p = prepare_path(PathSpec(FrameSpec("spheres", res=(64, 48), reference=RUN_REFERENCE),
                              PathParams("drift", 6, 0.01)))
    ratios, to_var = [], []
    for k in range(1, 6):
        fr, pr, rp = p.frames[k], p.frames[k - 1], p.reprojections[k]
        R, Rp = fr.reference.radiance, pr.reference.radiance
        t = temporal_score(R, Rp, R, Rp, fr.reference.variance, pr.reference.variance, rp, fr.masks["glossy"])
        floor = p.seeds_floor(k, "glossy", R - warp(Rp, rp))[0]
        ratios.append(t.ref_change / floor)
        to_var.append(floor / t.floor)
    ratios, to_var = np.array(ratios), np.array(to_var)
    assert abs(ratios.mean() - 1.0) <= 0.1 and np.all(np.abs(ratios - 1.0) <= 0.2), ratios
    assert np.all((to_var > 0.8) & (to_var < 1.25)), to_var
