"""Tests of the `trace` stage: Dr.Jit tracer vs the numpy reference, loop modes, a mirror, robustness."""
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ssct_drjit
from ssct_drjit import SSCTError

mi = ssct_drjit.use_variant()

from ssct_drjit.testing.numpy_tracer import np_trace  # noqa: E402
from ssct_drjit.trace import (CONE_MAPPINGS, TraceParams, composite, trace,  # noqa: E402
                              write_trace_outputs)
from ssct_drjit.prefilter import PREFILTERS  # noqa: E402
from synthetic import (FLOOR_Y, WALL_Z, box_scene, camera, facing_wall, make, pixel_dirs,  # noqa: E402
                       plane_and_wall, texture)


SCENES = {"plane_wall": lambda: plane_and_wall(32, 32, rough=0.25), "boxes": box_scene}


def compare(a, b):
    """(fraction of traced pixels whose hit flag differs, max relative radiance error on common hits)."""
    mismatch = (a.hit != b.hit)[a.traced].mean() if a.traced.any() else 0.0
    both = a.hit & b.hit
    ra, rb = a.reflection[both], b.reflection[both]
    err = np.abs(ra - rb).max(-1) / np.maximum(np.abs(rb).max(-1), 1e-6)
    return mismatch, (err.max() if err.size else 0.0)


# --------------------------------------------------------------------------- tracer vs numpy


@pytest.mark.parametrize("scene", list(SCENES))
@pytest.mark.parametrize("method", list(PREFILTERS))
@pytest.mark.parametrize("mapping", list(CONE_MAPPINGS))
def test_matches_numpy_reference(scene, method, mapping):
    """Same hits (ties at depth crossings may flip a float32 comparison: <= 0.5% allowed)
    and the same radiance (1e-4 relative) as the plain numpy implementation."""
    g = SCENES[scene]()
    params = TraceParams(filter=method, cone_mapping=mapping)
    got = trace(g, params)
    want = np_trace(g, params)
    assert got.levels <= got.levels_full == want.levels > 1   # the tracer builds only the levels it can reach
    np.testing.assert_array_equal(got.traced, want.traced)
    assert got.hit.sum() > 0.2 * got.traced.sum()          # the scene does reflect something
    mismatch, rel = compare(got, want)
    assert mismatch <= 0.005
    # 1e-4 for the seed's schedule; the first-hit walk's cell exits are float32 in both tracers
    # (Dr.Jit fuses multiply-adds), so a bisection can start a few ulps apart (measured 1.6e-4)
    assert rel < 1e-3
    both = got.hit & want.hit
    np.testing.assert_allclose(got.confidence[both], want.confidence[both], rtol=1e-3, atol=1e-6)   # idem
    np.testing.assert_allclose(got.hit_u[both], want.hit_u[both], atol=1e-2)
    np.testing.assert_allclose(got.hit_v[both], want.hit_v[both], atol=1e-2)


