"""Path-traced glossy references (Mitsuba), converged to a stated noise level and cached.

The quantity is `reference.integrator.SSCTGlossyIntegrator`'s: one glossy bounce of direct light,
evaluated for the camera ray through each pixel centre (the GBuffer's ray), only at pixels
with a glossy lobe. Samples are drawn in independent batches; the per-pixel variance of the
mean is estimated from the spread of the batch means (as Mitsuba's render tests keep
variance images), and rendering stops when the relative standard error reaches the target
or the sample cap.
"""
from __future__ import annotations

import time
from dataclasses import asdict

import numpy as np

from ..base.variant import plugin_module
from ..gbuffer import GBuffer, path_sensor, pixel_centre_rays
from .batches import LAUNCH_SAMPLES_MAX, _Moments, _neighbour_mean, batch_sampler, plan_batches
from .params import REFERENCE_VERSION, REL_ERROR_EPS, Reference, ReferenceParams, noise_level


def render_reference(loaded, gbuffer: GBuffer, params: ReferenceParams | None = None,
                     progress=None) -> Reference:
    """Render the glossy reference of `loaded` at `gbuffer`'s camera (no cache).

    Every glossy pixel gets `min_batches` batches; then each round adds batches where they
    lower the noise level most (`params.adaptive`; else one batch to every pixel) until the
    noise level reaches the target or every pixel has `spp_max` samples. Each pixel keeps its
    own count, sum and sum of squares of batch means: its mean and variance of the mean are
    estimates from its own batches, whatever their number."""
    import drjit as dr
    import mitsuba as mi
    SSCTGlossyIntegrator = plugin_module(f"{__package__}.integrator").SSCTGlossyIntegrator
    params = (params or ReferenceParams()).validate()
    cam = gbuffer.camera
    H, W = gbuffer.height, gbuffer.width
    glossy = gbuffer.glossy_mask
    pixels = np.flatnonzero(glossy.ravel())
    n = len(pixels)
    props = mi.Properties()
    props["furnace"] = params.furnace
    props["direct_samples"] = params.direct_samples
    props["estimator"] = params.estimator
    integ = SSCTGlossyIntegrator(props)
    integ.set_screen(cam, gbuffer.depth, None if gbuffer.layer1 is None
                     else gbuffer.layer1.slab_back(cam, gbuffer.depth))
    sampler, sampler_name = batch_sampler(params)
    spb = params.spp_batch
    t0 = time.perf_counter()
    radiance_m, screen_m, ray_m = _Moments(n), _Moments(n), _Moments(n)
    onscreen_sum, lum_sum = np.zeros(n), np.zeros(n)
    max_batches = params.spp_max // spb
    rel, rounds, launch = np.inf, 0, 0
    mitsuba_s = 0.0

    def run(idx):
        """One batch for each entry of `idx` (glossy-pixel indices, repeats allowed)."""
        nonlocal launch, mitsuba_s
        step = max(1, LAUNCH_SAMPLES_MAX // spb)
        for lo in range(0, len(idx), step):
            part = idx[lo:lo + step]
            m = len(part)
            # an opaque seed: a literal one is compiled into the kernel, one compile per launch
            sampler.seed(dr.opaque(mi.UInt32, params.seed * 1_000_003 + launch), m * spb)
            launch += 1
            tk = time.perf_counter()
            L, _, aovs = integ.sample(loaded.scene, sampler, pixel_centre_rays(cam, pixels[part], spb))
            dr.eval(L, aovs)    # together: read one at a time, each re-ran the integrator (3x slower)
            L = _to_numpy3(L, m, spb)
            on = np.array(aovs[0], dtype=np.float64).reshape(m, spb, 1)
            on_ray = np.array(aovs[3], dtype=np.float64).reshape(m, spb, 1)
            on_lum = np.array(aovs[1], dtype=np.float64).reshape(m, spb).sum(1)
            lum = np.array(aovs[2], dtype=np.float64).reshape(m, spb).sum(1)
            mitsuba_s += time.perf_counter() - tk     # trace, compile, kernels, copy to numpy
            radiance_m.add(part, L.mean(axis=1))
            screen_m.add(part, (L * on).mean(axis=1))
            ray_m.add(part, (L * on_ray).mean(axis=1))
            onscreen_sum[:] += np.bincount(part, weights=on_lum, minlength=n)
            lum_sum[:] += np.bincount(part, weights=lum, minlength=n)

    if n:
        run(np.repeat(np.arange(n), params.min_batches))
        while True:
            rounds += 1
            mean, var = radiance_m.mean(), radiance_m.variance_of_mean()
            rel = noise_level(mean, var)
            if progress:
                progress(int(radiance_m.count.mean() * spb), rel)
            batches = radiance_m.count
            if rel <= params.target_rel_error or (batches >= max_batches).all():
                break
            if params.adaptive:
                bvar = _neighbour_mean(radiance_m.batch_variance().mean(1), pixels, H, W)
                goal = n * (params.target_rel_error * max(float(np.mean(mean)), REL_ERROR_EPS)) ** 2
                add = plan_batches(batches, bvar, goal, max_batches)
            else:
                add = (batches < max_batches).astype(np.int64)
            run(np.repeat(np.arange(n), add))
    radiance, variance, screen, screen_var, screen_ray = (np.zeros((H * W, 3)) for _ in range(5))
    onscreen, spp_map = np.zeros(H * W), np.zeros(H * W)
    if n:
        radiance[pixels] = radiance_m.mean()
        variance[pixels] = radiance_m.variance_of_mean()
        screen[pixels] = screen_m.mean()
        screen_var[pixels] = screen_m.variance_of_mean()
        screen_ray[pixels] = ray_m.mean()
        spp_map[pixels] = radiance_m.count * spb
        # radiance-weighted: the share of the pixel's reference radiance whose secondary hit is
        # on screen and visible (1 where the reference is black: nothing is missing there)
        onscreen[pixels] = np.where(lum_sum > 0, onscreen_sum / np.maximum(lum_sum, 1e-30), 1.0)
    render_s = time.perf_counter() - t0
    full = None
    if params.full_spp > 0:
        t1 = time.perf_counter()
        full = render_full(loaded, cam, params)
        full_s = time.perf_counter() - t1
    else:
        full_s = 0.0
    ref = Reference(radiance=radiance.reshape(H, W, 3).astype(np.float32),
                    variance=variance.reshape(H, W, 3).astype(np.float32),
                    onscreen=onscreen.reshape(H, W).astype(np.float32), glossy=glossy, full=full,
                    screen=screen.reshape(H, W, 3).astype(np.float32),
                    screen_variance=screen_var.reshape(H, W, 3).astype(np.float32),
                    screen_ray=screen_ray.reshape(H, W, 3).astype(np.float32),
                    spp=spp_map.reshape(H, W).astype(np.float32))
    counts = radiance_m.count * spb if n else np.zeros(1)
    ref.info = {"spp": int(counts.max()), "spp_mean": round(float(counts.mean()), 1),
                "spp_min": int(counts.min()), "samples": int(counts.sum()),
                "batches": int(counts.max()) // spb, "rounds": rounds, "launches": launch,
                "spp_batch": spb, "sampler": sampler_name, "direct_samples": params.direct_samples,
                "estimator": params.estimator,
                "seed": params.seed, "glossy_pixels": int(n), "pixels": int(H * W),
                "noise_level": None if not np.isfinite(rel) else rel,       # see noise_level()
                "target_rel_error": params.target_rel_error, "converged": bool(rel <= params.target_rel_error),
                "render_s": round(render_s, 3), "mitsuba_s": round(mitsuba_s, 3), "full_s": round(full_s, 3),
                "mitsuba": mi.__version__, "drjit": dr.__version__, "variant": mi.variant(),
                "scene": gbuffer.scene, "params": asdict(params), "version": REFERENCE_VERSION,
                "layers": gbuffer.layers}
    return ref


def render_fixed_spp(loaded, gbuffer: GBuffer, spp: int, seed: int = 0) -> np.ndarray:
    """Plain Monte Carlo estimate of the same glossy quantity at `spp` samples per glossy
    pixel (the equal-time baseline of bench/): HxWx3, evaluated (dr.eval) before returning."""
    import drjit as dr
    import mitsuba as mi
    SSCTGlossyIntegrator = plugin_module(f"{__package__}.integrator").SSCTGlossyIntegrator
    H, W = gbuffer.height, gbuffer.width
    pixels = np.flatnonzero(gbuffer.glossy_mask.ravel())
    out = np.zeros((H * W, 3), np.float32)
    if len(pixels) and spp > 0:
        integ = SSCTGlossyIntegrator(mi.Properties())
        sampler = mi.load_dict({"type": "independent", "sample_count": spp})
        sampler.seed(seed, len(pixels) * spp)
        ray = pixel_centre_rays(gbuffer.camera, pixels, spp)
        L, _, _ = integ.sample(loaded.scene, sampler, ray)
        L = mi.Color3f(L)
        dr.eval(L)
        out[pixels] = _to_numpy3(L, len(pixels), spp).mean(1)
    return out.reshape(H, W, 3)


def _to_numpy3(L, n, spp):
    import mitsuba as mi
    a = np.stack([np.array(mi.Float(L[i]), dtype=np.float64) for i in range(3)], axis=-1)
    return a.reshape(n, spp, 3)


def render_full(loaded, camera, params: ReferenceParams) -> np.ndarray:
    """Mitsuba's `path` image of the scene at the camera, for context (box filter)."""
    import mitsuba as mi
    sensor = path_sensor(camera, params.full_spp)
    integ = mi.load_dict({"type": "path", "max_depth": params.full_max_depth})
    img = mi.render(loaded.scene, sensor=sensor, integrator=integ, spp=params.full_spp,
                    seed=params.seed)
    return np.array(img, dtype=np.float32)[..., :3]
