"""The reflection lobes the GBuffer, the albedo table and the reference share: which BSDF
components count as glossy (GGX/Beckmann microfacet reflection and delta mirrors) and which
as diffuse. Needs a Mitsuba variant when called; imports nothing at load time.
"""
from __future__ import annotations


def glossy_flags() -> int:
    """BSDF flag bits of a glossy or mirror reflection lobe."""
    import mitsuba as mi
    return int(mi.BSDFFlags.GlossyReflection) | int(mi.BSDFFlags.DeltaReflection)


def glossy_context() -> "mi.BSDFContext":
    """BSDF context restricted to the glossy and delta (mirror) reflection lobes."""
    import mitsuba as mi
    ctx = mi.BSDFContext()
    ctx.type_mask = mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.DeltaReflection
    return ctx


def diffuse_context() -> "mi.BSDFContext":
    """BSDF context restricted to the diffuse reflection lobe."""
    import mitsuba as mi
    ctx = mi.BSDFContext()
    ctx.type_mask = mi.BSDFFlags.DiffuseReflection
    return ctx


def direct_integrator():
    """Mitsuba's `direct`: one emitter and one BSDF sample per call, combined with MIS. (Not
    its `emitter_samples` > 1: with one BSDF sample beside them its expectation moved, 3.0x
    at 4 on `spheres`, tests/test_reference.py.)"""
    import mitsuba as mi
    return mi.load_dict({"type": "direct", "emitter_samples": 1, "bsdf_samples": 1}, parallel=False)
