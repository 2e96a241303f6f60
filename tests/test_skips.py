"""Skips (issue 7): what a frame does not need is not computed, and the results do not change.

Pixels (min_f0, max_roughness, compaction), pre-filter levels (the widest cone's reach),
channels, refinement of lanes without a crossing, early exits, a shared pre-filter in sweeps.
No timings here: bench/skips.py measures the savings.
"""
import numpy as np
import pytest

import ssct_drjit
from ssct_drjit import SSCTError

mi = ssct_drjit.use_variant()

from ssct_drjit import prefilter as pf  # noqa: E402
from ssct_drjit import trace as tr  # noqa: E402
from ssct_drjit.gbuffer import render_gbuffer  # noqa: E402
from ssct_drjit.testing.numpy_tracer import np_trace  # noqa: E402
from ssct_drjit.scenes import BUILTIN, MARCH_SCENES, load_scene  # noqa: E402
from ssct_drjit.trace import TraceParams, levels_needed, trace  # noqa: E402
from scene_cache import builtin_gbuffer  # noqa: E402
from synthetic import box_scene, camera, facing_wall, plane_and_wall  # noqa: E402

OUTPUTS = ("reflection", "confidence", "hit_u", "hit_v", "steps", "refine_iterations")


def assert_same_on(a, b, sel):
    """Every output of trace results `a` and `b` is bitwise equal on the pixels `sel`."""
    for k in OUTPUTS:
        np.testing.assert_array_equal(getattr(a, k)[sel], getattr(b, k)[sel], err_msg=k)


def with_f0(g, f0_of_pixel):
    g.f0 = np.repeat(f0_of_pixel[..., None], 3, axis=-1).astype(np.float32)
    return g


# --------------------------------------------------------------------------- pixels


def test_min_f0_skips_dim_pixels_and_keeps_the_others_identical():
    g = box_scene(48, 32)
    iy, ix = np.indices(g.depth.shape)
    g = with_f0(g, np.where((ix + iy) % 3 == 0, 0.02, 0.5))      # every third pixel dim
    full = trace(g, TraceParams())
    skip = trace(g, TraceParams(min_f0=0.04))
    assert full.traced.sum() > 100
    np.testing.assert_array_equal(skip.traced, full.traced & (g.f0.max(-1) > 0.04))
    assert skip.traced.sum() < 0.75 * full.traced.sum()
    assert_same_on(skip, full, skip.traced)
    assert not skip.reflection[~skip.traced].any() and (skip.steps[~skip.traced] == 0).all()
    assert skip.timings["traced_pixels"] == skip.traced.sum()
    # the numpy reference applies the same skip
    np.testing.assert_array_equal(np_trace(g, TraceParams(min_f0=0.04)).traced, skip.traced)


def test_min_f0_default_is_off():
    g = box_scene(24, 16)                       # f0 = 0 everywhere in the synthetic GBuffers
    assert trace(g, TraceParams()).traced.sum() == tr.traced_mask(g).sum() > 0


def test_max_roughness_skips_rough_pixels_and_keeps_the_others_identical():
    g = box_scene(48, 32, rough_scale=0.6)
    full = trace(g, TraceParams())
    skip = trace(g, TraceParams(max_roughness=0.3))
    rough = g.roughness
    np.testing.assert_array_equal(skip.traced, full.traced & (rough <= 0.3))
    assert 0.2 * full.traced.sum() < skip.traced.sum() < 0.8 * full.traced.sum()
    assert_same_on(skip, full, skip.traced)
    assert skip.levels <= full.levels            # narrower widest cone: fewer levels


@pytest.mark.parametrize("bad", [dict(min_f0=-0.1), dict(min_f0=float("nan")), dict(max_roughness=-1.0)])
def test_bad_skip_parameters_raise(bad):
    with pytest.raises(SSCTError, match=next(iter(bad))):
        trace(box_scene(8, 8), TraceParams(**bad))


def test_only_traced_pixels_are_marched():
    """Compaction: the march kernel's width is the traced count, not the frame's."""
    g = box_scene(48, 32)
    res = trace(g, TraceParams())
    assert res.timings["traced_pixels"] == res.traced.sum() < res.traced.size


# --------------------------------------------------------------------------- levels

LEVEL_ROUGHNESS = 0.03


@pytest.fixture(scope="module")
def builtin_48(mi):
    return lambda name: builtin_gbuffer(name, 48, 48, LEVEL_ROUGHNESS, direct_spp=2, albedo_spp=4)


