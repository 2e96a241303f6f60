"""Mitsuba integrators of the package, registered with Mitsuba by `use_variant`.

`ssct_gbuffer` is an AOV integrator: it outputs the GBuffer channels that Mitsuba's
own `aov` integrator lacks. Nest it in an `aov` integrator to get depth, shading
normal and position from Mitsuba itself (that is what `render_gbuffer` does):

    <integrator type="aov">
        <string name="aovs" value="dd:depth,nn:sh_normal,pp:position"/>
        <integrator type="ssct_gbuffer" name="ssct"/>
    </integrator>

All channels are evaluated for the single camera ray it is given (pixel centre at
1 spp with a non-jittered stratified sampler); the quantities that need many
samples (`direct`, the albedos) average them inside, with a private independent
sampler seeded from `seed` so results do not depend on the film's sampler.
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi

from .gbuffer_settings import DEFAULT_GBUFFER
from .lobes import diffuse_context, glossy_context, glossy_flags

GBUFFER_AOVS = [
    "emission.R", "emission.G", "emission.B",
    "direct.R", "direct.G", "direct.B",
    "glossy_albedo.R", "glossy_albedo.G", "glossy_albedo.B",
    "roughness",
    "f0.R", "f0.G", "f0.B",
    "albedo.R", "albedo.G", "albedo.B",
]


def glossy_roughness(bsdf, si, active):
    """GGX alpha of the glossy lobe (0 where none): `alpha`, else sqrt(alpha_u*alpha_v),
    else principled `roughness`^2. `eval_attribute_1` returns 0 for absent attributes."""
    alpha = bsdf.eval_attribute_1("alpha", si, active)
    alpha_uv = dr.sqrt(dr.maximum(bsdf.eval_attribute_1("alpha_u", si, active)
                                  * bsdf.eval_attribute_1("alpha_v", si, active), 0))
    principled = dr.square(bsdf.eval_attribute_1("roughness", si, active))
    out = dr.select(alpha > 0, alpha, dr.select(alpha_uv > 0, alpha_uv, principled))
    return dr.select(active & dr.isfinite(out), out, 0)


def _direct_integrator():
    """Mitsuba's `direct`: one emitter and one BSDF sample per call, combined with MIS. (Not
    its `emitter_samples` > 1: with one BSDF sample beside them its expectation moved, 3.0x
    at 4 on `spheres`, tests/test_reference.py.)"""
    return mi.load_dict({"type": "direct", "emitter_samples": 1, "bsdf_samples": 1}, parallel=False)


class SSCTGBufferIntegrator(mi.SamplingIntegrator):
    """GBuffer channels Mitsuba's `aov` integrator lacks.

    Properties (defaults: `gbuffer_settings.DEFAULT_GBUFFER`): `direct_samples` (int): emitter+BSDF
    samples (MIS, Mitsuba's `direct` integrator) for `direct`; `albedo_samples` (int):
    `bsdf.sample` draws for each albedo; `seed` (int).
    The image (RGB) it returns is emission + direct.
    """

    def __init__(self, props):
        super().__init__(props)
        self.direct_samples = int(props.get("direct_samples", DEFAULT_GBUFFER.direct_spp))
        self.albedo_samples = int(props.get("albedo_samples", DEFAULT_GBUFFER.albedo_spp))
        self.seed = int(props.get("seed", DEFAULT_GBUFFER.seed))
        self._helpers = None

    def helpers(self):
        """(direct, rng): Mitsuba's `direct` integrator (one emitter and one BSDF sample per
        call, combined with MIS; `sample` loops over calls) and a sampler. Made on first use,
        never in the constructor: `mi.load_file` builds plugins on its worker threads in
        parallel, and a scene load nested inside one of them (this constructor) raced with the
        outer load ('failed to instantiate emitter plugin ...: basic_string::_M_create', or a
        segmentation fault in `mi.render`)."""
        if self._helpers is None:
            self._helpers = (_direct_integrator(),
                             mi.load_dict({"type": "independent", "sample_count": 1}, parallel=False))
        return self._helpers

    def aov_names(self):
        return GBUFFER_AOVS

    def to_string(self):
        return (f"SSCTGBufferIntegrator[direct_samples={self.direct_samples}, "
                f"albedo_samples={self.albedo_samples}, seed={self.seed}]")

    @dr.syntax
    def sample(self, scene, sampler, ray, medium=None, active=True):
        direct_integrator, rng = self.helpers()
        rng = rng.clone()
        rng.seed(self.seed, dr.width(ray.d))
        ray = mi.Ray3f(ray)
        active = mi.Bool(active)

        si = scene.ray_intersect(ray, active)
        surface = active & si.is_valid()
        emission = mi.Spectrum(si.emitter(scene, active).eval(si, active))

        # --- direct: Mitsuba's `direct` integrator, averaged, minus what it adds as emission
        n_direct = mi.UInt32(self.direct_samples)
        total = mi.Spectrum(0.0)                  # sum of emission + direct estimates
        i = mi.UInt32(0)                          # sample index
        while dr.hint(i < n_direct, label="gbuffer_direct"):
            L, _, _ = direct_integrator.sample(scene, rng, ray, medium, active)
            total += L
            i += 1
        direct = dr.maximum(total / dr.maximum(self.direct_samples, 1) - emission, 0.0)
        direct = dr.select(surface, direct, 0.0)

        # --- albedos: mean bsdf.sample weight of a lobe-restricted context
        bsdf = si.bsdf(ray)
        glossy_ctx, diffuse_ctx = glossy_context(), diffuse_context()
        has_glossy = surface & ((bsdf.flags() & glossy_flags()) != 0)
        n_albedo = mi.UInt32(self.albedo_samples)
        wi_camera = mi.Vector3f(si.wi)
        wi_normal = mi.Vector3f(0, 0, 1)
        glossy_sum = mi.Spectrum(0.0)             # sum of glossy-lobe weights toward the camera
        diffuse_sum = mi.Spectrum(0.0)            # sum of diffuse-lobe weights toward the camera
        normal_sum = mi.Spectrum(0.0)             # sum of glossy-lobe weights at normal incidence
        j = mi.UInt32(0)                          # sample index
        while dr.hint(j < n_albedo, label="gbuffer_albedo"):
            si.wi = wi_camera
            bs, w = bsdf.sample(glossy_ctx, si, rng.next_1d(surface), rng.next_2d(surface), has_glossy)
            glossy_sum += dr.select(has_glossy & (bs.pdf > 0), w, 0.0)
            bs, w = bsdf.sample(diffuse_ctx, si, rng.next_1d(surface), rng.next_2d(surface), surface)
            diffuse_sum += dr.select(surface & (bs.pdf > 0), w, 0.0)
            si.wi = wi_normal
            bs, w = bsdf.sample(glossy_ctx, si, rng.next_1d(surface), rng.next_2d(surface), has_glossy)
            normal_sum += dr.select(has_glossy & (bs.pdf > 0), w, 0.0)
            j += 1
        si.wi = wi_camera
        inv_n = 1.0 / max(self.albedo_samples, 1)
        glossy_albedo = glossy_sum * inv_n
        albedo = diffuse_sum * inv_n

        # --- roughness and F0 of the glossy lobe
        roughness = glossy_roughness(bsdf, si, has_glossy)
        # F0: for a microfacet lobe at normal incidence D(n) = 1/(pi alpha^2) and G = 1, so
        # f(n, n) = F0 / (4 pi alpha^2): exact for GGX/Beckmann lobes (textures and
        # specular_reflectance included). A delta lobe's albedo at normal incidence is F0.
        si.wi = wi_normal
        f_normal = bsdf.eval(glossy_ctx, si, wi_normal, has_glossy & (roughness > 0))
        si.wi = wi_camera
        f0_rough = f_normal * (4.0 * dr.pi * dr.square(roughness))
        f0 = dr.select(roughness > 0, f0_rough, normal_sum * inv_n)
        f0 = dr.select(has_glossy, f0, 0.0)
        glossy_albedo = dr.select(has_glossy, glossy_albedo, 0.0)

        aovs = []
        for spec in (emission, direct, glossy_albedo):
            aovs += [spec[0], spec[1], spec[2]]
        aovs.append(roughness)
        for spec in (f0, albedo):
            aovs += [spec[0], spec[1], spec[2]]
        return emission + direct, mi.Bool(True), aovs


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
    price of three rays each, the same expectation.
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
        """L_direct at the surface x' that `ray` hits, toward the ray's origin: the mean of
        `direct_samples` calls of Mitsuba's `direct` (one emitter and one BSDF sample each, MIS),
        minus x''s emission. Returns (L, si, hit)."""
        si = scene.ray_intersect(ray, active)
        hit = mi.Bool(active) & si.is_valid()
        if self._direct is None:
            self._direct = _direct_integrator()
        L = mi.Spectrum(0.0)
        for _ in range(self.direct_samples):      # unrolled: a handful of calls
            L += mi.Spectrum(self._direct.sample(scene, sampler, ray, medium, hit)[0])
        L = L / self.direct_samples
        emission = mi.Spectrum(si.emitter(scene, hit).eval(si, hit))
        return dr.select(hit, dr.maximum(mi.Spectrum(L) - emission, 0.0), 0.0), si, hit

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
    """Register the package's integrators with Mitsuba (idempotent per variant)."""
    mi.register_integrator("ssct_gbuffer", lambda props: SSCTGBufferIntegrator(props))
    mi.register_integrator("ssct_glossy", lambda props: SSCTGlossyIntegrator(props))
