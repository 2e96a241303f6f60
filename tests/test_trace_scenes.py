"""The `trace` stage on the built-in scenes: Dr.Jit vs numpy, the exact mirror, termination.

Every GBuffer is the committed one of its scene (tests/data/scene_gbuffers.npz, written by
`ssct thresholds update`: 64x64, direct 4 spp, albedos 8 spp, GGX alpha 0.1 where the scene has
roughness keys, `roughness-map` keeps its stripes), so the two tracers are compared on the same
input on every machine: a GBuffer rendered on another CPU moves its ties.
"""
import numpy as np
import pytest

import ssct_drjit

mi = ssct_drjit.use_variant()

from ssct_drjit.gbuffer import render_gbuffer  # noqa: E402
from ssct_drjit.testing.numpy_tracer import np_trace  # noqa: E402
from ssct_drjit.prefilter import PREFILTERS  # noqa: E402
from ssct_drjit.scenes import MARCH_SCENES, load_scene  # noqa: E402
from ssct_drjit.trace import CONE_MAPPINGS, TraceParams, trace  # noqa: E402

W = H = 64
ROUGHNESS = 0.1
# Hit flags may differ where a float32 comparison (z_ray > z_scene, the thickness slab, the
# epsilon test) is decided by an ulp: Dr.Jit's tan/atan/log2 are its own polynomial
# approximations, not numpy's, so the cone's MIP level and hence the sampled depth can
# differ in the last bit. Measured: 0 mismatches on every scene and combination.
MAX_TIE_FRACTION = 0.005
REL_TOL = 1e-4
# On common hits the radiance agrees to REL_TOL relative, except at "ill-conditioned"
# pixels: the two tracers' hit points agree to float32 precision (|du|, |dv| < 1e-4 px;
# measured <= 1.2e-5 px) but the radiance there changes by > 1e4 x its value per pixel
# (a tiny value next to a bright one, or the edge fade close to the border), so an ulp
# of hit position is > 1e-4 relative. Measured: at most 2 such pixels per combination
# (corridor, roughness-map), worst 3.0e-4 relative; they must stay below ILL_REL_TOL.
# The refinement's early stop (bracket < REFINE_MIN_PX = 1/256 px and < epsilon/256 of z) is
# itself a float32 comparison: where it ties, one tracer halves once more, so the hit points
# can differ by up to 2/256 px there (measured 0.005 px, 1.3e-3 relative, 1 pixel of 4096).
# The min-depth pyramid walk (first_hit, march 'hiz') computes cell exits in float32 in both
# tracers, Dr.Jit with fused multiply-adds: the bisection can start from brackets a few ulps
# apart, with the same effect (measured 0.002 px, 5.5e-3 relative, 1 pixel of 1138).
# veach-plates' smallest light (radius 1/30, radiance 900, on black) changes the reflection by
# ~1e4 x per pixel: there 0.004 px is 2.8e-3 relative. Measured (python bench/isa_tolerances.py
# --child F, on the committed GBuffers; the Dr.Jit side is bitwise the same under every LLVM
# target since the kernels use `exact`, bench/results/isa_tolerances.md): at most 4 such pixels
# of 177 hits (veach-plates, Gaussian pyramid, ggx-energy, hiz), 8 of 1143 (0.70%: spheres,
# Gaussian stack, ggx-energy, hiz); worst pixel 0.0077 px (the refinement tie's 2/256 bound) and
# 2.2e-2 relative (veach-plates, Gaussian stack, 'roughness', hiz). Allowed: 2x the
# largest measured count and share (numpy's own float32 functions may differ on another CPU).
ILL_UV_TOL = 2.0 / 256.0
ILL_REL_TOL = 5e-2
MIN_ILL_ALLOWED = 8
MAX_ILL_FRACTION = 0.014


@pytest.fixture(scope="module")
def gbuffers(mi):
    from ssct_drjit.ci.case_inputs import SCENES_RES, SCENES_ROUGHNESS, scene_gbuffer
    assert SCENES_RES == (W, H) and SCENES_ROUGHNESS == ROUGHNESS
    return scene_gbuffer


def compare_tracers(a, b):
    """Hit-mask mismatches and per-pixel relative radiance error on common hits."""
    mismatch = int(((a.hit != b.hit) & a.traced).sum())
    both = a.hit & b.hit
    rel = (np.abs(a.reflection - b.reflection).max(-1)
           / np.maximum(np.abs(b.reflection).max(-1), 1e-30))
    duv = np.maximum(np.abs(a.hit_u - b.hit_u), np.abs(a.hit_v - b.hit_v))
    return mismatch, both, np.where(both, rel, 0.0), np.where(both, duv, 0.0)


