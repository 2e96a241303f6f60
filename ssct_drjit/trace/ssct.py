"""Screen Space Cone Tracing (Hermanns & Franke): one cone per pixel.

Per traced pixel: the mirror direction R = V - 2 dot(V, N) N; the cone's half-angle
`cones.cone_angle` from the pixel's GGX alpha; the march from the first step
(moving the projection by `initial_step_px`) with lookups at the cone's footprint; at the
accepted hit, the pre-filtered colour at the footprint's `mip_level`, faded toward the screen
edge, times the pixel's glossy albedo; the probe where the fade leaves confidence below 1.
"""
from __future__ import annotations

import drjit as dr

from ..base.jit_types import jit_types
from .cones import cone_angle
from .fallback import probe_radiance
from .march import find_hit
from .screen import (KernelFrame, KernelShape, OpaqueParams, Screen, confidence, footprint, hit_colour,
                     initial_step, lane_outputs, prefiltered_view, surface)

NAME = "ssct"
RANK = 0                     # its place in the registry (`ssct methods`)
HELP = "one cone per pixel (the poster's)"
READS_CONES = True                 # its lookups pick pre-filter levels by the cone's footprint
MAX_LAYERS = 2


def label(s, short: bool = False) -> str:
    """'SSCT mip' (short: 'mip') of a configuration's settings `s` (attributes)."""
    return str(s.filter) if short else f"SSCT {s.filter}"



def lanes(params) -> int:
    """Adjacent lanes per traced pixel: one cone."""
    return 1


def prepare(idx, params, T):
    """One lane per traced pixel; no per-lane inputs."""
    return idx, None


def kernel(frame: KernelFrame, screen: Screen, opaque: OpaqueParams, shape: KernelShape,
           extra=None, mark=None, key: str = "") -> tuple:
    """The reflection of each lane's pixel (`screen.lane_outputs`). `key`: repr(shape), for
    `frozen`; `mark`: see `march.find_hit`."""
    return cone(frame, screen, opaque, shape, mark, hit_colour)


def axis_cone(frame: KernelFrame, screen: Screen, opaque: OpaqueParams, shape: KernelShape) -> tuple:
    """The poster's cone of each lane: (types, pre-filter view, surface, mirror direction R,
    tan(cone_angle), the first step step_0, valid lanes)."""
    T = jit_types(shape.precision)
    pref = prefiltered_view(frame, shape)
    s = surface(frame, screen, T)
    R = s.V - 2.0 * dr.dot(s.V, s.N) * s.N
    tan_cone = dr.tan(cone_angle(shape.cone_mapping, s.alpha, opaque.max_cone_angle))
    step_0 = initial_step(s.P, R, screen, opaque, T)
    valid = (s.P.z < screen.far) & dr.isfinite(step_0)
    return T, pref, s, R, tan_cone, step_0, valid


def cone(frame: KernelFrame, screen: Screen, opaque: OpaqueParams, shape: KernelShape, mark,
         colour) -> tuple:
    """One cone per lane, its hit shaded by `colour(pref, u, v, mip_level, ok, on1, layers,
    z_hit)` (the pre-filtered colour at the footprint; z_hit: the ray's view z at the hit)."""
    T, pref, s, R, tan_cone, step_0, valid = axis_cone(frame, screen, opaque, shape)

    hit = find_hit(s.P, R, step_0, tan_cone, valid, pref, frame.pyramid, screen, opaque, shape, mark)

    Q, u, v, mip_level = footprint(s.P, R, hit.t, tan_cone, pref, screen)
    direct = colour(pref, u, v, mip_level, hit.ok, hit.on1, shape.layers, Q.z)
    conf = confidence(u, v, hit.ok, screen, opaque, shape, T)
    radiance = conf * direct
    if shape.fallback:
        radiance += (1.0 - conf) * probe_radiance(T, frame.probe, s.P, R, s.alpha, valid, shape.parallax)
    out = lane_outputs(radiance * s.glossy_albedo, conf, u, v, hit.ok, hit.steps, hit.refine_iterations, T)
    if mark:
        mark("shade", *out)
    return out


def finish(out, idx, lanes, extra, f, screen, T, params, mode) -> tuple:
    """Per-pixel outputs from the lanes' (one lane per pixel: the same)."""
    return out


frozen = dr.freeze(kernel, warn_after=1000)   # sweeps re-record per frame and configuration: expected
"""`kernel` as a frozen function. Call it with key=repr(shape): Dr.Jit 1.5's freeze does not
tell apart `KernelShape`s that differ only in some of their bool or int fields, while a
different string always makes a new recording."""