@pytest.mark.parametrize("method", list(pf.PREFILTERS))
@pytest.mark.parametrize("scene", MARCH_SCENES)
def test_needed_levels_give_the_full_pyramids_results(builtin_48, scene, method):
    g = builtin_48(scene)
    p = TraceParams(filter=method)
    got = trace(g, p)
    full = trace(g, p, prefiltered=pf.build_prefilter(g, method, None, channels=tr.TRACE_CHANNELS))
    assert got.levels == got.levels_needed == levels_needed(g, p) <= got.levels_full == full.levels
    assert full.levels_needed == got.levels_needed
    assert got.hit.sum() > 20
    assert_same_on(got, full, np.ones(got.traced.shape, bool))
    if BUILTIN[scene].roughness_keys and scene != "look-down":
        assert got.levels < got.levels_full, "alpha 0.03 should not reach the 1x1 level at 48x48"


def test_level_bound_with_max_distance_and_mirrors():
    g = plane_and_wall(48, 48, rough=0.05)
    far = levels_needed(g, TraceParams())
    near = levels_needed(g, TraceParams(max_distance=0.5))
    assert 1 < near < far <= pf.max_levels(48, 48)
    for md in (None, 0.5):
        p = TraceParams(max_distance=md)
        a = trace(g, p)
        b = trace(g, p, prefiltered=pf.build_prefilter(g, "mip", None, channels=tr.TRACE_CHANNELS))
        assert_same_on(a, b, np.ones(a.traced.shape, bool))
    assert levels_needed(plane_and_wall(16, 16, rough=0.0)) == 1        # rays: level 0 only
    assert trace(g, TraceParams(levels=2)).levels == 2                   # the cap still caps


def test_only_the_read_channels_are_built(monkeypatch):
    seen = []
    real = pf.prefilter_device

    def spy(planes, height, width, method, levels, precision="float32", depth_filter="plain"):
        seen.append(tuple(planes))
        return real(planes, height, width, method, levels, precision, depth_filter)
    monkeypatch.setattr(pf, "prefilter_device", spy)
    res = trace(box_scene(24, 16), TraceParams())
    assert seen == [("depth", "normal", "direct")] and res.traced.any()


# --------------------------------------------------------------------------- shared pre-filter


def test_shared_prefilter_gives_identical_results_and_is_validated():
    g = box_scene(48, 32)
    shared = pf.build_prefilter(g, "gaussian", levels_needed(g, TraceParams(filter="gaussian")),
                                channels=tr.TRACE_CHANNELS)
    for mapping in tr.CONE_MAPPINGS:
        p = TraceParams(filter="gaussian", cone_mapping=mapping)
        a, b = trace(g, p), trace(g, p, prefiltered=shared)
        assert_same_on(a, b, np.ones(a.traced.shape, bool))
        assert b.timings["prefilter_shared"] and not a.timings["prefilter_shared"]
    p = TraceParams(filter="gaussian")
    with pytest.raises(SSCTError, match="filter"):
        trace(g, TraceParams(filter="mip"), prefiltered=shared)
    with pytest.raises(SSCTError, match="size"):
        trace(box_scene(24, 16), p, prefiltered=shared)
    with pytest.raises(SSCTError, match="levels"):
        trace(g, p, prefiltered=pf.build_prefilter(g, "gaussian", 1, channels=tr.TRACE_CHANNELS))
    with pytest.raises(SSCTError, match="levels=2 needs exactly 2"):
        trace(g, TraceParams(filter="gaussian", levels=2), prefiltered=shared)
    with pytest.raises(SSCTError, match="channels"):
        trace(g, p, prefiltered=pf.build_prefilter(g, "gaussian", None, channels=("depth",)))
    other = box_scene(48, 32)
    other.depth = other.depth * 1.01
    with pytest.raises(SSCTError, match="depth differs"):
        trace(other, p, prefiltered=shared)


