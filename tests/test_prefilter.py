"""Tests of the `prefilter` stage: MIP pyramid and Gaussian stack, Dr.Jit lookup vs numpy."""
import math

import numpy as np
import pytest

import ssct_drjit
from ssct_drjit import SSCTError

mi = ssct_drjit.use_variant()

import drjit as dr  # noqa: E402

from ssct_drjit import prefilter as pf  # noqa: E402
from ssct_drjit.numpy_tracer import NpPrefiltered, np_footprint_level  # noqa: E402

METHODS = list(pf.PREFILTERS)


def random_arrays(h, w, seed=0, sky=True):
    rng = np.random.default_rng(seed)
    depth = rng.uniform(1.0, 10.0, (h, w)).astype(np.float32)
    if sky:
        depth[: max(1, h // 3), : max(1, w // 2)] = np.inf
    n = rng.normal(size=(h, w, 3))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return {"depth": depth, "normal": n.astype(np.float32),
            "direct": rng.uniform(0, 2, (h, w, 3)).astype(np.float32)}


@pytest.mark.parametrize("method", METHODS)
def test_constant_image_stays_constant(method):
    h, w = 16, 12
    arrays = {"depth": np.full((h, w), 3.5, np.float32),
              "normal": np.tile(np.float32([0, 0, -1]), (h, w, 1)),
              "direct": np.tile(np.float32([0.25, 0.5, 1.0]), (h, w, 1))}
    p = pf.build_prefilter(arrays, method)
    assert p.levels == pf.max_levels(h, w) == 5
    for k in range(p.levels):
        np.testing.assert_allclose(p.host["direct"][k], np.tile([0.25, 0.5, 1.0], p.sizes[k] + (1,)), rtol=1e-6)
        np.testing.assert_allclose(p.host["depth"][k][..., 0], 3.5, rtol=1e-6)   # premultiplied
        np.testing.assert_allclose(p.host["depth"][k][..., 1], 1.0, rtol=1e-6)   # coverage
    rng = np.random.default_rng(1)
    u, v = rng.uniform(-2, w + 2, 200), rng.uniform(-2, h + 2, 200)
    lod = rng.uniform(-1, p.levels + 1, 200)
    z = np.array(pf.sample(p, "depth", mi.Float(u), mi.Float(v), mi.Float(lod)))
    np.testing.assert_allclose(z, 3.5, rtol=1e-6)


@pytest.mark.parametrize("shape", [(16, 16), (32, 8), (8, 64)])
def test_mip_mean_is_preserved_for_power_of_two_sizes(shape):
    arrays = random_arrays(*shape, sky=False)
    p = pf.build_prefilter(arrays, "mip")
    assert p.sizes[-1] == (1, 1)
    mean = arrays["direct"].astype(np.float64).mean(axis=(0, 1))
    for k in range(p.levels):
        np.testing.assert_allclose(p.host["direct"][k].mean(axis=(0, 1)), mean, rtol=1e-5)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("shape", [(5, 3), (1, 7), (1, 1), (3, 5), (7, 1)])
def test_odd_sizes_build(method, shape):
    arrays = random_arrays(*shape, seed=2)
    p = pf.build_prefilter(arrays, method)
    assert p.levels == pf.max_levels(*shape)
    if method == "mip":
        h, w = shape
        for k, (hk, wk) in enumerate(p.sizes):
            assert (hk, wk) == (h, w)
            h, w = (h + 1) // 2, (w + 1) // 2
        assert p.sizes[-1] == (1, 1)
    else:
        assert all(s == shape for s in p.sizes)
    for name in arrays:
        for lv in p.host[name]:
            assert np.isfinite(lv).all()
    z = np.array(pf.sample(p, "depth", mi.Float([0.5]), mi.Float([0.5]), mi.Float([0.0])))
    assert not np.isnan(z).any()


def test_odd_mip_averages_valid_texels():
    a = np.arange(15, dtype=np.float32).reshape(5, 3)
    p = pf.build_prefilter({"direct": np.repeat(a[..., None], 3, -1)}, "mip", channels=("direct",))
    l1 = p.host["direct"][1][..., 0]
    assert l1.shape == (3, 2)
    assert l1[0, 0] == pytest.approx((0 + 1 + 3 + 4) / 4)
    assert l1[0, 1] == pytest.approx((2 + 5) / 2)          # odd column: 2 valid texels
    assert l1[2, 0] == pytest.approx((12 + 13) / 2)        # odd row
    assert l1[2, 1] == pytest.approx(14.0)                 # corner: 1 valid texel


@pytest.mark.parametrize("method", METHODS)
def test_sky_depth_never_nan(method):
    arrays = random_arrays(16, 16, seed=3)
    arrays["depth"][8:, 8:] = np.nan          # sanitised to sky
    arrays["depth"][0, 15] = -2.0             # sanitised to sky
    arrays["direct"][3, 3] = np.nan           # sanitised to 0
    p = pf.build_prefilter(arrays, method)
    rng = np.random.default_rng(4)
    u, v, lod = rng.uniform(0, 16, 500), rng.uniform(0, 16, 500), rng.uniform(0, p.levels, 500)
    z = np.array(pf.sample(p, "depth", mi.Float(u), mi.Float(v), mi.Float(lod)))
    c = np.array(pf.sample(p, "direct", mi.Float(u), mi.Float(v), mi.Float(lod)))
    assert not np.isnan(z).any() and np.isfinite(c).all()
    assert (z[np.isfinite(z)] > 0).all()
    # deep inside the sky quadrant at level 0 -> sky; a surface pixel -> its depth
    z = np.array(pf.sample(p, "depth", mi.Float([12.5, 10.5]), mi.Float([12.5, 2.5]), mi.Float([0.0, 0.0])))
    assert np.isinf(z[0]) and z[1] == pytest.approx(arrays["depth"][2, 10], rel=1e-6)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("shape", [(16, 16), (13, 9)])
def test_drjit_trilinear_matches_numpy(method, shape):
    h, w = shape
    arrays = random_arrays(h, w, seed=5)
    p = pf.build_prefilter(arrays, method)
    ref = NpPrefiltered(arrays, method, None)
    assert ref.levels == p.levels
    rng = np.random.default_rng(6)
    n = 2000
    u = rng.uniform(-1, w + 1, n).astype(np.float32)
    v = rng.uniform(-1, h + 1, n).astype(np.float32)
    lod = rng.uniform(-0.5, p.levels + 0.5, n).astype(np.float32)
    lod[:100] = np.round(lod[:100])                  # exact integer levels too
    for name in ("depth", "normal", "direct"):
        got = np.array(pf.sample(p, name, mi.Float(u), mi.Float(v), mi.Float(lod)))
        want = ref.sample(name, u, v, lod)
        if name == "depth":
            assert (np.isinf(got) == np.isinf(want)).all()
            fin = np.isfinite(want)
            np.testing.assert_allclose(got[fin], want[fin], rtol=1e-5, atol=1e-5)
        else:
            np.testing.assert_allclose(got.T, want, rtol=1e-5, atol=1e-5)


def test_gaussian_sigmas_match_bilinear_mip_variance():
    """Slice k's blur has std 2^(k-1) px (= std of a bilinear-sampled MIP level k)."""
    n = 129
    delta = np.zeros((n, n, 1))
    delta[n // 2, n // 2] = 1.0
    levels = pf.build_gaussian(delta, 5)
    x = np.arange(n) - n // 2
    for k in range(1, 5):
        prof = levels[k][:, :, 0].sum(axis=0)
        assert prof.sum() == pytest.approx(1.0)
        assert math.sqrt((prof * x ** 2).sum()) == pytest.approx(pf.gaussian_sigma(k), rel=0.02)
        assert pf.gaussian_sigma(k) == 2 ** (k - 1)
        # box 2^k (x) tent of half-width 2^k: variance 4^k/12 + 4^k/6
        assert math.sqrt(4 ** k / 12 + 4 ** k / 6) == pytest.approx(pf.gaussian_sigma(k))


def test_footprint_level_rule():
    r = np.array([0.0, 0.25, 0.5, 1.0, 2.0, 3.0, 1e6], np.float32)
    got = np.array(pf.footprint_level(mi.Float(r), 6))
    np.testing.assert_allclose(got, [0, 0, 0, 1, 2, math.log2(6), 5], rtol=1e-6)
    np.testing.assert_allclose(np_footprint_level(r, 6), got, rtol=1e-6)


def test_levels_requested_are_the_only_ones_built():
    arrays = random_arrays(32, 32)
    for method in METHODS:
        p = pf.build_prefilter(arrays, method, levels=3)
        assert p.levels == 3 and len(p.host["direct"]) == 3
        assert pf.build_prefilter(arrays, method, levels=99).levels == pf.max_levels(32, 32) == 6
    # lookups beyond the last level clamp to it
    p = pf.build_prefilter(arrays, "mip", levels=2)
    a = np.array(pf.sample(p, "direct", mi.Float([7.3]), mi.Float([9.1]), mi.Float([1.0])))
    b = np.array(pf.sample(p, "direct", mi.Float([7.3]), mi.Float([9.1]), mi.Float([5.0])))
    np.testing.assert_array_equal(a, b)


def test_bad_arguments_raise_ssct_error():
    arrays = random_arrays(4, 4)
    with pytest.raises(SSCTError, match="filter"):
        pf.build_prefilter(arrays, "bilateral")
    with pytest.raises(SSCTError, match="levels"):
        pf.build_prefilter(arrays, "mip", levels=0)
    with pytest.raises(SSCTError, match="channels"):
        pf.build_prefilter({"depth": arrays["depth"]}, "mip")
