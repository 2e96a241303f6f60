"""Stochastic screen-space reflections: `rays` GGX samples per pixel, each traced as a ray.

Each traced pixel has `rays` adjacent lanes; a lane draws a visible normal of the pixel's GGX
lobe (`ggx.sample_reflection`), marches the reflected ray with level-0 lookups (a cone of angle
0), and weighs the pre-filtered colour at its hit by the sample's weight; the lanes of a pixel
are averaged (`average_rays`), or resolved over 3x3 pixels with the ratio estimator
(`resolve.ratio_resolve`, resolve 'ratio').
"""
from __future__ import annotations

from dataclasses import dataclass

import drjit as dr

from ..base.errors import SSCTError
from ..base.jit_types import jit_types
from ..base.settings import choice, setting
from .fallback import probe_radiance
from .ggx import Stochastic, albedo_table, sample_reflection, strata
from .march import find_hit
from .resolve import resolved_reflection
from .screen import (KernelFrame, KernelShape, OpaqueParams, Screen, confidence, finite, finite3, footprint,
                     hit_colour, initial_step, lane_outputs, prefiltered_view, surface)

NAME = "sssr"
RANK = 1                     # its place in the registry (`ssct methods`)
HELP = "stochastic SSR: `rays` GGX directions per pixel (distribution of visible normals), level-0 lookups"
MAX_RAYS = 64                               # Settings.rays: at most this many directions per pixel
RAY_SAMPLINGS = ("random", "stratified")    # Settings.ray_sampling
RESOLVES = ("none", "ratio")                # Settings.resolve


@dataclass
class Settings:
    """The settings only this method reads (TraceParams fields)."""
    rays: int = setting(1, "sssr: directions per pixel, sampled from the GGX distribution of visible normals", place=20)
    ray_seed: int = setting(0, "sssr: seed of the sampled directions", place=22)
    ray_sampling: str = setting("random", "sssr: 'random' (each ray's two numbers independent) or 'stratified' (a pixel's rays jittered over a grid of equal strata of the lobe's sample square: the same mean, less noise)", RAY_SAMPLINGS, place=23)
    resolve: str = setting("none", "sssr: 'ratio' = Stachowiak's ratio-estimator spatial resolve over the 3x3 neighbours' rays", RESOLVES, place=24)

    def check(self) -> None:
        if isinstance(self.rays, bool) or not (1 <= int(self.rays) <= MAX_RAYS) or int(self.rays) != self.rays:
            raise SSCTError(f"rays: must be an integer in [1, {MAX_RAYS}], got {self.rays!r}")
        choice("resolve", self.resolve, RESOLVES)
        choice("ray_sampling", self.ray_sampling, RAY_SAMPLINGS, "sampling")
        if int(self.ray_seed) < 0:
            raise SSCTError(f"ray_seed: must be >= 0, got {self.ray_seed}")


EXCLUSIVE = ("rays", "ray_sampling", "resolve")               # of Settings: other methods must leave them at their default
READS_CONES = False                           # rays, no cone: level 0 of any filter, no cone mapping
MAX_LAYERS = 2


def label(s, short: bool = False) -> str:
    """'SSSR 4 rays ratio' (short: 'sssr 4 rays ratio')."""
    res = " ratio" if s.resolve == "ratio" else ""
    return f"sssr {int(s.rays)} rays{res}" if short else f"SSSR {int(s.rays)} rays{res}"


def lanes(params) -> int:
    """Lanes per traced pixel: its `rays`."""
    return int(params.rays)


def prepare(idx, params, T):
    """`rays` adjacent lanes per traced pixel, and which ray each lane traces."""
    n_r = int(params.rays)
    lanes = dr.repeat(idx, n_r)
    sx, sy = strata(n_r) if params.ray_sampling == "stratified" else (0, 0)
    sto = Stochastic(ray_id=dr.arange(T.UInt32, dr.width(idx) * n_r) % n_r,
                     seed=dr.opaque(T.UInt32, int(params.ray_seed)), albedo_table=albedo_table(T),
                     strata_x=dr.opaque(T.UInt32, sx), strata_y=dr.opaque(T.UInt32, sy))
    return lanes, sto