@pytest.mark.parametrize("march", ["growing", "hiz"])
@pytest.mark.parametrize("mapping", list(CONE_MAPPINGS))
@pytest.mark.parametrize("method", list(PREFILTERS))
@pytest.mark.parametrize("scene", MARCH_SCENES)
def test_drjit_matches_numpy_on_builtin_scene(gbuffers, scene, method, mapping, march):
    g = gbuffers(scene)
    params = TraceParams(filter=method, cone_mapping=mapping, march=march)
    got, want = trace(g, params), np_trace(g, params)
    np.testing.assert_array_equal(got.traced, want.traced)
    assert got.levels <= got.levels_full == want.levels > 1   # the tracer builds only the levels it can reach
    assert got.hit.sum() >= 50, f"{scene}: only {got.hit.sum()} hits, the comparison is weak"
    mismatch, both, rel, duv = compare_tracers(got, want)
    n = int(got.traced.sum())
    assert mismatch <= MAX_TIE_FRACTION * n, f"{scene}: {mismatch} of {n} hit flags differ"
    assert ((got.steps != want.steps) & got.traced).sum() <= MAX_TIE_FRACTION * n
    ill = both & (rel >= REL_TOL)
    assert ill.sum() <= max(MIN_ILL_ALLOWED, MAX_ILL_FRACTION * both.sum()), f"{scene}: {ill.sum()} pixels > {REL_TOL}"
    assert (duv[ill] < ILL_UV_TOL).all() and (rel[ill] < ILL_REL_TOL).all(), \
        f"{scene}: max rel {rel.max():.3g}, hit positions differ by {duv[ill].max() if ill.any() else 0:.3g} px"
    well = both & ~ill
    np.testing.assert_allclose(got.confidence[well], want.confidence[well], rtol=1e-3, atol=1e-6)
    assert duv[both].max() < 1e-2


# --------------------------------------------------------------------------- exact mirror

WALL_Z, WALL_HALF_X, WALL_HEIGHT = -3.0, 1.6, 2.0   # scenes.scene_mirror_wall, world space
SEAM_BAND_PX = 1.5


def _wall_outline_px(cam, n=2001):
    """Densely sampled screen-space outline (pixels) of the wall rectangle; its bottom edge
    is the floor/wall seam, the other three its silhouette against the empty background."""
    x0, x1, y0, y1 = -WALL_HALF_X, WALL_HALF_X, 0.0, WALL_HEIGHT
    s = np.linspace(0.0, 1.0, n)[:, None]
    pts = []
    for a, b in (((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))):
        xy = np.array(a) * (1 - s) + np.array(b) * s
        pts.append(np.concatenate([xy, np.full((n, 1), WALL_Z)], axis=1))
    return cam.view_to_pixel(cam.world_to_view_points(np.concatenate(pts)))


def test_mirror_wall_equals_the_exact_mirror_reflection():
    """alpha 0: SSCT == Mitsuba's own mirror bounce (SSCTGlossyIntegrator, deterministic here:
    delta floor lobe, directional light only, diffuse wall) over pixels whose mirror point is
    on screen and visible, except those whose mirror point lies within 1.5 px of the
    floor/wall seam or of the wall's silhouette (a screen-space bilinear lookup mixes the
    wall with floor or background there). Measured relMSE 5.6e-6, 620 of 780 pixels kept."""
    from ssct_drjit.reference import ReferenceParams, render_reference
    loaded = load_scene("mirror-wall", roughness=0.0)
    g = render_gbuffer(loaded, W, H, direct_spp=4, albedo_spp=8)
    ref = render_reference(loaded, g, ReferenceParams(spp_batch=1, min_batches=2, spp_max=2,
                                                      full_spp=0))
    res = trace(g, TraceParams(edge_fade=0.0))
    assert res.levels == 1
    cam = g.camera
    # the mirror point, from the scene geometry: reflect the camera ray about the floor y = 0
    P = cam.view_to_world(np.where(g.surface_mask[..., None], g.view_positions(), 0.0))
    d = P - cam.origin
    r = d * np.array([1.0, -1.0, 1.0])
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (WALL_Z - P[..., 2]) / r[..., 2]
        Q = P + t[..., None] * r
    on_wall = (t > 0) & (np.abs(Q[..., 0]) <= WALL_HALF_X) & (Q[..., 1] >= 0) & (Q[..., 1] <= WALL_HEIGHT)
    uv = cam.view_to_pixel(cam.world_to_view_points(np.where(on_wall[..., None], Q, 0.0)))
    outline = _wall_outline_px(cam)
    dist = np.full((H, W), np.inf)
    for i in range(H):   # per row keeps the (pixels x outline) distance table small
        dist[i] = np.linalg.norm(uv[i, :, None, :] - outline[None], axis=-1).min(-1)
    onscreen = g.glossy_mask & (ref.onscreen > 0.5) & (ref.radiance.max(-1) > 0)   # mirror point on screen (and lit)
    sel = onscreen & on_wall & (dist > SEAM_BAND_PX)
    assert sel.sum() > 0.7 * onscreen.sum() and sel.sum() > 500
    assert res.hit[sel].all()
    want, got = ref.radiance[sel].astype(np.float64), res.reflection[sel].astype(np.float64)
    assert want.min() > 0.05
    rel_mse = np.mean((got - want) ** 2) / np.mean(want ** 2)
    assert rel_mse < 1e-3, rel_mse
    np.testing.assert_allclose(res.hit_u[sel], uv[sel][:, 0], atol=1e-2)
    np.testing.assert_allclose(res.hit_v[sel], uv[sel][:, 1], atol=1e-2)


