"""The reflection probe: what engines fall back to where screen-space reflections miss.

A probe is an equirectangular image of the scene seen from one point (the camera position by
default), rendered by Mitsuba: per texel the radiance of the surface seen in that direction
toward the probe point, direct light without emission (the quantity SSCT reflects: the
GBuffer's `direct`, seen from elsewhere; 0 where the ray leaves the scene), and the distance
to that surface (inf for sky), which the lookup uses for parallax correction.

Directions and texels follow Mitsuba's `envmap` convention in world space (the image loads
as an envmap with an identity transform): texel (x, y) of a W x H image (W = 2 H) holds the
direction with u = (x + 0.5) / W, v = (y + 0.5) / H, phi = 2 pi u, theta = pi v,
d = (sin phi sin theta, cos theta, -cos phi sin theta).

Files: `bake` (render, files, cache), `equirect` (the layout), `filter` (GGX levels),
`lookup` (what the trace reads, with parallax).
"""
from .bake import (PREFILTER_SAMPLES, PROBE_LEVELS, PROBE_VERSION, Probe, ProbeParams, get_probe,
                   load_probe, probe_key, render_probe, save_probe)
from .equirect import equirect_to_dir, texel_directions
from .filter import PrefilteredProbe, ggx_convolve_numpy, level_alphas, prefilter_probe
from .lookup import ProbeView, lookup, parallax_direction, probe_view

__all__ = ["PREFILTER_SAMPLES", "PROBE_LEVELS", "PROBE_VERSION", "Probe", "ProbeParams", "get_probe", "load_probe",
           "probe_key", "render_probe", "save_probe", "equirect_to_dir", "texel_directions", "PrefilteredProbe",
           "ggx_convolve_numpy", "level_alphas", "prefilter_probe", "ProbeView", "lookup", "parallax_direction",
           "probe_view"]
