"""The GBuffer's Mitsuba integrator, registered with Mitsuba by `use_variant`.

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

from ..optics.lobes import diffuse_context, direct_integrator, glossy_context, glossy_flags
from .settings import DEFAULT_GBUFFER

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


class SSCTGBufferIntegrator(mi.SamplingIntegrator):
    """GBuffer channels Mitsuba's `aov` integrator lacks.

    Properties (defaults: `gbuffer.settings.DEFAULT_GBUFFER`): `direct_samples` (int): emitter+BSDF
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
            self._helpers = (direct_integrator(),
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


def register():
    """Register `ssct_gbuffer` with Mitsuba (idempotent per variant)."""
    mi.register_integrator("ssct_gbuffer", lambda props: SSCTGBufferIntegrator(props))