# --------------------------------------------------------------------------- termination


def _step_schedule(g, params):
    """Per pixel (float64, independent of the tracer): ray origin P, mirror direction R and the
    march parameters t_1 .. t_max_steps of `trace`'s documented step rule."""
    P = g.view_positions()
    with np.errstate(invalid="ignore", divide="ignore"):
        V = P / np.linalg.norm(P, axis=-1, keepdims=True)
        N = g.normal / np.linalg.norm(g.normal, axis=-1, keepdims=True)
        N = np.where((np.sum(N * -V, -1) < 0)[..., None], -N, N)
        R = V - 2 * np.sum(V * N, -1)[..., None] * N
        cam = g.camera
        focal = cam.width / (2 * cam.tan_half_fov_x)
        dxy = np.hypot(R[..., 0] * P[..., 2] - P[..., 0] * R[..., 2], R[..., 1] * P[..., 2] - P[..., 1] * R[..., 2])
        step0 = params.initial_step_px / np.maximum(focal * dxy / P[..., 2] ** 2, 1e-8)
    k = np.arange(params.max_steps)
    t = step0[..., None] * np.cumsum(params.growth ** k)          # H x W x max_steps
    return P, R, t


def _first_exit(g, params, P, R, t, max_t):
    """1-based index of the first march position off screen, before the near plane, past
    the far plane or past max_t (max_steps + 1 if none)."""
    cam = g.camera
    Q = P[..., None, :] + t[..., None] * R[..., None, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        uv = cam.view_to_pixel(Q)
    z = Q[..., 2]
    inside = ((z > cam.near_clip) & (z <= cam.far_clip) & (uv[..., 0] >= 0) & (uv[..., 0] < cam.width)
              & (uv[..., 1] >= 0) & (uv[..., 1] < cam.height) & (t <= max_t))
    out = ~inside
    return np.where(out.any(-1), out.argmax(-1) + 1, params.max_steps + 1)


@pytest.mark.parametrize("scene,max_distance", [("look-down", None), ("cbox-glossy", None),
                                                ("corridor", None), ("corridor", 20.0)])
def test_rays_stop_at_the_first_step_off_screen(gbuffers, scene, max_distance):
    """No ray marches past the first position that is off screen / behind the near plane /
    beyond max_distance (so a ray whose first step leaves the screen, e.g. one reflected back
    toward the camera, takes exactly 1 step and is not hit), and in the corridor (depth to
    42 m, far clip 200 m) rays creeping toward the vanishing point stop long before max_steps.
    A boundary tie (float32 vs this float64 schedule) may cost one step on <= 0.5% of rays."""
    g = gbuffers(scene)
    # the schedule as written: the first-hit walk re-marches inside steps (tests/test_first_hit.py)
    params = TraceParams(max_distance=max_distance, first_hit=False)
    res = trace(g, params)
    m = res.traced
    P, R, t = _step_schedule(g, params)
    max_t = max_distance if max_distance is not None else g.camera.far_clip
    n_exit = _first_exit(g, params, P, R, t, max_t)
    over = m & (res.steps.astype(int) > n_exit)
    assert over.sum() <= 0.005 * m.sum() and (res.steps.astype(int) <= n_exit + 1)[m].all()
    first_off = m & (n_exit == 1)
    assert (res.steps[first_off] == 1).all() and not res.hit[first_off].any()
    assert (res.steps[~m] == 0).all()
    assert res.steps[m].max() < params.max_steps
    if scene == "corridor":
        # toward the vanishing point: rays that stay on screen until the far clip or
        # max_distance ends them (not the screen edge, not a hit, not max_steps)
        n_dist = np.where((t > max_t).any(-1), (t > max_t).argmax(-1) + 1, params.max_steps + 1)
        n_screen = _first_exit(g, params, P, R, t, np.inf)
        bounded = m & ~res.hit & (n_dist < n_screen)
        assert bounded.sum() >= 20
        assert (res.steps[bounded].astype(int) <= n_dist[bounded] + 1).all()
        assert res.steps[bounded].max() < params.max_steps // 2
    if scene == "look-down":
        assert first_off.sum() > 0
