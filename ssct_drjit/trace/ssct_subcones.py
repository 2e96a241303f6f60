"""SSCT with the lobe split into sub-cones: 'ssct-subcones'.

Each traced pixel has `sub_cones` = k lanes (sub-cone-major: `prepare`). Its lane i traces one sub-cone along a fixed
GGX quadrature direction: the visible normal of `ggx.sample_vndf` at the i-th point of a
Fibonacci spiral on the VNDF's disk, u1 = (i + 1/2) / k, u2 = frac(1/2 + i / phi) (the same
points for every pixel, in the frame the view direction fixes: no noise). The sub-cone's
solid angle is its share of the lobe, Omega_i = 1 / (k p(R_i)) (filtered importance
sampling; p the reflected direction's density, `ggx.vndf_pdf`), its half-angle
acos(1 - Omega_i / 2 pi) (clamped to max_cone_angle), and it is traced as SSCT traces its
one cone: march at the sub-cone's footprint, the pre-filtered colour at the hit's
`mip_level`, the edge fade and the probe. The pixel's reflection is the sub-cones' radiance
weighted by the sample weight w_i = G1(R_i) / A(alpha, mu) and normalised by sum w_i
(E[w] = 1), times the glossy albedo; its confidence is the same weighted mean. A mirror pixel
(alpha 0) traces sub-cone 0 only, along the mirror direction, as SSCT. hit_u / hit_v and the
probe's lookup are sub-cone 0's and the pixel's alpha; steps and refinements are summed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr

from ..base.errors import SSCTError
from ..base.jit_types import jit_types
from ..base.settings import setting
from .fallback import probe_radiance
from .ggx import albedo_table, reflect_visible_normal
from .march import find_hit
from .screen import (KernelFrame, KernelShape, OpaqueParams, Screen, confidence, finite, footprint, hit_colour,
                     initial_step, lane_outputs, prefiltered_view, surface)

INV_PHI = (math.sqrt(5.0) - 1.0) / 2.0      # 1 / golden ratio: the spiral's angle step (turns)

NAME = "ssct-subcones"
RANK = 3                     # its place in the registry (`ssct methods`)
HELP = "the lobe split into `sub_cones` narrower cones along a GGX quadrature"
MAX_SUB_CONES = 16                          # Settings.sub_cones: at most this many sub-cones per pixel


@dataclass
class Settings:
    """The setting only this method reads (a TraceParams field)."""
    sub_cones: int = setting(4, "ssct-subcones: sub-cones per pixel (GGX quadrature directions, each a cone of its share of the lobe)", place=21)

    def check(self) -> None:
        if isinstance(self.sub_cones, bool) or not (1 <= int(self.sub_cones) <= MAX_SUB_CONES) \
                or int(self.sub_cones) != self.sub_cones:
            raise SSCTError(f"sub_cones: must be an integer in [1, {MAX_SUB_CONES}], got {self.sub_cones!r}")

READS_CONES = True
MAX_LAYERS = 2


def label(s, short: bool = False) -> str:
    return f"{int(s.sub_cones)} sub-cones ({s.filter})" if short else f"SSCT {int(s.sub_cones)} sub-cones {s.filter}"


@dataclass
class SubCones:
    """Per-lane inputs: which of its pixel's k sub-cones a lane traces, and the GGX albedo table."""
    cone_id: object        # UInt32 per lane, 0 .. k - 1
    albedo_table: object   # Float, brdf_table's A(alpha, mu)


def lanes(params) -> int:
    """Lanes per traced pixel: its `sub_cones`."""
    return int(params.sub_cones)