def kernel(frame: KernelFrame, screen: Screen, opaque: OpaqueParams, shape: KernelShape,
           sto: Stochastic = None, mark=None, key: str = "") -> tuple:
    """Per lane: `screen.lane_outputs` of its sample (reflection already times the sample's
    weight and the glossy albedo), with shape.resolve also the sample for the ratio resolve
    (radiance, direction, hit point, hit, density). `key`: repr(shape), for `frozen`."""
    T = jit_types(shape.precision)
    pref = prefiltered_view(frame, shape)
    s = surface(frame, screen, T)
    R, ray_weight, ray_pdf = sample_reflection(s.V, s.N, s.alpha, frame.lanes, sto, T)
    tan_cone = s.z * 0.0                        # a ray, not a cone: every lookup at level 0
    step_0 = initial_step(s.P, R, screen, opaque, T)
    valid = (s.P.z < screen.far) & dr.isfinite(step_0)
    valid &= ray_weight > 0                     # a sample below the surface adds nothing: not traced

    hit = find_hit(s.P, R, step_0, tan_cone, valid, pref, frame.pyramid, screen, opaque, shape, mark)

    Q, u, v, mip_level = footprint(s.P, R, hit.t, tan_cone, pref, screen)
    direct = hit_colour(pref, u, v, mip_level, hit.ok, hit.on1, shape.layers)
    conf = confidence(u, v, hit.ok, screen, opaque, shape, T)
    radiance = conf * direct
    if shape.fallback:                          # a ray reads the probe's sharp level
        radiance += (1.0 - conf) * probe_radiance(T, frame.probe, s.P, R, s.z * 0.0, valid, shape.parallax)
    out = lane_outputs(radiance * ray_weight * s.glossy_albedo, conf, u, v, hit.ok, hit.steps,
                       hit.refine_iterations, T)
    if shape.resolve:
        pdf = dr.select(valid & (s.alpha > 0), ray_pdf, 0.0)
        out += (finite3(radiance, T), R, dr.select(hit.ok, Q, s.P), T.Bool(hit.ok), T.Float(finite(pdf)))
    if mark:
        mark("shade", *out)
    return out


def average_rays(out, ray_id, n_r):
    """Per-pixel outputs from per-lane ones (a pixel's `n_r` lanes adjacent): reflection and
    confidence averaged, hit position of ray 0, steps and refinement iterations summed.
    Outside the frozen function: a block sum inside it made the fused march kernel 7-13x
    slower at 2-8 rays on the LLVM backend (measured)."""
    refl, conf, u, v, steps, riter = out
    first = ray_id == 0
    dr.eval(refl, conf, u, v, steps, riter)
    return (type(refl)(*(dr.block_sum(refl[i], n_r) / n_r for i in range(3))),
            dr.block_sum(conf, n_r) / n_r,
            dr.block_sum(dr.select(first, u, 0.0), n_r), dr.block_sum(dr.select(first, v, 0.0), n_r),
            dr.block_sum(steps, n_r), dr.block_sum(riter, n_r))


def finish(out, idx, lanes, sto, f, screen, T, params, mode) -> tuple:
    """Per-pixel outputs: the lanes averaged, the reflection resolved with resolve 'ratio'."""
    n_r = int(params.rays)
    refl, conf, u, v, steps, riter = average_rays(out[:6], sto.ray_id, n_r)
    if params.resolve == "ratio":
        refl = resolved_reflection(idx, lanes, sto, out[6:], refl, f, screen, T, n_r, mode)
    return refl, conf, u, v, steps, riter


frozen = dr.freeze(kernel, warn_after=1000)   # sweeps re-record per frame and configuration: expected
"""`kernel` as a frozen function; call it with key=repr(shape) (see `ssct.frozen`)."""