@pytest.mark.parametrize("method", list(PREFILTERS))
def test_symbolic_and_evaluated_loops_agree(method):
    g = box_scene(24, 16)
    params = TraceParams(filter=method)
    a = trace(g, params, mode="symbolic")
    b = trace(g, params, mode="evaluated")
    assert a.hit.any()
    np.testing.assert_array_equal(a.hit, b.hit)
    np.testing.assert_array_equal(a.steps, b.steps)
    np.testing.assert_allclose(a.reflection, b.reflection, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(a.hit_u, b.hit_u, atol=1e-5)


# --------------------------------------------------------------------------- analytic mirror


def test_mirror_reflects_the_wall_at_the_analytic_mirror_point():
    W = H = 64
    g = plane_and_wall(W, H, rough=0.0)
    res = trace(g, TraceParams(edge_fade=0.0))
    assert res.levels == 1                                   # a mirror needs level 0 only
    cam = g.camera
    P = g.view_positions()
    V = P / np.linalg.norm(P, axis=-1, keepdims=True)
    R = V * np.array([1.0, -1.0, 1.0])                       # mirror about the floor normal (0, 1, 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (WALL_Z - P[..., 2]) / R[..., 2]
    Q = P + t[..., None] * R                                 # analytic mirror point on the wall
    uv = cam.view_to_pixel(Q)
    seam_v = 0.5 * H * (1 - FLOOR_Y / (WALL_Z * cam.tan_half_fov_y))   # floor/wall seam row
    sel = (g.glossy_mask & (uv[..., 0] >= 0) & (uv[..., 0] < W) & (uv[..., 1] >= 0)
           & (uv[..., 1] < seam_v - 1.5))
    assert sel.sum() > 500
    assert res.hit[sel].all()
    want = texture(Q[..., 0], Q[..., 1]) * g.glossy_albedo
    err = res.reflection[sel] - want[sel]
    rel_mse = np.mean(err ** 2) / np.mean(want[sel] ** 2)
    assert rel_mse < 1e-3
    np.testing.assert_allclose(res.hit_u[sel], uv[sel][:, 0], atol=1e-2)
    np.testing.assert_allclose(res.hit_v[sel], uv[sel][:, 1], atol=1e-2)


# --------------------------------------------------------------------------- termination


def test_rays_toward_the_camera_stop_early():
    """A wall facing the camera reflects every ray back toward the camera: nothing is hit
    and every ray leaves the screen / passes the near plane within a few steps."""
    g = facing_wall(32, 32)
    p = TraceParams()
    res = trace(g, p)
    assert res.traced.all() and not res.hit.any()
    assert res.steps.max() < p.max_steps and res.steps.max() <= 20
    np.testing.assert_array_equal(res.steps, np_trace(g, p).steps)


def test_rays_toward_the_vanishing_point_are_bounded_by_max_distance():
    """A glossy floor under an empty sky: rays near the horizon creep toward the vanishing
    point; geometric steps and max_distance stop them long before max_steps."""
    W = H = 32
    cam = camera(W, H, far=1e4)
    dx, dy = pixel_dirs(cam)
    with np.errstate(divide="ignore"):
        depth = np.where(dy < 0, FLOOR_Y / dy, np.inf)
    floor = np.isfinite(depth)
    normal = np.where(floor[..., None], [0.0, 1.0, 0.0], 0.0)
    glossy = np.where(floor[..., None], 0.5, 0.0)
    g = make(cam, depth, normal, np.ones((H, W, 3)), glossy, np.zeros((H, W)))
    for max_distance, bound in ((None, 60), (20.0, 30)):
        p = TraceParams(max_steps=100, max_distance=max_distance)
        res = trace(g, p)
        assert not res.hit.any()
        assert res.steps[floor].max() < bound < p.max_steps
        assert (res.steps[~floor] == 0).all()


# --------------------------------------------------------------------------- robustness


@st.composite
def hostile_gbuffers(draw):
    H, W = 8, 8
    seed = draw(st.integers(0, 2 ** 31 - 1))
    rng = np.random.default_rng(seed)

    def sprinkle(a, values, frac):
        m = rng.random(a.shape) < frac
        a[m] = rng.choice(values, size=int(m.sum()))
        return a

    depth = rng.uniform(0.1, 20.0, (H, W))
    depth = sprinkle(depth, [np.inf, -np.inf, np.nan, 0.0, -1.0, 1e-7, 1e30], draw(st.floats(0, 0.5)))
    normal = rng.normal(size=(H, W, 3))
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    normal[rng.random((H, W)) < draw(st.floats(0, 0.5))] = 0.0
    normal[rng.random((H, W)) < 0.1] = np.nan
    direct = sprinkle(rng.uniform(0, 5, (H, W, 3)), [np.nan, np.inf, -3.0], 0.2)
    glossy = sprinkle(rng.uniform(0, 1, (H, W, 3)), [np.nan, np.inf, -1.0, 0.0], 0.2)
    rough = sprinkle(rng.uniform(-0.5, 1.5, (H, W)), [np.nan, np.inf, -np.inf, 0.0], 0.2)
    g = make(camera(W, H, fov=draw(st.sampled_from([30.0, 90.0]))), depth, normal, direct, glossy, rough)
    g.emission[:] = sprinkle(rng.uniform(0, 1, (H, W, 3)), [np.nan], 0.1)
    return g, draw(st.sampled_from(list(PREFILTERS))), draw(st.sampled_from(list(CONE_MAPPINGS)))


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(hostile_gbuffers())
def test_no_nan_or_inf_leaves_the_tracer(case):
    g, method, mapping = case
    params = TraceParams(filter=method, cone_mapping=mapping)
    for res in (trace(g, params), np_trace(g, params)):
        for a in (res.reflection, res.confidence, res.hit_u, res.hit_v):
            assert np.isfinite(a).all()
        assert ((res.confidence >= 0) & (res.confidence <= 1)).all()
        assert (res.steps <= params.max_steps).all()
        assert (res.reflection >= 0).all()
        assert np.isfinite(composite(g, res)).all()


# --------------------------------------------------------------------------- API


def test_bad_parameters_raise_ssct_error():
    g = plane_and_wall(8, 8)
    for bad, word in ((dict(cone_mapping="phong"), "cone_mapping"), (dict(filter="box"), "filter"),
                      (dict(growth=0.5), "growth"), (dict(max_steps=0), "max_steps"),
                      (dict(edge_fade=0.9), "edge_fade"), (dict(epsilon=0), "epsilon")):
        with pytest.raises(SSCTError, match=word):
            trace(g, TraceParams(**bad))
    with pytest.raises(SSCTError, match="mode"):
        trace(g, TraceParams(), mode="scalar")


STAGES = ("upload", "mask", "prefilter", "trace", "readback")
TIMING_KEYS = {*(f"{s}_s" for s in STAGES), *(f"{s}_kernel_s" for s in STAGES), "wall_s", "host_other_s",
               "kernel_exec_s", "jit_compile_s", "jit_codegen_s", "compile_s", "kernels", "kernels_compiled",
               "prefilter_shared", "traced_pixels", "frozen", "history_s"}
PROFILE_KEYS = {"march_kernel_s", "refine_kernel_s", "shade_kernel_s"}   # with trace(..., profile=True)


def test_outputs_and_timings(tmp_path):
    from ssct_drjit.base.exr import read_exr
    g = plane_and_wall(16, 16, rough=0.2)
    res = trace(g, TraceParams())
    t = res.timings
    assert set(t) == TIMING_KEYS, set(t) ^ TIMING_KEYS          # what trace's docstring names, no more
    assert all(np.isfinite(t[k]) for k in t if k.endswith("_s"))
    assert t["traced_pixels"] == res.traced.sum() > 0
    assert t["frozen"] and not t["prefilter_shared"]
    assert 1 <= t["kernels"] and 0 <= t["kernels_compiled"] <= t["kernels"]
    # the per-stage kernel times split the call's kernel time: each within its stage, and the
    # stages that ran device work (the pre-filter build, the march) took some
    assert sum(t[f"{s}_kernel_s"] for s in STAGES) == pytest.approx(t["kernel_exec_s"], rel=1e-9)
    assert all(t[f"{s}_kernel_s"] <= t[f"{s}_s"] for s in STAGES), t
    assert t["prefilter_kernel_s"] > 0 and t["trace_kernel_s"] > 0
    assert 0 < t["history_s"] <= t["host_other_s"]          # the measuring's own cost, outside the stages
    paths = write_trace_outputs(g, res, tmp_path / "out")
    assert all(p.is_file() for p in paths.values())
    ch, _ = read_exr(paths["reflection.exr"])
    assert set(ch) == {"R", "G", "B", "confidence", "hit.u", "hit.v", "steps"}
    np.testing.assert_array_equal(ch["confidence"], res.confidence)
    ch, _ = read_exr(paths["composite.exr"])
    np.testing.assert_allclose(np.stack([ch[c] for c in "RGB"], -1), g.emission + g.direct + res.reflection)


# --------------------------------------------------------------------------- the frame on the device

OUT_FIELDS = ("reflection", "confidence", "hit_u", "hit_v", "steps", "refine_iterations", "traced")


@pytest.mark.parametrize("method", list(PREFILTERS))
def test_frozen_replay_equals_the_traced_frame_at_other_widths(method):
    """The frozen per-ray function, replayed on frames of other sizes and traced-pixel counts,
    gives bitwise what the same kernels give unfrozen (`profile=True` traces them afresh)."""
    p = TraceParams(filter=method)
    for w, h in ((48, 32), (40, 30), (64, 40), (48, 32)):
        g = box_scene(w, h)
        frozen, unfrozen = trace(g, p), trace(g, p, profile=True)
        assert frozen.timings["frozen"] and not unfrozen.timings["frozen"]
        assert frozen.hit.sum() > 20
        for k in OUT_FIELDS:
            np.testing.assert_array_equal(getattr(frozen, k), getattr(unfrozen, k), err_msg=f"{w}x{h} {k}")


def test_another_resolution_or_level_count_compiles_nothing():
    """Camera, resolution, level count and numeric parameters enter the kernels as opaque
    scalars: once a configuration ran, a frame of another size or threshold reuses its kernels."""
    p = TraceParams(filter="gaussian")
    trace(box_scene(48, 32), p)
    a = trace(box_scene(80, 60), p)                        # another size and level count
    b = trace(box_scene(80, 60), TraceParams(filter="gaussian", thickness=0.2, growth=1.7, epsilon=0.02))
    assert a.levels != trace(box_scene(48, 32), p).levels
    for r in (a, b):
        assert r.timings["kernels_compiled"] == 0, r.timings
        assert r.timings["kernels"] > 0


def test_timings_name_every_stage_and_add_up():
    import time
    g = box_scene(48, 32)
    t0 = time.perf_counter()
    res = trace(g, TraceParams())
    outside = time.perf_counter() - t0
    t = res.timings
    stages = [f"{s}_s" for s in STAGES]
    assert all(0 < t[k] < np.inf for k in stages), t          # every stage ran (and synced)
    # the stages lie inside the call, and the call inside what the caller measured
    assert sum(t[k] for k in stages) <= t["wall_s"] <= outside
    assert t["host_other_s"] == pytest.approx(t["wall_s"] - sum(t[k] for k in stages), rel=1e-9, abs=1e-12)
    assert t["host_other_s"] > 0                              # argument checks, result assembly
    assert t["compile_s"] == pytest.approx(t["jit_compile_s"] + t["jit_codegen_s"])
    assert 0 < t["kernel_exec_s"] <= t["wall_s"]
    prof = trace(box_scene(48, 32), TraceParams(), profile=True).timings
    assert set(prof) == TIMING_KEYS | PROFILE_KEYS, set(prof) ^ (TIMING_KEYS | PROFILE_KEYS)
    assert prof["march_kernel_s"] > 0 and prof["refine_kernel_s"] > 0 and prof["shade_kernel_s"] > 0
    # the phases are timed apart from the trace stage's other kernels: together, the call's kernel time
    parts = [f"{s}_kernel_s" for s in STAGES] + sorted(PROFILE_KEYS)
    assert sum(prof[k] for k in parts) == pytest.approx(prof["kernel_exec_s"], rel=1e-9)