def prepare(idx, params, T):
    """`sub_cones` lanes per traced pixel, sub-cone-major: lanes [i n, (i + 1) n) trace sub-cone
    i of the n traced pixels in order, so that a SIMD packet holds neighbouring pixels' same
    sub-cone (coherent marches), and which sub-cone each lane traces."""
    k = int(params.sub_cones)
    n = dr.width(idx)
    return dr.tile(idx, k), SubCones(dr.arange(T.UInt32, n * k) // max(n, 1), albedo_table(T))


def quadrature_point(cone_id, k: int, T):
    """(u1, u2) of sub-cone `cone_id` of k: the Fibonacci spiral on the unit square."""
    i = T.Float(cone_id)
    u2 = 0.5 + i * INV_PHI
    return (i + 0.5) / k, u2 - dr.floor(u2)


def sub_cone(V, N, alpha, cone_id, k: int, table, max_cone_angle, T):
    """(direction R, weight G1 / A, tan of the half-angle) of each lane's sub-cone."""
    u1, u2 = quadrature_point(cone_id, k, T)
    R, weight, pdf = reflect_visible_normal(V, N, alpha, u1, u2, table, T)
    rough = alpha > 0
    omega = 1.0 / dr.maximum(k * pdf, 1e-12)                     # the sub-cone's solid angle (sr)
    cos_angle = dr.clip(1.0 - omega / (2.0 * dr.pi), -1.0, 1.0)
    cone_angle = dr.minimum(dr.acos(cos_angle), max_cone_angle)
    tan_cone = dr.select(rough & dr.isfinite(pdf), dr.tan(cone_angle), 0.0)
    weight = dr.select(rough, weight, dr.select(cone_id == 0, 1.0, 0.0))   # a mirror: sub-cone 0 alone
    return R, finite(weight), tan_cone


def kernel(frame: KernelFrame, screen: Screen, opaque: OpaqueParams, shape: KernelShape,
           sub: SubCones = None, mark=None, key: str = "") -> tuple:
    """Per lane: `screen.lane_outputs` of its sub-cone (reflection = radiance x weight x glossy
    albedo), then its weight. `key`: repr(shape), for `frozen`."""
    T = jit_types(shape.precision)
    pref = prefiltered_view(frame, shape)
    s = surface(frame, screen, T)
    R, weight, tan_cone = sub_cone(s.V, s.N, s.alpha, sub.cone_id, shape.rays, sub.albedo_table,
                                   opaque.max_cone_angle, T)
    step_0 = initial_step(s.P, R, screen, opaque, T)
    valid = (s.P.z < screen.far) & dr.isfinite(step_0) & (weight > 0)

    hit = find_hit(s.P, R, step_0, tan_cone, valid, pref, frame.pyramid, screen, opaque, shape, mark)

    Q, u, v, mip_level = footprint(s.P, R, hit.t, tan_cone, pref, screen)
    direct = hit_colour(pref, u, v, mip_level, hit.ok, hit.on1, shape.layers)
    conf = confidence(u, v, hit.ok, screen, opaque, shape, T)
    radiance = conf * direct
    if shape.fallback:
        radiance += (1.0 - conf) * probe_radiance(T, frame.probe, s.P, R, s.alpha, valid, shape.parallax)
    out = lane_outputs(radiance * weight * s.glossy_albedo, conf, u, v, hit.ok, hit.steps,
                       hit.refine_iterations, T)
    out += (T.Float(weight),)
    if mark:
        mark("shade", *out)
    return out


def finish(out, idx, lanes, sub: SubCones, f, screen, T, params, mode) -> tuple:
    """Per-pixel outputs: weighted sums over the pixel's k lanes divided by the summed weight
    (outside the frozen function, as `sssr.average_rays`); hit position of sub-cone 0."""
    import mitsuba as mi
    k = int(params.sub_cones)
    n = dr.width(idx)
    refl, conf, u, v, steps, riter, weight = out
    wconf = conf * mi.Float(weight)
    dr.eval(refl, wconf, u, v, steps, riter, weight)
    pix = dr.arange(T.UInt32, n)

    def total(x):
        """Sum over the k sub-cones of each pixel (lanes i n + pixel)."""
        acc = dr.gather(type(x), x, pix)
        for i in range(1, k):
            acc += dr.gather(type(x), x, pix + i * n)
        return acc
    w_sum = total(weight)
    inv = dr.select(w_sum > 0, 1.0 / dr.select(w_sum > 0, w_sum, 1.0), 0.0)
    refl = type(refl)(*(total(refl[c]) * inv for c in range(3)))
    conf = dr.clip(total(wconf) * mi.Float(inv), 0.0, 1.0)
    return refl, conf, dr.gather(mi.Float, u, pix), dr.gather(mi.Float, v, pix), total(steps), total(riter)


frozen = dr.freeze(kernel, warn_after=1000)   # sweeps re-record per frame and configuration: expected
"""`kernel` as a frozen function; call it with key=repr(shape) (see `ssct.frozen`)."""
