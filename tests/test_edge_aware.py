"""Tests of the edge-aware depth filter (`prefilter`, depth_filter 'edge'): no depth is ever
averaged across a discontinuity, in the MIP, the Gaussian stack and the trilinear lookup."""
from types import SimpleNamespace

import numpy as np
import pytest

import ssct_drjit
from ssct_drjit import SSCTError

mi = ssct_drjit.use_variant()

import drjit as dr  # noqa: E402

from ssct_drjit import prefilter as pf  # noqa: E402
from ssct_drjit.base.jit_types import jit_types  # noqa: E402
from ssct_drjit.testing import numpy_prefilter as hp  # noqa: E402
from ssct_drjit.trace import params as trace_params  # noqa: E402

FILTERS = list(pf.PREFILTERS)
REL = 1e-5


def step_depth(h, w, far=3.0, sky_rows=0):
    """Depth 1.0 on the left half, `far` on the right half; the first `sky_rows` rows sky."""
    d = np.where(np.arange(w)[None, :] < w // 2, 1.0, far) * np.ones((h, 1))
    d = d.astype(np.float32)
    d[:sky_rows] = np.inf
    return d


def depth_levels(p, name="depth"):
    """(depth, coverage) per level, depth = pre / cov where cov > 0 (NaN elsewhere), float64."""
    out = []
    for lv in p.host[name]:
        pre, cov = lv[..., 0].astype(np.float64), lv[..., 1].astype(np.float64)
        z = np.full(pre.shape, np.nan)
        np.divide(pre, cov, out=z, where=cov > 0)
        out.append((z, cov))
    return out


def in_set(z, values):
    ok = np.zeros(z.shape, bool)
    for x in values:
        ok |= np.isinf(z) if np.isinf(x) else np.isclose(z, x, rtol=REL, atol=0)
    return ok


def random_lookups(p, n=4000, seed=0):
    rng = np.random.default_rng(seed)
    h, w = p.height, p.width
    u = rng.uniform(-1, w + 1, n)
    v = rng.uniform(-1, h + 1, n)
    lod = rng.uniform(-0.5, p.levels + 0.5, n)
    lod[: n // 10] = np.round(lod[: n // 10])          # exact integer levels too
    T = p.types
    return np.array(pf.sample(p, "depth", T.Float(u), T.Float(v), T.Float(lod)))


def sample_at(p, u, v, lod, name="depth", active=True):
    T = p.types
    return np.array(pf.sample(p, name, T.Float(u), T.Float(v), T.Float(lod), active))


# --------------------------------------------------------------------------- the step edge


@pytest.mark.parametrize("method", FILTERS)
@pytest.mark.parametrize("shape", [(32, 48), (27, 41)])
@pytest.mark.parametrize("sky_rows", [0, 9])
def test_step_edge_has_no_phantom_depths(method, shape, sky_rows):
    d = step_depth(*shape, sky_rows=sky_rows)
    values = (1.0, 3.0, np.inf)
    edge = pf.build_prefilter({"depth": d}, method, channels=("depth",), depth_filter="edge")
    plain = pf.build_prefilter({"depth": d}, method, channels=("depth",))
    assert edge.depth_filter == "edge" and plain.depth_filter == "plain"
    for z, cov in depth_levels(edge):
        assert in_set(z[cov > 0], values[:2]).all()
    z = random_lookups(edge)
    assert in_set(z, values).all() and not np.isnan(z).any()
    assert (z == 1.0).any() or np.isclose(z, 1.0, rtol=REL).any()
    # plain blends the two surfaces: some level, and some lookups, read a phantom depth
    assert any((~in_set(z[cov > 0], values[:2])).any() for z, cov in depth_levels(plain))
    assert (~in_set(random_lookups(plain), values)).any()


def test_sky_next_to_a_surface_keeps_its_depth():
    """Sky on one side: coverage blends (the sky rule), the depth of the surface does not."""
    h, w = 20, 33
    d = step_depth(h, w, far=np.inf)
    for method in FILTERS:
        p = pf.build_prefilter({"depth": d}, method, channels=("depth",), depth_filter="edge")
        for z, cov in depth_levels(p):
            assert in_set(z[cov > 0], (1.0,)).all()
        assert in_set(random_lookups(p), (1.0, np.inf)).all()


@pytest.mark.parametrize("method", FILTERS)
def test_a_thin_stripe_is_never_blended_into_its_background(method):
    """A thin near stripe (3 px of depth 1 in depth 5): at every level the edge filter reads a
    real surface, 1 or 5 (the stripe where the footprint's centre is on it: at level 0 it is
    there), while plain reads depths between the two at coarse levels."""
    h, w = 24, 40
    d = np.full((h, w), 5.0, np.float32)
    d[:, 18:21] = 1.0
    p = pf.build_prefilter({"depth": d}, method, channels=("depth",), depth_filter="edge")
    lods = np.linspace(0, p.levels - 1, 25)
    for x in (17.5, 19.5, 21.5, 25.0):
        z = sample_at(p, np.full(lods.size, x), np.full(lods.size, 12.0), lods)
        assert np.all(np.isclose(z, 1.0, rtol=REL) | np.isclose(z, 5.0, rtol=REL)), (x, z)
    assert sample_at(p, [19.5], [12.0], [0.0])[0] == 1.0
    q = pf.build_prefilter({"depth": d}, method, channels=("depth",))
    zq = sample_at(q, np.full(lods.size, 19.5), np.full(lods.size, 12.0), lods)
    assert np.any((zq > 1.05) & (zq < 4.95))


# --------------------------------------------------------------------------- smooth depth: no change


@pytest.mark.parametrize("method", FILTERS)
@pytest.mark.parametrize("shape", [(32, 48), (27, 41)])
@pytest.mark.parametrize("kind", ["constant", "ramp", "ramp_sky"])
def test_smooth_depth_is_filtered_as_plain(method, shape, kind):
    h, w = shape
    if kind == "constant":
        d = np.full((h, w), 2.5, np.float32)
    else:
        d = (2.0 + 0.001 * np.arange(w)[None, :] + 0.0007 * np.arange(h)[:, None]).astype(np.float32)
        if kind == "ramp_sky":
            d[: h // 3, : w // 2] = np.inf
    edge = pf.build_prefilter({"depth": d}, method, channels=("depth",), depth_filter="edge")
    plain = pf.build_prefilter({"depth": d}, method, channels=("depth",))
    for (ze, ce), (zp, cp) in zip(depth_levels(edge), depth_levels(plain)):
        np.testing.assert_array_equal(ce, cp)
        m = cp > 0
        np.testing.assert_allclose(ze[m], zp[m], rtol=REL, atol=0)
    ze, zp = random_lookups(edge, seed=3), random_lookups(plain, seed=3)
    assert (np.isinf(ze) == np.isinf(zp)).all()
    fin = np.isfinite(zp)
    np.testing.assert_allclose(ze[fin], zp[fin], rtol=REL, atol=0)


# --------------------------------------------------------------------------- device vs host twin


def blocky_depth(h, w, seed):
    """Blocks of depths from well separated clusters ({1, 1.02}, {2, 2.05}, 5, sky) with a
    0.2% jitter: the cluster decisions are the same in float32 and float64."""
    rng = np.random.default_rng(seed)
    blocks = rng.choice([1.0, 1.02, 2.0, 2.05, 5.0, np.inf], size=(h // 4 + 1, w // 4 + 1))
    d = np.kron(blocks, np.ones((4, 4)))[:h, :w] * (1 + 0.002 * rng.uniform(size=(h, w)))
    return d.astype(np.float32)


def random_depth(h, w, seed):
    rng = np.random.default_rng(seed)
    d = rng.uniform(1.0, 10.0, (h, w)).astype(np.float32)
    d[: max(1, h // 3), : max(1, w // 2)] = np.inf
    return d


def _rel_diff(a, b):
    return max(np.abs(x.astype(np.float64) - y).max() / max(np.abs(y).max(), 1e-30) for x, y in zip(a, b))


@pytest.mark.parametrize("method", FILTERS)
@pytest.mark.parametrize("precision, tol", [("float32", 2e-6), ("float64", 1e-12)])
@pytest.mark.parametrize("shape", [(37, 23), (40, 64), (1, 19), (19, 1), (1, 1)])
@pytest.mark.parametrize("data", [blocky_depth, random_depth])
def test_device_edge_build_equals_its_host_twin(method, precision, tol, shape, data):
    d = data(*shape, seed=21)
    dev = pf.build_prefilter({"depth": d}, method, channels=("depth",), precision=precision,
                             depth_filter="edge")
    host = hp.build_prefilter_host({"depth": d}, method, channels=("depth",), precision=precision,
                                   depth_filter="edge")
    assert host.depth_filter == "edge" and dev.sizes == host.sizes and dev.offsets == host.offsets
    twin = hp.HOST_BUILDS[method].edge_twin
    assert twin is {"mip": hp.build_mip_edge, "gaussian": hp.build_gaussian_cascade_edge,
                    "gaussian-pyramid": hp.build_gaussian_pyramid_edge}[method]
    want = twin(hp.planes("depth", d), dev.levels)
    assert _rel_diff(list(dev.host["depth"]), want) <= tol
    assert _rel_diff(list(dev.host["depth"]), list(host.host["depth"])) <= tol
    if method == "mip":       # Float64, rounded once: the host's float64 levels rounded
        for k in range(dev.levels):
            np.testing.assert_array_equal(dev.host["depth"][k], want[k].astype(precision))


@pytest.mark.parametrize("method", FILTERS)
@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_coverage_and_other_channels_are_plain(method, precision):
    """edge only changes the depth component of depth-like channels: coverage, and the colour
    and normal channels, are bitwise plain's."""
    rng = np.random.default_rng(22)
    h, w = 29, 35
    arrays = {"depth": random_depth(h, w, 22), "depth1": blocky_depth(h, w, 23),
              "normal": rng.normal(size=(h, w, 3)).astype(np.float32),
              "direct": rng.uniform(0, 2, (h, w, 3)).astype(np.float32)}
    names = tuple(arrays)
    edge = pf.build_prefilter(arrays, method, channels=names, precision=precision, depth_filter="edge")
    plain = pf.build_prefilter(arrays, method, channels=names, precision=precision)
    for name in ("normal", "direct"):
        np.testing.assert_array_equal(np.array(edge.atlas[name]), np.array(plain.atlas[name]))
        u = rng.uniform(0, w, 500)
        v, lod = rng.uniform(0, h, 500), rng.uniform(0, edge.levels, 500)
        np.testing.assert_array_equal(sample_at(edge, u, v, lod, name), sample_at(plain, u, v, lod, name))
    for name in ("depth", "depth1"):
        a, b = np.array(edge.atlas[name]), np.array(plain.atlas[name])
        np.testing.assert_array_equal(a[1::2], b[1::2])         # coverage
        assert not np.array_equal(a[0::2], b[0::2])            # depth: the filter acted
    # the lookup's sky decision is plain's
    u, v, lod = rng.uniform(-1, w + 1, 3000), rng.uniform(-1, h + 1, 3000), rng.uniform(0, edge.levels, 3000)
    for name in ("depth", "depth1"):
        ze, zp = sample_at(edge, u, v, lod, name), sample_at(plain, u, v, lod, name)
        assert (np.isinf(ze) == np.isinf(zp)).all()


# --------------------------------------------------------------------------- robustness, API


@pytest.mark.parametrize("method", FILTERS)
@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_no_nan_with_sky_holes(method, precision):
    rng = np.random.default_rng(24)
    h, w = 33, 26
    d = rng.uniform(0.5, 50.0, (h, w)).astype(np.float32)
    d[rng.uniform(size=(h, w)) < 0.3] = np.inf              # scattered sky holes
    d[:, :8] = np.inf                                        # a zero-coverage region
    d[20:, 10:] = np.nan                                     # sanitised to sky
    d[3, 20] = -1.0
    p = pf.build_prefilter({"depth": d}, method, channels=("depth",), precision=precision, depth_filter="edge")
    for lv in p.host["depth"]:
        assert np.isfinite(lv).all()
    for z, cov in depth_levels(p):
        fin = d[np.isfinite(d) & (d > 0)]
        assert (z[cov > 0] >= fin.min() * (1 - REL)).all() and (z[cov > 0] <= fin.max() * (1 + REL)).all()
    n = 6000
    u, v = rng.uniform(-2, w + 2, n), rng.uniform(-2, h + 2, n)
    lod = rng.uniform(-1, p.levels + 1, n)
    lod[:500] = np.round(lod[:500])
    active = rng.uniform(size=n) < 0.8
    z = sample_at(p, u, v, lod, active=p.types.Bool(active))
    assert not np.isnan(z).any()
    assert np.isinf(z[~active]).all()
    assert (z[np.isfinite(z)] > 0).all()
    assert np.isinf(sample_at(p, [4.0, 2.5], [10.0, 30.0], [0.0, 1.0])).all()     # inside the sky band
    # all sky: every level empty, every lookup sky
    sky = pf.build_prefilter({"depth": np.full((9, 7), np.inf, np.float32)}, method, channels=("depth",),
                             precision=precision, depth_filter="edge")
    assert all((lv == 0).all() for lv in sky.host["depth"])
    assert np.isinf(sample_at(sky, [3.0, 6.5], [2.0, 0.5], [0.0, 2.5])).all()


def test_unknown_depth_filter_is_rejected():
    d = {"depth": np.ones((4, 5), np.float32)}
    msg = "^depth_filter: unknown depth filter 'bilateral', choose one of plain, edge$"
    with pytest.raises(SSCTError, match=msg):
        pf.build_prefilter(d, "mip", channels=("depth",), depth_filter="bilateral")
    with pytest.raises(SSCTError, match=msg):
        hp.build_prefilter_host(d, "gaussian", channels=("depth",), depth_filter="bilateral")
    T = jit_types("float32")
    with pytest.raises(SSCTError, match=msg):
        pf.prefilter_device({"depth": [T.Float(np.ones(20, np.float32))]}, 4, 5, "mip", None,
                            depth_filter="bilateral")
    p = pf.build_prefilter(d, "mip", channels=("depth",))
    view = SimpleNamespace(atlas=p.atlas, tables=p.tables, levels=p.levels, components=p.components,
                           precision=p.precision, types=p.types, depth_filter="bilateral")
    with pytest.raises(SSCTError, match=msg):
        pf.sample(view, "depth", T.Float([1.0]), T.Float([1.0]), T.Float([0.0]))
    # the names the message lists are the ones that build, and TraceParams accepts the same ones
    for name in pf.DEPTH_FILTERS:
        assert pf.build_prefilter(d, "mip", channels=("depth",), depth_filter=name).depth_filter == name
    assert trace_params.DEPTH_FILTERS == pf.DEPTH_FILTERS
    with pytest.raises(SSCTError, match=msg):
        trace_params.TraceParams(depth_filter="bilateral").validate()


BAND = 1.0 + pf.EDGE_TOLERANCE


@pytest.mark.parametrize("z, blends", [(1.05, True), (1.09, True), (1.11, False), (1.3, False),
                                       (BAND * (1 - 1e-4), True), (BAND * (1 + 1e-4), False)])
def test_the_edge_band_is_ten_percent(z, blends):
    """Two surfaces 1 | z: within 10% of each other (module doc, README) they are one surface
    and the edge filter averages them as plain does; beyond it keeps the near one alone. In
    the MIP build (2x2 -> 1x1) and in a level-0 lookup halfway between the two texels; the
    band's end is EDGE_TOLERANCE to a hair (1e-4 relative)."""
    d = np.array([[1.0, z], [1.0, z]], np.float32)
    edge = pf.build_prefilter({"depth": d}, "mip", channels=("depth",), depth_filter="edge")
    plain = pf.build_prefilter({"depth": d}, "mip", channels=("depth",))
    mean = (1.0 + np.float64(d[0, 1])) / 2                  # the numpy twin of plain's average
    want = mean if blends else 1.0
    np.testing.assert_allclose(depth_levels(plain)[1][0], mean, rtol=REL)
    np.testing.assert_allclose(depth_levels(edge)[1][0], want, rtol=REL)
    np.testing.assert_allclose(sample_at(plain, [1.0], [1.0], [0.0]), mean, rtol=REL)
    np.testing.assert_allclose(sample_at(edge, [1.0], [1.0], [0.0]), want, rtol=REL)


@pytest.mark.parametrize("method", FILTERS)
def test_sample_reads_the_filter_of_a_view(method):
    """`sample` takes a PrefView-like object: its `depth_filter` if it has one, else plain."""
    d = step_depth(16, 24)
    p = pf.build_prefilter({"depth": d}, method, channels=("depth",), depth_filter="edge")
    rng = np.random.default_rng(25)
    u, v, lod = rng.uniform(0, 24, 800), rng.uniform(0, 16, 800), rng.uniform(0, p.levels, 800)
    base = dict(atlas=p.atlas, tables=p.tables, levels=p.levels, components=p.components,
                precision=p.precision, types=p.types)
    want = sample_at(p, u, v, lod)
    got = np.array(pf.sample(SimpleNamespace(**base, depth_filter="edge"), "depth",
                             mi.Float(u), mi.Float(v), mi.Float(lod)))
    np.testing.assert_array_equal(got, want)
    old = np.array(pf.sample(SimpleNamespace(**base), "depth", mi.Float(u), mi.Float(v), mi.Float(lod)))
    p.depth_filter = "plain"                     # the same atlas read the plain way
    np.testing.assert_array_equal(old, sample_at(p, u, v, lod))


def test_edge_lookup_of_mixed_taps():
    """The lookup's reduction by hand: 2x1 texels 1 | 3 at level 0, sampled between them,
    gives 1 wherever the near texel has any weight; plain gives the bilinear blend."""
    d = np.array([[1.0, 3.0]], np.float32)
    p = pf.build_prefilter({"depth": d}, "mip", channels=("depth",), levels=1, depth_filter="edge")
    q = pf.build_prefilter({"depth": d}, "mip", channels=("depth",), levels=1)
    u = np.array([0.5, 0.75, 1.0, 1.25, 1.499, 1.5, 1.75])
    np.testing.assert_allclose(sample_at(p, u, np.full(7, 0.5), np.zeros(7)), [1, 1, 1, 1, 1, 3, 3], rtol=REL)
    np.testing.assert_allclose(sample_at(q, u, np.full(7, 0.5), np.zeros(7)),
                               [1, 1.5, 2, 2.5, 2.998, 3, 3], rtol=REL)


@pytest.mark.parametrize("method", FILTERS)
def test_edge_build_compiles_nothing_for_another_resolution(method):
    """Sizes, weights and offsets are opaque: a second resolution reuses the edge kernels."""
    pf.build_prefilter({"depth": random_depth(20, 28, 26)}, method, channels=("depth",), depth_filter="edge")
    p = pf.build_prefilter({"depth": random_depth(20, 28, 27)}, method, channels=("depth",), depth_filter="edge")
    sample_at(p, [1.0, 2.0], [3.0, 4.0], [0.5, 1.5])
    with dr.scoped_set_flag(dr.JitFlag.KernelHistory):
        dr.kernel_history_clear()
        q = pf.build_prefilter({"depth": random_depth(37, 45, 28)}, method, channels=("depth",),
                               depth_filter="edge")
        assert q.levels != p.levels
        sample_at(q, [1.0, 2.0], [3.0, 4.0], [0.5, 1.5])
        jit = [h for h in dr.kernel_history() if h.get("type") == dr.KernelType.JIT]
    assert jit and all(h.get("cache_hit", 0) for h in jit), [h.get("cache_hit") for h in jit]


@pytest.mark.parametrize("method", FILTERS)
def test_a_guided_lookup_reads_the_first_surface_at_or_behind_the_ray(method):
    """A footprint over a step edge (depth 1 | 3) holds two surfaces; with the ray's depth as
    the guide the lookup reads the first one at or behind it (within the 10% band), the
    farther one where the ray is behind both: always 1 or 3, never a blend."""
    import drjit as dr
    d = np.full((32, 48), 3.0, np.float32)
    d[:, :24] = 1.0
    p = pf.build_prefilter({"depth": d}, method, channels=("depth",), depth_filter="edge")
    T = p.types
    u, v, lod = T.Float([24.0] * 5), T.Float([16.0] * 5), T.Float([3.0] * 5)
    guide = T.Float([0.5, 0.95, 2.0, 2.8, 5.0])
    z = np.array(pf.sample(p, "depth", u, v, lod, True, guide))
    np.testing.assert_allclose(z, [1.0, 1.0, 3.0, 3.0, 3.0], rtol=REL)
    z0 = np.array(pf.sample(p, "depth", u, v, lod, True))      # no guide: the nearest surface
    np.testing.assert_allclose(z0, 1.0, rtol=REL)
    dr.eval()
