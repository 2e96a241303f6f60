"""The reference's Mitsuba integrator (`ssct_glossy`), registered with Mitsuba by `use_variant`."""
from __future__ import annotations

import drjit as dr
import mitsuba as mi

from ..optics.lobes import direct_integrator, glossy_context

SPLIT_MAX = 16      # emitters the 'split' estimator samples each; a scene with more uses 'direct'


def balance(p, q):
    """The balance heuristic's weight of a sample drawn with pdf p beside a strategy of pdf q
    (one sample each)."""
    return p / (p + q)


class SSCTGlossyIntegrator(mi.SamplingIntegrator):
    """Path-traced reference of what SSCT approximates: one glossy bounce of direct light.

        L_glossy(x, wo) = integral of f_glossy(x, wi, wo) L_direct(x', -wi) cos over the glossy
                          (+ delta) reflection lobe,

    where x' is the surface hit from x along wi and L_direct(x') is Mitsuba's `direct`
    estimate there (emitter + BSDF sampling, MIS) minus x''s emission: no emission, no
    further bounces, the GBuffer's `direct` seen from another direction. One lobe sample
    per call; rays that leave the scene contribute 0 (the GBuffer's `direct` is 0 on sky).

    Properties: `furnace` (bool, False): test-only switch, L_direct := 1 for every secondary
    ray, so the estimate is the lobe's directional albedo. `direct_samples` (int, 1): calls of
    `direct` at x' averaged (each one emitter + one BSDF sample): less noise at x' for the
    price of three rays each, the same expectation. `estimator` (str, 'direct' here, 'split' in
    `ReferenceParams`): how L_direct
    at x' is estimated: 'direct' (Mitsuba's, one emitter chosen at random) or 'split' (every
    emitter sampled, `_direct_split`); the same expectation (tests/test_reference_estimators.py).
    AOVs: `onscreen` (1 when x' projects inside the frame and is the surface the GBuffer
    sees there, or its second layer where that closes a slab, within `depth_tolerance`
    relative; needs `set_screen`), and the sample's
    luminance with (`onscreen_lum`) and without (`lum`) that flag.
    """

    def __init__(self, props):
        super().__init__(props)
        self.furnace = bool(props.get("furnace", False))
        self.depth_tolerance = float(props.get("depth_tolerance", 0.01))
        self.direct_samples = int(props.get("direct_samples", 1))
        self.estimator = str(props.get("estimator", "direct"))
        self._direct = None                      # made on first use (see SSCTGBufferIntegrator.helpers)
        self.screen = None

    def set_screen(self, camera, depth, depth1=None):
        """Give the camera (camera.Camera) and GBuffer depth (HxW view z) for `onscreen`;
        `depth1` (HxW, +inf where none): a second layer's depth the tracer can hit too
        (`gbuffer.Layer1.slab_back`), so a secondary hit there counts as on screen."""
        import numpy as np
        d1 = None if depth1 is None else mi.Float(
            np.where(np.isfinite(depth1), depth1, -1.0).astype(np.float32).ravel())
        self.screen = dict(depth1=d1, origin=mi.Point3f(*[float(c) for c in camera.origin]),
            near=float(camera.near_clip),
            world_to_view=mi.Transform4f(np.linalg.inv(camera.to_world).tolist()),
            tan_x=float(camera.tan_half_fov_x), tan_y=float(camera.tan_half_fov_y),
            width=int(camera.width), height=int(camera.height),
            depth=mi.Float(np.where(np.isfinite(depth), depth, -1.0).astype(np.float32).ravel()))

    def aov_names(self):
        # on-screen flag, and the luminance of the sample with and without that flag (for the
        # radiance-weighted on-screen share the reference driver reports); the camera-visibility
        # flag of an independent test (a shadow ray from the camera), to check the first
        return ["onscreen", "onscreen_lum", "lum", "onscreen_ray"]

    def to_string(self):
        return f"SSCTGlossyIntegrator[furnace={self.furnace}, direct_samples={self.direct_samples}]"

    def _onscreen(self, si2, hit):
        """1 where the secondary hit x' is the surface the GBuffer shows at x''s projection: the
        depth at the nearest pixel or at one of the 2x2 pixels around it (a bilinear lookup's
        texels: at a silhouette or seam the nearest one may show the other surface), or the
        depth of the plane through them (1/z interpolated bilinearly: exact on a plane, even at
        grazing angles where every pixel's depth is far off), is within `depth_tolerance` x z
        of x''s (layer 1 too where the GBuffer has it). Measured against a shadow ray from the
        camera (`_onscreen_ray`): tests/test_budget.py."""
        if self.screen is None:
            return mi.Float(0.0)
        s = self.screen
        p = s["world_to_view"] @ si2.p
        z = p.z
        W, H = s["width"], s["height"]
        u = 0.5 * (1.0 - p.x / (z * s["tan_x"])) * W
        v = 0.5 * (1.0 - p.y / (z * s["tan_y"])) * H
        inside = hit & (z > 0) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
        tol = self.depth_tolerance * z
        col = mi.Int32(dr.clip(mi.Int32(dr.floor(u)), 0, W - 1))
        row = mi.Int32(dr.clip(mi.Int32(dr.floor(v)), 0, H - 1))
        x0 = mi.Int32(dr.floor(u - 0.5))
        y0 = mi.Int32(dr.floor(v - 0.5))
        fx, fy = u - 0.5 - mi.Float(x0), v - 0.5 - mi.Float(y0)
        same = mi.Bool(False)
        for name in ("depth", "depth1"):
            buf = s[name]
            if buf is None:
                continue
            seen = dr.gather(mi.Float, buf, mi.UInt32(row * W + col), inside)
            same |= inside & (seen > 0) & (dr.abs(seen - z) <= tol)
            inv, valid = mi.Float(0.0), mi.Bool(inside)
            for dy, dx, w in ((0, 0, (1 - fx) * (1 - fy)), (0, 1, fx * (1 - fy)),
                              (1, 0, (1 - fx) * fy), (1, 1, fx * fy)):
                idx = (mi.UInt32(dr.clip(y0 + dy, 0, H - 1) * W + dr.clip(x0 + dx, 0, W - 1)))
                d = dr.gather(mi.Float, buf, idx, inside)
                same |= inside & (d > 0) & (dr.abs(d - z) <= tol)
                valid &= d > 0
                inv += w * dr.rcp(dr.maximum(d, 1e-30))
            same |= valid & (dr.abs(dr.rcp(inv) - z) <= tol)
        return dr.select(same, 1.0, 0.0)

    def _onscreen_ray(self, scene, si2, hit):
        """1 where the secondary hit x' is in the frame and seen from the camera: a shadow ray
        from the camera's origin to x' is unoccluded (independent of the GBuffer's depth)."""
        if self.screen is None:
            return mi.Float(0.0)
        s = self.screen
        p = s["world_to_view"] @ si2.p
        z = p.z
        u = 0.5 * (1.0 - p.x / (z * s["tan_x"])) * s["width"]
        v = 0.5 * (1.0 - p.y / (z * s["tan_y"])) * s["height"]
        inside = hit & (z > s["near"]) & (u >= 0) & (u < s["width"]) & (v >= 0) & (v < s["height"])
        to_hit = si2.p - s["origin"]
        dist = dr.norm(to_hit)
        shadow = mi.Ray3f(s["origin"], to_hit / dist)
        shadow.maxt = dist * (1.0 - 1e-4)           # stop short of x' itself
        blocked = scene.ray_test(shadow, inside)
        return dr.select(inside & ~blocked, 1.0, 0.0)

    def l_direct(self, scene, sampler, ray, medium=None, active=True):
        """L_direct at the surface x' that `ray` hits, toward the ray's origin, by the
        `estimator`: 'split' (`_direct_split`) where the scene has at most SPLIT_MAX emitters,
        else 'direct': the mean of `direct_samples` calls of Mitsuba's `direct` (one emitter and
        one BSDF sample each, MIS) minus x''s emission. Returns (L, si, hit)."""
        si = scene.ray_intersect(ray, active)
        hit = mi.Bool(active) & si.is_valid()
        if self.estimator == "split" and 0 < len(scene.emitters()) <= SPLIT_MAX:
            L = mi.Spectrum(0.0)
            for _ in range(self.direct_samples):
                L += self._direct_split(scene, sampler, si, hit)
            return dr.select(hit, L / self.direct_samples, 0.0), si, hit
        if self._direct is None:
            self._direct = direct_integrator()
        L = mi.Spectrum(0.0)
        for _ in range(self.direct_samples):      # unrolled: a handful of calls
            L += mi.Spectrum(self._direct.sample(scene, sampler, ray, medium, hit)[0])
        L = L / self.direct_samples
        emission = mi.Spectrum(si.emitter(scene, hit).eval(si, hit))
        return dr.select(hit, dr.maximum(mi.Spectrum(L) - emission, 0.0), 0.0), si, hit

    def _direct_split(self, scene, sampler, si, active):
        """One estimate of the direct light leaving x' (`si`) toward its ray's origin, without
        x''s emission: one sample of every emitter (no random choice of one: the light-selection
        noise of `direct` is gone) and one BSDF sample, combined by the balance heuristic with
        one sample per strategy (each emitter's own solid-angle pdf, no selection probability).
        Delta emitters and delta BSDF lobes take weight 1."""
        ctx = mi.BSDFContext()
        bsdf = si.bsdf()
        L = mi.Spectrum(0.0)
        smooth = active & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
        for emitter in scene.emitters():
            ds, spec = emitter.sample_direction(si, sampler.next_2d(smooth), smooth)
            ok = smooth & (ds.pdf > 0) & dr.any(mi.unpolarized_spectrum(spec) != 0)
            ok &= ~scene.ray_test(si.spawn_ray_to(ds.p), ok)
            wo = si.to_local(ds.d)
            f, f_pdf = bsdf.eval_pdf(ctx, si, wo, ok)
            w = dr.select(ds.delta, 1.0, balance(ds.pdf, f_pdf))
            L += dr.select(ok, f * spec * w, 0.0)
        bs, weight = bsdf.sample(ctx, si, sampler.next_1d(active), sampler.next_2d(active), active)
        ok = active & (bs.pdf > 0) & dr.any(weight != 0)
        ray = si.spawn_ray(si.to_world(bs.wo))
        si_e = scene.ray_intersect(ray, ok)
        emitter = si_e.emitter(scene, ok)           # the environment where the ray leaves
        ok &= emitter != None             # noqa: E711 - a pointer array compared with null
        Le = emitter.eval(si_e, ok)
        e_pdf = emitter.pdf_direction(si, mi.DirectionSample3f(scene, si_e, si), ok)
        delta = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
        w = dr.select(delta, 1.0, balance(bs.pdf, e_pdf))
        return L + dr.select(ok, weight * Le * w, 0.0)

    def sample(self, scene, sampler, ray, medium=None, active=True):
        ray = mi.Ray3f(ray)
        active = mi.Bool(active)
        si = scene.ray_intersect(ray, active)
        surface = active & si.is_valid()
        bsdf = si.bsdf(ray)
        bs, weight = bsdf.sample(glossy_context(), si, sampler.next_1d(surface),
                                 sampler.next_2d(surface), surface)
        lobe = surface & (bs.pdf > 0) & dr.any(weight > 0)
        ray2 = si.spawn_ray(si.to_world(bs.wo))
        if self.furnace:
            si2 = scene.ray_intersect(ray2, lobe)
            hit = lobe & si2.is_valid()
            L_direct = mi.Spectrum(1.0)
        else:
            L_direct, si2, hit = self.l_direct(scene, sampler, ray2, medium, lobe)
        result = dr.select(lobe, weight * L_direct, 0.0)
        onscreen = self._onscreen(si2, hit)
        lum = mi.luminance(result) if hasattr(mi, "luminance") else dr.mean(result)
        return result, surface, [onscreen, lum * onscreen, lum, self._onscreen_ray(scene, si2, hit)]


def register():
    """Register `ssct_glossy` with Mitsuba (idempotent per variant)."""
    mi.register_integrator("ssct_glossy", lambda props: SSCTGlossyIntegrator(props))
