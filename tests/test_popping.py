"""A moving edge in a glossy floor (issue 27's popping target): the reflection of a colour edge
that slides across the wall, 0.42 px a frame, box-filtered (anti-aliased) so that the true
reflection moves smoothly. The known-smooth reference is the mean of SSSR with 4 x 64 rays a
pixel, the same rays every frame, so its noise stands still and its change is the true change;
a second one with other seeds measures that floor (the temporal error of one against the
other, as issue 27 asks). MIP's change departs from the true change by far more than that
floor in every frame pair, the Gaussian stack's by less than MIP's (bench/temporal_edge.py
measures the same at more frames and seeds)."""
from dataclasses import replace

import numpy as np
import pytest

import synthetic
from ssct_drjit.measure.temporal import reproject, temporal_score
from ssct_drjit.trace import TraceParams, trace

pytestmark = pytest.mark.slow   # statistics over 8 x 12 SSSR frames of 64 rays (20 s): `make test-all` (CI) runs them
W, H, FRAMES = 64, 48, 12


@pytest.fixture(scope="module")
def sequences(mi):
    frames = [synthetic.moving_edge(W, H, e, 0.1) for e in np.linspace(-0.15, 0.15, FRAMES)]
    sssr = TraceParams(method="sssr", rays=64, edge_fade=0.0)

    def smooth(seeds):
        runs = [[trace(g, replace(sssr, ray_seed=s)).reflection.astype(np.float64) for s in seeds] for g in frames]
        return [np.mean(r, axis=0) for r in runs], [np.var(r, axis=0, ddof=1) / len(r) for r in runs]
    ref_a, var_a = smooth(range(4))
    ref_b, var_b = smooth(range(4, 8))
    seqs = {"reference B": ref_b,
            "mip": [trace(g, TraceParams(edge_fade=0.0)).reflection.astype(np.float64) for g in frames],
            "gaussian": [trace(g, TraceParams(filter="gaussian", edge_fade=0.0)).reflection.astype(np.float64)
                         for g in frames]}
    g = frames[0]
    floor = g.normal[..., 2] >= 0
    rp = reproject(g.depth, g.camera, g.depth, g.camera)       # the camera is still: the identity
    out = {}
    for name, s in seqs.items():
        # the floor column: what the two references' per-pixel variance would put into an
        # uncorrelated change (`temporal_score`), the still noise
        scores = [temporal_score(s[k], s[k - 1], ref_a[k], ref_a[k - 1], var_a[k] + var_b[k],
                                 var_a[k - 1] + var_b[k - 1], rp, floor) for k in range(1, FRAMES)]
        out[name] = (np.array([x.error for x in scores]), np.array([x.floor for x in scores]))
    return out


def test_the_smooth_reference_changes_as_the_other_one_does(sequences):
    """Its noise stands still: the temporal error of B against A is under 2% of what the same
    noise would give drawn afresh each frame."""
    err, still_noise = sequences["reference B"]
    assert err.max() < 0.02 * still_noise.min()


def test_mip_changes_unlike_the_true_reflection_far_beyond_the_floor(sequences):
    err, _ = sequences["mip"]
    floor, _ = sequences["reference B"]
    assert (err > 10 * floor).all()                         # every frame pair, not an average


def test_the_gaussian_stack_changes_closer_to_the_truth_than_mip(sequences):
    assert sequences["gaussian"][0].mean() < 0.9 * sequences["mip"][0].mean()
