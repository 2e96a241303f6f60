"""Stress suite of the tracer: hostile geometry, hostile values, odd sizes and parameters.

Every case (a GBuffer of tests/synthetic.py, or one built here from its parts) traces with
both pre-filters and checks (gbuffers.check_all): every output finite; reflection within
[0, max direct x max glossy albedo]; confidence in [0, 1]; bitwise identical on a second run;
mirroring the GBuffer left-right mirrors the output (tolerance and why: gbuffers.MIRROR_*).
Invalid input follows the rule in trace.py's module doc and README "Invalid GBuffer input";
cases below check that rule, not only that nothing crashes.
"""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ssct_drjit
from ssct_drjit import SSCTError

mi = ssct_drjit.use_variant()

from ssct_drjit.gbuffer import LAYERS  # noqa: E402
from ssct_drjit.testing.numpy_tracer import np_trace  # noqa: E402
from ssct_drjit.prefilter import PREFILTERS, max_levels  # noqa: E402
from ssct_drjit.trace import TraceParams, trace  # noqa: E402

import gbuffers as gb  # noqa: E402
import synthetic as syn  # noqa: E402

FILTERS = list(PREFILTERS)


def P(flt, **kw):
    return TraceParams(filter=flt, **kw)


def _rng(seed=0):
    return np.random.default_rng(seed)


# --------------------------------------------------------------------------- geometry


def grazing_floor(W=16, H=12):
    """Camera a hair above a glossy floor: view and normal nearly perpendicular everywhere."""
    return syn.floor_wall(W, H, fov=60.0, floor_y=-0.002, wall_z=40.0)


def grazing_side_wall(W=16, H=12):
    """A wall x = 1 seen along its length (normal -x, view nearly parallel to it)."""
    cam = syn.camera(W, H, 60.0)
    dx, dy = syn.pixel_dirs(cam)
    with np.errstate(divide="ignore"):
        t = np.where(dx > 0, 1.0 / dx, np.inf)
    wall = t < 30
    depth = np.where(wall, t, 30.0)
    normal = np.where(wall[..., None], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0])
    direct = syn.texture(dx * depth, dy * depth)
    return syn.make(cam, depth, normal, direct, np.full(depth.shape + (3,), 0.7), np.full(depth.shape, 0.05))


def toward_camera(W=16, H=12):
    """A wall facing the camera: every mirror ray heads back toward the camera / near plane."""
    return syn.facing_wall(W, H, depth=3.0, glossy=0.5, rough=0.1)


def parallel_to_image_plane(W=16, H=12):
    """Normals chosen so that every mirror direction is (+-1, 0, 0): R.z = 0 exactly in the
    maths; the depth steps from 3 (right half) to 2 (left half), so rays crossing it can hit."""
    cam = syn.camera(W, H)
    dx, dy = syn.pixel_dirs(cam)
    depth = np.where(dx > 0, 2.0, 3.0)
    V = np.stack([dx, dy, np.ones_like(dx)], -1)
    V /= np.linalg.norm(V, axis=-1, keepdims=True)
    R = np.where((dx > 0)[..., None], [-1.0, 0, 0], [1.0, 0, 0])
    N = R - V
    N /= np.linalg.norm(N, axis=-1, keepdims=True)
    direct = syn.texture(dx * depth, dy * depth)
    return syn.make(cam, depth, N, direct, np.full((H, W, 3), 0.6), np.full((H, W), 0.02))


def on_near_plane(W=16, H=12):
    """Every surface point exactly on the near plane (depth = near_clip), normals mixed."""
    g = syn.floor_wall(W, H, near=0.5)
    g.depth[:] = np.float32(0.5)
    g.normal[::2] = [0.0, 0.0, -1.0]
    return g


