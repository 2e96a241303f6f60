"""The `trace` stage: glossy reflections of a GBuffer frame on Dr.Jit, by Screen Space Cone
Tracing (Hermanns & Franke) or stochastic SSR.

`from ssct_drjit.trace import trace, TraceParams` is the API. The stage's files, in the order
a frame passes them (`frame.trace`): params (TraceParams, composed of its parts' settings), upload, skips,
prefiltered, methods (ssct, sssr over screen, march, hiz, ggx, resolve, fallback), outputs;
cones maps roughness to cone angles, timing times the stages.
"""
from __future__ import annotations

import sys

from .cones import CONE_MAPPINGS, cone_ggx_energy, cone_roughness
from .fallback import prefiltered_probe
from .frame import levels_needed, timed_frames, trace
from .outputs import composite, composite_base, to_srgb8, write_png, write_trace_outputs
from .params import (CONE_MAPPING_NAMES, FILTERS, GGX_ENERGY_SHARE, MAX_CONE_ANGLE, MAX_RAYS, MIN_NORMAL_LENGTH,
                     MISS_UV, MODES, TraceParams, TraceResult)
from .prefiltered import prefilter_frame, prefilter_gbuffer
from .skips import LEVEL_MARGIN, skipped_pixels, traced_mask
from .timing import timing_line
from .upload import LAYER1_CHANNELS, TRACE_CHANNELS, upload

__all__ = ["trace", "TraceParams", "TraceResult", "timed_frames", "timing_line", "prefiltered_probe",
           "prefilter_gbuffer", "prefilter_frame", "CONE_MAPPINGS", "cone_ggx_energy", "cone_roughness",
           "CONE_MAPPING_NAMES", "FILTERS", "GGX_ENERGY_SHARE", "MAX_CONE_ANGLE", "MAX_RAYS", "MIN_NORMAL_LENGTH",
           "MODES", "MISS_UV", "TRACE_CHANNELS", "LAYER1_CHANNELS", "LEVEL_MARGIN", "levels_needed",
           "traced_mask", "skipped_pixels", "upload", "composite", "composite_base", "write_trace_outputs",
           "write_png", "to_srgb8"]


class _CallableModule(type(sys.modules[__name__])):
    """`from ssct_drjit import trace` gives this package; calling it runs `trace.trace`, so the
    stage reads as a function in notebooks while `trace.TraceParams` etc. stay reachable."""

    def __call__(self, *args, **kwargs):
        return trace(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
