"""Tests of the `prefilter` stage: MIP pyramid and Gaussian stack, Dr.Jit lookup vs numpy."""
import math

import numpy as np
import pytest

import ssct_drjit
from ssct_drjit import SSCTError

mi = ssct_drjit.use_variant()

import drjit as dr  # noqa: E402

from ssct_drjit import prefilter as pf  # noqa: E402
from ssct_drjit.base.jit_types import jit_types  # noqa: E402
from ssct_drjit.testing import numpy_prefilter as hp  # noqa: E402
from ssct_drjit.testing import numpy_twin_prefilter as twin  # noqa: E402
from ssct_drjit.testing.numpy_twin_prefilter import NpPrefiltered, np_footprint_level, np_gaussian  # noqa: E402

FILTERS = list(pf.PREFILTERS)


def random_arrays(h, w, seed=0, sky=True):
    rng = np.random.default_rng(seed)
    depth = rng.uniform(1.0, 10.0, (h, w)).astype(np.float32)
    if sky:
        depth[: max(1, h // 3), : max(1, w // 2)] = np.inf
    n = rng.normal(size=(h, w, 3))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return {"depth": depth, "normal": n.astype(np.float32),
            "direct": rng.uniform(0, 2, (h, w, 3)).astype(np.float32)}


@pytest.mark.parametrize("method", FILTERS)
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


@pytest.mark.parametrize("method", FILTERS)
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
    elif method == "gaussian":
        assert all(s == shape for s in p.sizes)
    else:                       # the pyramid: full size to slice 2, then MIP level k - 2's
        mip = pf.level_sizes(pf.mip_texel_size, *shape, p.levels)
        assert p.sizes == tuple(shape if k < 3 else mip[k - 2] for k in range(p.levels))
        assert p.texel_sizes == tuple(1.0 if k < 3 else 2.0 ** (k - 2) for k in range(p.levels))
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


@pytest.mark.parametrize("method", FILTERS)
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


@pytest.mark.parametrize("method", FILTERS)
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
    levels = hp.build_gaussian(delta, 5)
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
    for method in FILTERS:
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


# --------------------------------------------------------------------------- device build


def _host_levels(pref, name):
    return [np.asarray(x, np.float64) for x in pref.host[name]]


def _rel_diff(a, b):
    return max(np.abs(x - y).max() / max(np.abs(y).max(), 1e-30) for x, y in zip(a, b))


@pytest.mark.parametrize("precision, tol", [("float32", 2e-7), ("float64", 1e-14)])
@pytest.mark.parametrize("shape", [(37, 23), (23, 37), (1, 1), (1, 19), (19, 1)])
def test_device_mip_equals_host_mip(shape, precision, tol):
    arrays = random_arrays(*shape, seed=11)
    dev = pf.build_prefilter(arrays, "mip", precision=precision)
    host = hp.build_prefilter_host(arrays, "mip", precision=precision)
    assert dev.sizes == host.sizes and dev.offsets == host.offsets and dev.levels == host.levels
    assert dev.components == host.components == {"depth": 2, "normal": 3, "direct": 3}
    for name in arrays:
        assert dev.host[name][0].dtype == np.dtype(precision)
        assert _rel_diff(_host_levels(dev, name), _host_levels(host, name)) <= tol
        # the atlas itself (what `sample` reads), level after level
        np.testing.assert_allclose(np.array(dev.atlas[name]), np.array(host.atlas[name]), rtol=tol, atol=0)


@pytest.mark.parametrize("method", FILTERS)
@pytest.mark.parametrize("precision, tol", [("float32", 5e-7), ("float64", 1e-12)])
@pytest.mark.parametrize("shape", [(37, 23), (23, 37), (1, 1), (1, 19), (19, 1), (40, 64)])
def test_device_build_equals_its_host_twin(shape, precision, tol, method):
    """The device levels are the host float64 twin's (the Gaussian: build_gaussian_cascade)."""
    arrays = random_arrays(*shape, seed=12)
    dev = pf.build_prefilter(arrays, method, precision=precision)
    assert dev.sizes == pf.level_sizes(pf.PREFILTERS[method].texel_size, *shape, dev.levels)
    if method == "gaussian":
        assert hp.HOST_BUILDS[method].twin is hp.build_gaussian_cascade
        assert dev.sizes == (shape,) * dev.levels
        assert dev.offsets == tuple(k * shape[0] * shape[1] for k in range(dev.levels))
    for name, a in arrays.items():
        want = hp.HOST_BUILDS[method].twin(hp.planes(name, a), dev.levels)
        # the Gaussians compute in the atlas precision: ~1 ulp per pass, 2 passes per slice
        t = tol * 4 if (method != "mip" and precision == "float32") else tol
        assert _rel_diff(_host_levels(dev, name), want) <= t


def test_numpy_twin_gaussian_is_the_same_cascade():
    rng = np.random.default_rng(13)
    for shape in [(23, 37, 2), (1, 9, 3), (9, 1, 1), (30, 41, 1)]:
        x = rng.uniform(0, 1, shape)
        n = pf.max_levels(*shape[:2])
        assert _rel_diff(np_gaussian(x, n), hp.build_gaussian_cascade(x, n)) < 1e-13
    for v, r in [(1.0, pf.GAUSS_TAPS_FIRST), (3.0, pf.GAUSS_TAPS)]:
        np.testing.assert_allclose(twin._np_gauss_weights(v, r), pf.discrete_gaussian(v, r),
                                   rtol=1e-10, atol=1e-15)


@pytest.mark.parametrize("variance, radius", [(1.0, 3), (3.0, 5), (0.25, 2), (3.0, 3), (10.0, 12)])
def test_discrete_gaussian_has_the_requested_variance(variance, radius):
    w = pf.discrete_gaussian(variance, radius)
    j = np.arange(-radius, radius + 1)
    assert w.size == 2 * radius + 1 and (w > 0).all() and np.allclose(w, w[::-1], rtol=0, atol=1e-15)
    assert w.sum() == pytest.approx(1.0, rel=1e-14)
    assert (w * j * j).sum() == pytest.approx(variance, rel=1e-12)


def test_cascade_variances_add_up_to_sigma_k_squared():
    """Slice k's variance is slice k-1's plus the step's: 4^(k-1) exactly (1 for k = 1)."""
    total = 0.0
    for k in range(1, 12):
        w, spacing = pf.cascade_step(k)
        j = np.arange(w.size) - (w.size - 1) // 2
        total += float((w * (j * spacing) ** 2).sum())
        assert total == pytest.approx(pf.gaussian_sigma(k) ** 2, rel=1e-12)


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_device_gaussian_slice_variance_is_sigma_squared(precision):
    """An impulse far from the edges: slice k's kernel has variance sigma_k^2 along x and y,
    zero mean and unit mass (the device cascade, not the host twin)."""
    n = 385
    rows = np.zeros((1, n), np.float32)
    rows[0, n // 2] = 1.0
    tol = 1e-6 if precision == "float32" else 1e-12
    x = np.arange(n) - n // 2
    for img in (rows, rows.T.copy()):                      # 1 x n: along x; n x 1: along y
        p = pf.build_prefilter({"direct": np.repeat(img[..., None], 3, -1)}, "gaussian", levels=7,
                               channels=("direct",), precision=precision)
        for k in range(1, 7):
            assert pf.cascade_support(k) < n // 2                 # the support stays inside
            prof = np.asarray(p.host["direct"][k][..., 0], np.float64).ravel()
            assert prof.sum() == pytest.approx(1.0, rel=tol, abs=tol)
            assert (prof * x).sum() == pytest.approx(0.0, abs=tol * 100)
            assert (prof * x * x).sum() == pytest.approx(pf.gaussian_sigma(k) ** 2, rel=tol * 10)
    # 2-D: the slice is the outer product of the two 1-D kernels
    m = 97
    delta = np.zeros((m, m), np.float32)
    delta[m // 2, m // 2] = 1
    p = pf.build_prefilter({"direct": np.repeat(delta[..., None], 3, -1)}, "gaussian", levels=4,
                           channels=("direct",), precision=precision)
    for k in range(1, 4):
        s = np.asarray(p.host["direct"][k][..., 0], np.float64)
        np.testing.assert_allclose(s, np.outer(s.sum(1), s.sum(0)), atol=tol)


# The stated difference between the device Gaussian stack and the truncated Gaussian
# (module doc): max abs difference over the signal range, interior texels (>= 3 sigma +
# cascade_support(k) from every edge) and all texels.
BOUND_INTERIOR = {"noise": 0.0015, "coverage": 0.004}     # measured 0.0012 / 0.0031
BOUND_ALL = {"noise": 0.13, "coverage": 0.06}              # measured 0.120 / 0.053 (the border band)


def _bound_images(h=96, w=128, seed=7):
    rng = np.random.default_rng(seed)
    noise = rng.uniform(0, 1, (h, w)).astype(np.float32)
    depth = rng.uniform(1, 10, (h, w)).astype(np.float32)
    depth[:h // 3, :w // 2] = np.inf
    depth[h // 2:h // 2 + h // 5, w // 2 + w // 8:w // 2 + w // 3] = np.inf
    depth[2 * h // 3:, w // 12:w // 12 + 4] = np.inf
    return noise, depth


def _gaussian_errors(levels_of, img):
    """(interior, all) max abs difference / range of slices k >= 1 against build_gaussian."""
    h, w = img.shape
    ref = hp.build_gaussian(img[..., None].astype(np.float64), len(levels_of))
    scale = float(img.max() - img.min())
    inner, full = 0.0, 0.0
    for k in range(1, len(levels_of)):
        e = np.abs(np.asarray(levels_of[k], np.float64).reshape(h, w) - ref[k][..., 0]) / scale
        m = math.ceil(3 * pf.gaussian_sigma(k)) + pf.cascade_support(k)
        if 2 * m < min(h, w):
            inner = max(inner, e[m:-m, m:-m].max())
        full = max(full, e.max())
    return inner, full


def test_device_gaussian_stays_within_the_stated_bound_of_the_truncated_gaussian():
    noise, depth = _bound_images()
    p = pf.build_prefilter({"direct": np.repeat(noise[..., None], 3, -1), "depth": depth}, "gaussian",
                           channels=("direct", "depth"))
    assert p.levels == 8
    cov = np.isfinite(depth).astype(np.float32)
    for name, img, lv in [("noise", noise, [x[..., 0] for x in p.host["direct"]]),
                          ("coverage", cov, [x[..., 1] for x in p.host["depth"]])]:
        inner, full = _gaussian_errors(lv, img)
        assert 1e-4 < inner <= BOUND_INTERIOR[name], (name, inner)
        assert full <= BOUND_ALL[name], (name, full)


@pytest.mark.parametrize("scale", [0.9, 1.1])
def test_the_stated_bound_catches_a_10_percent_variance_error(scale):
    """The interior bound is tight: the same cascade with variance * 0.9 or * 1.1 breaks it."""
    noise, depth = _bound_images()
    cov = np.isfinite(depth).astype(np.float32)
    for name, img in [("noise", noise), ("coverage", cov)]:
        lv = hp.build_gaussian_cascade(img[..., None].astype(np.float64), 8, variance_scale=scale)
        inner, _ = _gaussian_errors([x[..., 0] for x in lv], img)
        assert inner > BOUND_INTERIOR[name] * 1.1, (name, inner)


@pytest.mark.parametrize("method", FILTERS)
@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_device_depth_is_premultiplied_with_coverage(method, precision):
    arrays = random_arrays(21, 30, seed=14)
    arrays["depth"][5:9, 20:] = np.nan
    arrays["depth"][0, 0] = -1.0
    p = pf.build_prefilter(arrays, method, precision=precision)
    d = pf.sanitize_channel("depth", arrays["depth"])
    l0 = p.host["depth"][0]
    np.testing.assert_array_equal(l0[..., 1], np.isfinite(d).astype(np.float32))
    np.testing.assert_array_equal(l0[..., 0], np.where(np.isfinite(d), d, 0).astype(precision))
    for lv in p.host["depth"]:
        pre, cov = lv[..., 0].astype(np.float64), lv[..., 1].astype(np.float64)
        assert np.isfinite(lv).all() and (cov >= -1e-6).all() and (cov <= 1 + 1e-6).all()
        ok = cov > 1e-3
        z = pre[ok] / cov[ok]
        lo, hi = d[np.isfinite(d)].min(), d[np.isfinite(d)].max()
        assert (z >= lo * (1 - 1e-5)).all() and (z <= hi * (1 + 1e-5)).all()
    # all sky: coverage 0 everywhere, every lookup is sky
    sky = pf.build_prefilter({"depth": np.full((8, 8), np.inf, np.float32)}, method, channels=("depth",),
                             precision=precision)
    assert all((lv == 0).all() for lv in sky.host["depth"])
    z = np.array(pf.sample(sky, "depth", [3.0, 7.5], [2.0, 0.5], [0.0, 2.5]))
    assert np.isinf(z).all()


@pytest.mark.parametrize("method", FILTERS)
def test_prefilter_device_takes_flat_planes(method):
    arrays = random_arrays(13, 17, seed=15)
    T = jit_types("float32")
    planes = {"depth": [T.Float(pf.sanitize_channel("depth", arrays["depth"]).ravel())],
              "normal": [T.Float(np.ascontiguousarray(arrays["normal"][..., c]).ravel()) for c in range(3)]}
    p = pf.prefilter_device(planes, 13, 17, method, None)
    q = pf.build_prefilter(arrays, method, channels=("depth", "normal"))
    assert p.channels == ("depth", "normal") and p.levels == q.levels == pf.max_levels(13, 17)
    for name in planes:
        np.testing.assert_array_equal(np.array(p.atlas[name]), np.array(q.atlas[name]))
    assert pf.prefilter_device(planes, 13, 17, method, 2).levels == 2
    with pytest.raises(SSCTError, match="depth takes one plane"):
        pf.prefilter_device({"depth": planes["normal"]}, 13, 17, method, None)
    with pytest.raises(SSCTError, match="expected 17x17"):
        pf.prefilter_device({"normal": planes["normal"]}, 17, 17, method, None)
    with pytest.raises(SSCTError, match="float64"):
        pf.prefilter_device({"normal": planes["normal"]}, 13, 17, method, None, "float64")
    with pytest.raises(SSCTError, match="filter"):
        pf.prefilter_device(planes, 13, 17, "bilateral", None)


def test_host_levels_are_read_back_lazily():
    arrays = random_arrays(16, 12, seed=16)
    p = pf.build_prefilter(arrays, "mip")
    assert p._host_cache == {}                             # building made no host copy
    lv = p.host["direct"][2]
    assert lv.shape == (4, 3, 3) and lv.dtype == np.float32
    assert list(p._host_cache) == ["direct"] and sum(x is not None for x in p._host_cache["direct"]) == 1
    assert p.host["direct"][2] is lv and p.host["direct"][-1].shape == (1, 1, 3)
    assert len(p.host) == 3 and list(p.host) == ["depth", "normal", "direct"]
    assert len(p.host["depth"]) == p.levels == len(list(p.host["depth"]))
    with pytest.raises(KeyError):
        p.host["roughness"]
    with pytest.raises(IndexError):
        p.host["depth"][p.levels]


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_host_path_is_the_old_construction(precision):
    arrays = random_arrays(20, 14, seed=17)
    p = hp.build_prefilter_host(arrays, "gaussian", levels=4, precision=precision)
    for name, a in arrays.items():
        want = hp.build_gaussian(hp.planes(name, a), 4)
        assert _rel_diff(_host_levels(p, name), want) < (1e-6 if precision == "float32" else 1e-15)
        flat = np.concatenate([x.ravel() for x in p.host[name]])
        np.testing.assert_array_equal(np.array(p.atlas[name]), flat)


@pytest.mark.parametrize("method", FILTERS)
@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_device_levels_cap(method, precision):
    arrays = random_arrays(24, 40, seed=18)
    full = pf.build_prefilter(arrays, method, precision=precision)
    for n in (1, 3):
        p = pf.build_prefilter(arrays, method, levels=n, precision=precision)
        assert p.levels == n and len(p.host["normal"]) == n and p.sizes == full.sizes[:n]
        assert dr.width(p.atlas["normal"]) == 3 * sum(h * w for h, w in p.sizes)
        for k in range(n):
            np.testing.assert_array_equal(p.host["normal"][k], full.host["normal"][k])


# --------------------------------------------------------------------------- Gaussian pyramid


def test_numpy_twin_gaussian_pyramid_is_the_same_build():
    rng = np.random.default_rng(14)
    for shape in [(23, 37, 2), (1, 9, 3), (9, 1, 1), (30, 41, 1), (96, 128, 1)]:
        x = rng.uniform(0, 1, shape)
        n = pf.max_levels(*shape[:2])
        assert _rel_diff(twin.np_gaussian_pyramid(x, n), hp.build_gaussian_pyramid(x, n)) < 1e-13
    np.testing.assert_allclose(twin._np_gauss_weights(12.0, pf.PYRAMID_TAPS, half=True),
                               pf.discrete_gaussian(12.0, pf.PYRAMID_TAPS, half=True), rtol=1e-10, atol=1e-15)


def test_pyramid_slices_below_3_are_the_stack_slices():
    arrays = random_arrays(40, 64, seed=15)
    a = pf.build_prefilter(arrays, "gaussian-pyramid", precision="float64")
    b = pf.build_prefilter(arrays, "gaussian", precision="float64")
    for name in arrays:
        for k in range(pf.PYRAMID_FULL_SLICES):
            np.testing.assert_array_equal(a.host[name][k], b.host[name][k])


def test_half_offset_weights_have_the_requested_variance():
    w = pf.discrete_gaussian(12.0, pf.PYRAMID_TAPS, half=True)
    j = np.arange(-pf.PYRAMID_TAPS + 1, pf.PYRAMID_TAPS + 1) - 0.5
    assert w.size == 2 * pf.PYRAMID_TAPS and w.sum() == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(w, w[::-1], rtol=1e-14)           # symmetric about the pair's centre
    assert float((w * j * j).sum()) == pytest.approx(12.0, rel=1e-12)


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_device_pyramid_slice_is_a_gaussian_of_sigma_k(precision):
    """An impulse far from the edges: slice k's texels, at their centres (j + 1/2) s_k
    (s_k its texel width), sample a kernel of mass 1 (sum x s_k), zero mean and variance
    sigma_k^2 (pixels^2) along x and y: the decimated passes add their residual variance."""
    n, levels = 1025, 8
    rows = np.zeros((1, n), np.float32)
    p0 = n // 2
    rows[0, p0] = 1.0
    for img in (rows, rows.T.copy()):
        p = pf.build_prefilter({"direct": np.repeat(img[..., None], 3, -1)}, "gaussian-pyramid", levels=levels,
                               channels=("direct",), precision=precision)
        for k in range(1, levels):
            assert pf.pyramid_support(k) < n // 2
            s = p.texel_sizes[k]
            prof = np.asarray(p.host["direct"][k][..., 0], np.float64).ravel()
            x = (np.arange(prof.size) + 0.5) * s - (p0 + 0.5)            # texel centre - impulse, pixels
            mass = prof.sum() * s
            assert mass == pytest.approx(1.0, abs=2e-6)
            assert (prof * x).sum() * s == pytest.approx(0.0, abs=1e-4 * s)
            assert (prof * x * x).sum() * s == pytest.approx(pf.gaussian_sigma(k) ** 2, rel=1e-5)


def _truncated_gaussian_at(n_out: int, s: float, n: int, sigma: float) -> np.ndarray:
    """n_out x n matrix: the Gaussian of `sigma` truncated at ceil(3 sigma), clamp to the edge,
    evaluated at the texel centres (j + 1/2) s (pixel i's centre is i + 1/2)."""
    m = np.zeros((n_out, n))
    r = math.ceil(3 * sigma)
    for j in range(n_out):
        c = (j + 0.5) * s - 0.5                                   # in pixel-index units
        i = np.arange(math.floor(c) - r, math.ceil(c) + r + 1)
        w = np.exp(-0.5 * ((i - c) / sigma) ** 2)
        w = np.where(np.abs(i - c) <= r, w, 0.0)
        np.add.at(m[j], np.clip(i, 0, n - 1), w / w.sum())
    return m


# The stated difference between the device pyramid and the truncated Gaussian at the pyramid's
# texel centres (max abs difference over the signal range, interior texels: the stack's rule).
PYRAMID_BOUND_INTERIOR = {"noise": 0.0025, "coverage": 0.007}   # measured 0.0017 / 0.0055 (the stack
                                                                 # on this image: 0.0010 / 0.0036)


def test_device_pyramid_stays_within_the_stated_bound_of_the_truncated_gaussian():
    noise, depth = _bound_images(192, 256)
    p = pf.build_prefilter({"direct": np.repeat(noise[..., None], 3, -1), "depth": depth}, "gaussian-pyramid",
                           channels=("direct", "depth"))
    cov = np.isfinite(depth).astype(np.float32)
    h, w = noise.shape
    for name, img, lv in [("noise", noise, [x[..., 0] for x in p.host["direct"]]),
                          ("coverage", cov, [x[..., 1] for x in p.host["depth"]])]:
        inner, checked = 0.0, 0
        for k in range(1, p.levels):
            (hk, wk), s, sig = p.sizes[k], p.texel_sizes[k], pf.gaussian_sigma(k)
            ref = _truncated_gaussian_at(hk, s, h, sig) @ img.astype(np.float64) @ _truncated_gaussian_at(wk, s, w, sig).T
            e = np.abs(np.asarray(lv[k], np.float64) - ref) / float(img.max() - img.min())
            m = math.ceil((3 * sig + pf.pyramid_support(k)) / s)
            if 2 * m < min(hk, wk):
                inner, checked = max(inner, e[m:-m, m:-m].max()), checked + 1
        assert checked >= 4
        assert 1e-4 < inner <= PYRAMID_BOUND_INTERIOR[name], (name, inner)