def discontinuities(W=17, H=13):
    """A wall at 8 with depth jumps: a checkerboard region (1 / 10), a one-pixel column at 2,
    a one-pixel row at 1.5 and an isolated one-pixel speck at 0.3."""
    g = syn.floor_wall(W, H, wall_z=8.0, rough=0.15)
    yy, xx = np.mgrid[0:H, 0:W]
    box = (xx < W // 3) & (yy < H // 2)
    g.depth[box] = np.where((xx + yy)[box] % 2 == 0, 1.0, 10.0)
    g.depth[:, W // 2] = 2.0
    g.depth[H // 3, :] = 1.5
    g.depth[H - 2, W - 2] = 0.3
    g.direct[:, W // 2] = [3.0, 0.5, 0.1]
    return g


def sky_zero_negative(W=16, H=12):
    """A floor with sky (+inf), zero, negative and -inf depth sprinkled into it."""
    g = syn.floor_wall(W, H, rough=0.1)
    r = _rng(1).random((H, W))
    g.depth[r < 0.1] = np.inf
    g.depth[(r >= 0.1) & (r < 0.2)] = 0.0
    g.depth[(r >= 0.2) & (r < 0.25)] = -2.0
    g.depth[(r >= 0.25) & (r < 0.3)] = -np.inf
    g.depth[: H // 3] = np.inf                         # sky at the top
    return g


GEOMETRY = {
    "grazing-floor": grazing_floor, "grazing-side-wall": grazing_side_wall,
    "toward-camera": toward_camera, "parallel-to-image-plane": parallel_to_image_plane,
    "on-near-plane": on_near_plane, "discontinuities": discontinuities,
    "sky-zero-negative-depth": sky_zero_negative, "depth-1e-4-to-1e6": syn.depth_range,
}


@pytest.mark.parametrize("flt", FILTERS)
@pytest.mark.parametrize("case", list(GEOMETRY))
def test_geometry(case, flt):
    g = GEOMETRY[case]()
    res = gb.check_all(g, P(flt))
    assert res.traced.any()


def test_grazing_floor_reflects_the_wall():
    res = gb.check_all(grazing_floor(), P("mip", edge_fade=0.0))
    assert res.hit.sum() > 0


def test_toward_camera_stops_without_hits():
    for flt in FILTERS:
        res = trace(toward_camera(), P(flt))
        assert res.traced.all() and not res.hit.any() and res.steps.max() <= 20


def test_near_plane_rays_toward_the_camera_miss_at_once():
    g = on_near_plane()
    res = trace(g, P("mip"))
    back = g.normal[..., 2] < -0.5                      # mirror ray heads to z < near
    assert not res.hit[back].any() and (res.steps[back] == 1).all()


def test_depth_semantics_sky_zero_negative_are_not_traced():
    g = sky_zero_negative()
    res = trace(g, P("mip"))
    bad = ~(g.depth > 0) | np.isinf(g.depth)
    assert bad.any() and not res.traced[bad].any()
    assert res.traced[~bad].all()


# --------------------------------------------------------------------------- invalid values

BAD_VALUES = (np.nan, np.inf, -np.inf, -1.0)


TRACED_LAYERS = ("depth", "normal", "direct", "glossy_albedo", "roughness")


@pytest.mark.parametrize("layer", TRACED_LAYERS)
def test_bad_values_in_any_channel(layer):
    """NaN, +-Inf and negatives in one channel at a time (20% of the pixels). The channels the
    tracer does not read (emission, f0, albedo) are shown to be ignored in test_invalid_input_rule."""
    g = syn.floor_wall(16, 12, rough=0.2)
    a = g.layer(layer)
    rng = _rng(TRACED_LAYERS.index(layer))      # a fixed seed per channel (hash() of a str changes per process)
    m = rng.random(a.shape) < 0.2
    a[m] = rng.choice(BAD_VALUES, size=int(m.sum()))
    for flt in FILTERS:
        gb.check_all(g, P(flt))


def _bad_everywhere():
    """floor_wall with 15% of every channel's pixels NaN, +-Inf or negative (seed 7)."""
    g = syn.floor_wall(16, 12, rough=0.2)
    rng = _rng(7)
    for layer in LAYERS:
        a = g.layer(layer)
        m = rng.random(a.shape) < 0.15
        a[m] = rng.choice(BAD_VALUES, size=int(m.sum()))
    return g


def test_bad_values_everywhere_at_once():
    g = _bad_everywhere()
    for flt in FILTERS:
        gb.check_all(g, P(flt))


def test_invalid_input_rule():
    """The documented rule (README 'Invalid GBuffer input'): a NaN/Inf or negative colour
    counts as 0; NaN/+-inf roughness -> not traced; roughness < 0 -> 0 and > 1 -> 1."""
    g = syn.floor_wall(16, 12, rough=0.2)
    base = trace(g, P("mip"))
    # colours: NaN / Inf / negative == 0
    for layer in ("direct", "glossy_albedo"):
        h = syn.floor_wall(16, 12, rough=0.2)
        z = syn.floor_wall(16, 12, rough=0.2)
        h.layer(layer)[3:6, 2:9] = [np.nan, np.inf, -5.0]
        z.layer(layer)[3:6, 2:9] = 0.0
        gb.assert_identical(trace(h, P("mip")), trace(z, P("mip")), f"{layer} sanitised vs 0")
    # roughness: non-finite -> not traced; clamped to [0, 1] otherwise
    h = syn.floor_wall(16, 12, rough=0.2)
    h.roughness[-3:, :4] = [np.nan, np.inf, -np.inf, np.nan]
    res = trace(h, P("mip"))
    assert not res.traced[-3:, :4].any() and res.traced[-3:, 4:].all()
    for value, same_as in ((-0.5, 0.0), (-1e30, 0.0), (1.5, 1.0), (1e30, 1.0)):
        a, b = syn.floor_wall(16, 12), syn.floor_wall(16, 12)
        a.roughness[:], b.roughness[:] = value, same_as
        for flt in FILTERS:
            gb.assert_identical(trace(a, P(flt)), trace(b, P(flt)), f"roughness {value} vs {same_as}")
    # the tracer does not read f0, emission or albedo at all
    h = syn.floor_wall(16, 12, rough=0.2)
    h.f0[:] = [[-1.0, 5.0, np.nan]]
    h.emission[:] = np.nan
    h.albedo[:] = -np.inf
    gb.assert_identical(trace(h, P("mip")), base, "f0/emission/albedo garbage")


ROUGHNESS_EXTREMES = (0.0, 1.0, 1.5, 1e30, -0.5, -1e30, 1e-30, 0.02)


def test_roughness_extremes():
    """Roughness 0, 1, above 1 and negative side by side (column bands of one GBuffer)."""
    g = syn.floor_wall(16, 12)
    band = np.arange(16) * len(ROUGHNESS_EXTREMES) // 16
    g.roughness[:] = np.array(ROUGHNESS_EXTREMES, np.float32)[band][None, :]
    for flt in FILTERS:
        res = gb.check_all(g, P(flt))
        assert res.traced.all()


NORMAL_SCALES = (0.0, 1e-45, 1e-38, 1e-20, 1e-7, 1e-5, 1.0, 1e20, 1e30, 3e38)


def test_short_long_and_denormal_normals():
    """Normals scaled per row by NORMAL_SCALES (float32 denormals included): shorter than
    MIN_NORMAL_LENGTH (1e-6) -> not traced, else traced like a unit normal (an overflowing
    squared length, 1e20 and up, normalises to 0 in float32: the mirror direction is then V)."""
    g = syn.floor_wall(16, 12, rough=0.1)
    rows = np.arange(12) * len(NORMAL_SCALES) // 12
    g.normal[:] = (g.normal.astype(np.float64) * np.array(NORMAL_SCALES)[rows][:, None, None]).astype(np.float32)
    n = np.linalg.norm(g.normal.astype(np.float64), axis=-1)
    for flt in FILTERS:
        res = gb.check_all(g, P(flt))
        assert not res.traced[n <= 1e-6].any()
        assert res.traced[n > 1e-6].all()


def test_f0_outside_unit_interval():
    g = syn.floor_wall(16, 12, rough=0.1)
    g.f0[:] = np.array([-1.0, 2.0, 1e30, np.nan], np.float32)[np.arange(16) % 4][None, :, None]
    for flt in FILTERS:
        gb.check_all(g, P(flt))


def test_float16_gbuffer():
    """Arrays stored as float16 then given to the tracer: same as their float32 values."""
    g32 = syn.floor_wall(16, 12, rough=0.15)
    g32.depth[0, :4] = [1e6, 70000.0, np.nan, -1.0]      # 1e6 / 7e4 overflow half -> inf (sky)
    g32.direct[1, :3] = [1e5, -3.0, np.nan]
    g16 = syn.make(g32.camera, g32.depth, g32.normal, g32.direct, g32.glossy_albedo, g32.roughness,
                   g32.f0, dtype=np.float16)
    assert g16.depth.dtype == np.float16
    back = syn.make(g32.camera, g16.depth, g16.normal, g16.direct, g16.glossy_albedo, g16.roughness,
                    g16.f0, dtype=np.float32)
    for flt in FILTERS:
        res = gb.check_all(g16, P(flt))
        gb.assert_identical(res, trace(back, P(flt)), "float16 vs its float32 values")
        assert not res.traced[0, :4].any()


# --------------------------------------------------------------------------- sizes and fields of view

SIZES = [(1, 1), (1, 7), (16, 1), (2, 3), (13, 9), (31, 17)]   # (W, H)


@pytest.mark.parametrize("W,H", SIZES, ids=[f"{w}x{h}" for w, h in SIZES])
def test_resolutions(W, H):
    g = syn.floor_wall(W, H, rough=0.2)
    g.roughness[:] = 0.3                                  # wide cones: every MIP level is read
    for flt in FILTERS:
        res = gb.check_all(g, P(flt))
        assert res.levels == max_levels(H, W)


@pytest.mark.parametrize("fov", [1.0, 170.0])
def test_fields_of_view(fov):
    g = syn.floor_wall(16, 12, fov=fov, rough=0.1, floor_y=-0.01 if fov < 10 else -1.0,
                      wall_z=5.0 if fov > 10 else 2.0)
    for flt in FILTERS:
        res = gb.check_all(g, P(flt))
        assert res.traced.any()


# --------------------------------------------------------------------------- parameters


@pytest.mark.parametrize("kw", [dict(growth=1.0), dict(max_steps=1), dict(refine_steps=0),
                                dict(growth=1.0, max_steps=1, refine_steps=0),
                                dict(thickness=0.0), dict(edge_fade=0.5), dict(max_rejections=0)],
                         ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()))
def test_parameter_extremes(kw):
    g = discontinuities()
    for flt in FILTERS:
        res = gb.check_all(g, P(flt, **kw))
        if kw.get("max_steps") == 1:
            assert res.steps.max() <= 1


def test_growth_one_takes_equal_steps_and_still_hits():
    g = syn.floor_wall(16, 12, rough=0.0)
    res = trace(g, P("mip", growth=1.0, initial_step_px=0.5, max_steps=100))
    assert res.hit.any()


@pytest.mark.parametrize("kw,word", [(dict(max_steps=0), "max_steps"), (dict(max_steps=-1), "max_steps"),
                                     (dict(epsilon=0.0), "epsilon"), (dict(epsilon=-1e-3), "epsilon"),
                                     (dict(epsilon=math.nan), "epsilon"), (dict(growth=0.999), "growth"),
                                     (dict(growth=math.inf), "growth"), (dict(refine_steps=-1), "refine_steps"),
                                     (dict(thickness=math.nan), "thickness"),
                                     (dict(initial_step_px=0.0), "initial_step_px")])
def test_rejected_parameters_name_themselves(kw, word):
    """max_steps = 0 (no march at all) and epsilon = 0 (no hit can pass a strict test) are
    configuration mistakes, not useful settings: rejected before any work, naming the field."""
    with pytest.raises(SSCTError, match=f"^{word}: "):
        trace(syn.floor_wall(4, 3), TraceParams(**kw))


# --------------------------------------------------------------------------- numpy reference


NUMPY_CASES = {"grazing-floor": grazing_floor, "parallel-to-image-plane": parallel_to_image_plane,
               "discontinuities": discontinuities, "sky-zero-negative-depth": sky_zero_negative,
               "odd-31x17": lambda: syn.floor_wall(31, 17, rough=0.3),
               "fov-170": lambda: syn.floor_wall(16, 12, fov=170.0)}


@pytest.mark.parametrize("flt", FILTERS)
@pytest.mark.parametrize("case", list(NUMPY_CASES))
def test_agrees_with_numpy_tracer(case, flt):
    """Same traced pixels and hits (one float32 tie may flip: tan/atan/log2 are Dr.Jit's own
    approximations), same radiance on common hits (1e-4 relative)."""
    g = NUMPY_CASES[case]()
    p = P(flt)
    a, b = trace(g, p), np_trace(g, p)
    np.testing.assert_array_equal(a.traced, b.traced)
    assert ((a.hit != b.hit) & a.traced).sum() <= max(1, int(0.005 * a.traced.sum()))
    both = a.hit & b.hit
    np.testing.assert_allclose(a.reflection[both], b.reflection[both], rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(a.hit_u[both], b.hit_u[both], atol=1e-2)
    np.testing.assert_allclose(a.hit_v[both], b.hit_v[both], atol=1e-2)


# --------------------------------------------------------------------------- fuzzing


@st.composite
def random_gbuffers(draw):
    """Small random GBuffers: random sizes, fields of view, depths over 1e-4..1e6, and a
    sprinkle of every bad value in every channel."""
    W = draw(st.integers(1, 9))
    H = draw(st.integers(1, 9))
    seed = draw(st.integers(0, 2 ** 32 - 1))
    fov = draw(st.sampled_from([1.0, 45.0, 90.0, 170.0]))
    rng = np.random.default_rng(seed)
    bad = draw(st.floats(0.0, 0.4))

    def sprinkle(a, values):
        m = rng.random(a.shape) < bad
        a[m] = rng.choice(values, size=int(m.sum()))
        return a

    depth = 10.0 ** rng.uniform(-4, 6, (H, W)) if draw(st.booleans()) else rng.uniform(0.5, 8.0, (H, W))
    depth = sprinkle(depth, [np.inf, -np.inf, np.nan, 0.0, -1.0, 1e-40])
    normal = rng.normal(size=(H, W, 3)) * 10.0 ** rng.uniform(-8, 8, (H, W, 1))
    normal = sprinkle(normal, [np.nan, np.inf, 0.0, 1e-40])
    direct = sprinkle(rng.uniform(0, 4, (H, W, 3)), [np.nan, np.inf, -2.0, 1e30])
    glossy = sprinkle(rng.uniform(0, 1.2, (H, W, 3)), [np.nan, np.inf, -1.0, 0.0])
    rough = sprinkle(rng.uniform(-0.5, 1.5, (H, W)), [np.nan, np.inf, -np.inf, 0.0, 1.0])
    cam = syn.camera(W, H, fov, near=1e-5 if draw(st.booleans()) else 0.05, far=1e7)
    dtype = draw(st.sampled_from([np.float32, np.float16]))
    g = syn.make(cam, depth, normal, direct, glossy, rough, dtype=dtype)
    params = TraceParams(filter=draw(st.sampled_from(FILTERS)),
                         growth=draw(st.sampled_from([1.0, 1.5])),
                         max_steps=draw(st.sampled_from([1, 16])),
                         refine_steps=draw(st.sampled_from([0, 8])))
    return g, params


@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(random_gbuffers())
def test_fuzz(case):
    g, params = case
    gb.check_all(g, params)


# --------------------------------------------------------------------------- methods and fallback

def _stress_probe():
    """A 16x32 probe: random radiance, distances from 1e-3 to 1e6 and sky (inf)."""
    from ssct_drjit.probe import Probe
    rng = _rng(11)
    dist = 10.0 ** rng.uniform(-3, 6, (16, 32))
    dist[rng.random((16, 32)) < 0.3] = np.inf
    return Probe(radiance=rng.random((16, 32, 3)).astype(np.float32) * 4, distance=dist.astype(np.float32),
                 position=np.array([0.3, -0.2, 0.1]))


METHOD_PARAMS = [dict(method="sssr", rays=3), dict(method="sssr", rays=2, resolve="ratio"),
                 dict(fallback="probe"), dict(fallback="probe", probe_parallax=False),
                 dict(method="sssr", rays=2, resolve="ratio", fallback="probe"),
                 dict(method="ssct-bilateral"), dict(method="ssct-coverage"),
                 dict(method="ssct-coverage", fallback="probe"), dict(method="ssct-subcones", sub_cones=3),
                 dict(method="ssct-subcones", sub_cones=2, fallback="probe")]


@pytest.mark.parametrize("kw", METHOD_PARAMS, ids=lambda kw: "-".join(f"{k}={v}" for k, v in kw.items()))
@pytest.mark.parametrize("case", ["bad-values-everywhere", "grazing-floor", "depth-1e-4-to-1e6",
                                  "sky-zero-negative-depth"])
def test_methods_and_the_probe_fallback_stay_finite(case, kw):
    """Stochastic SSR, its resolve, the SSCT variants and the probe fallback on bad input and extreme geometry:
    finite, non-negative, confidence in [0, 1], nothing on untraced pixels, the same twice."""
    g = _bad_everywhere() if case == "bad-values-everywhere" else (
        grazing_floor() if case == "grazing-floor" else GEOMETRY[case]())
    probe = _stress_probe()
    for flt in FILTERS:
        p = P(flt, **kw)
        res = trace(g, p, probe=probe)
        for k in ("reflection", "confidence", "hit_u", "hit_v"):
            a = getattr(res, k)
            assert np.isfinite(a).all(), f"{k}: {int((~np.isfinite(a)).sum())} non-finite value(s)"
        assert (res.reflection >= 0).all()
        assert ((res.confidence >= 0) & (res.confidence <= 1)).all()
        assert not res.reflection[~res.traced].any() and not res.confidence[~res.traced].any()
        if p.fallback == "probe":
            assert res.reflection[res.traced].any(), "the probe lights traced pixels"
        assert_same = trace(g, p, probe=probe)
        np.testing.assert_array_equal(res.reflection, assert_same.reflection)