@pytest.mark.slow       # reference renders / Dask infrastructure: `make test-all` (CI) runs it
def test_sweep_shares_one_prefilter_per_filter(tmp_path):
    import pandas as pd
    from ssct_drjit.sweeps import run_sweep
    from ssct_drjit.sweeps import load_config
    from sweep_configs import write_sweep
    cfg = write_sweep(tmp_path, filename="share.toml", name="share", metrics=["rmse"], masks=["glossy"],
                      grid={"roughness": [0.1], "filters": ["mip", "gaussian"], "cone_mappings": ["ggx-energy", "roughness"],
                            "res": ["16x12"]},
                      quality={"max_steps": [50, 100]}, gbuffer={"direct_spp": 2, "albedo_spp": 4},
                      reference={"target_rel_error": 0.5, "spp_max": 16, "spp_batch": 4, "full_spp": 0})
    sweep = load_config(cfg)
    df = pd.read_parquet(run_sweep(sweep, tmp_path / "out", cache_dir=tmp_path / "cache", progress=False))
    assert len(df) == 8
    for flt, rows in df.groupby("filter"):
        assert rows["prefilter_shared"].sum() == 3          # built once, reused 3 times
        assert (rows["prefilter_s"] > 0).sum() == 1
    # the shared pre-filter changes nothing: same error as a trace that builds its own
    from ssct_drjit.reference import get_reference
    g = render_gbuffer(load_scene("spheres", roughness=0.1), 16, 12, direct_spp=2, albedo_spp=4)
    ref, cached = get_reference(load_scene("spheres", roughness=0.1), g,
                                __import__("ssct_drjit.reference", fromlist=["x"]).ReferenceParams(
                                    target_rel_error=0.5, spp_max=16, spp_batch=4, full_spp=0),
                                cache_dir=tmp_path / "cache")
    assert cached
    for _, row in df.iterrows():
        res = trace(g, TraceParams(filter=row["filter"], cone_mapping=row["cone_mapping"],
                                   max_steps=int(row["max_steps"])))
        err = np.sqrt(np.mean((res.reflection[ref.glossy] - ref.radiance[ref.glossy]) ** 2))
        assert row["value"] == pytest.approx(err, rel=1e-5, abs=1e-9)


# --------------------------------------------------------------------------- rays


@pytest.mark.parametrize("mode", tr.MODES)
def test_lanes_without_a_crossing_do_not_refine(mode):
    g = box_scene(48, 32)
    p = TraceParams(refine_steps=30)
    res = trace(g, p, mode=mode)
    it = res.refine_iterations
    assert (it[~res.traced] == 0).all()
    assert (it[res.hit] >= 1).all()                         # every accepted hit was searched
    assert (it[res.traced & ~res.hit] == 0).any()            # misses without any candidate
    assert (it <= p.refine_steps * (p.max_rejections + 1)).all()
    # a wall reflecting every ray toward the camera: no crossing, no refinement at all
    res = trace(facing_wall(16, 16), p, mode=mode)
    assert res.traced.all() and not res.refine_iterations.any()


def test_refinement_stops_below_the_depth_buffer_resolution(monkeypatch):
    """The bisection stops once its bracket moves the projection by < REFINE_MIN_PX pixels:
    far fewer iterations, and the hits differ from a full 30-step search by less than that."""
    from ssct_drjit.testing import numpy_tracer
    from ssct_drjit.trace import constants as trace_params     # what the kernels read
    assert numpy_tracer.REFINE_MIN_PX == trace_params.REFINE_MIN_PX
    assert numpy_tracer.REFINE_MIN_DEPTH == trace_params.REFINE_MIN_DEPTH
    g = box_scene(64, 48)
    p = TraceParams(refine_steps=30)
    early = trace(g, p)
    bracket_px = trace_params.REFINE_MIN_PX
    monkeypatch.setattr(trace_params, "REFINE_MIN_PX", 0.0)
    monkeypatch.setattr(trace_params, "REFINE_MIN_DEPTH", 0.0)
    full = trace(g, p)
    assert early.hit.sum() > 100 and (early.hit == full.hit).mean() > 0.999
    both = early.hit & full.hit
    assert early.refine_iterations[both].mean() < 0.7 * full.refine_iterations[both].mean()
    du = np.hypot(early.hit_u[both] - full.hit_u[both], early.hit_v[both] - full.hit_v[both])
    assert np.quantile(du, 0.99) < 2 * bracket_px


def test_rays_beyond_the_far_clip_stop():
    """Floor in front of a wall that lies beyond the far clip: rays toward the wall stop at
    z > far, never hit it, and take fewer steps than with the wall inside the clip."""
    inside = plane_and_wall(32, 32)
    beyond = plane_and_wall(32, 32)
    beyond.camera = camera(32, 32, far=3.0)
    beyond.depth = np.where(beyond.depth < 3.0, beyond.depth, np.inf).astype(np.float32)
    p = TraceParams(max_steps=100)
    a, b = trace(inside, p), trace(beyond, p)
    floor = b.traced
    assert floor.sum() > 100 and a.hit[floor].mean() > 0.5
    assert not b.hit.any()
    assert b.steps[floor].max() < 40 < p.max_steps
    np.testing.assert_array_equal(b.steps, np_trace(beyond, p).steps)
