"""The reference stage: path-traced glossy references (Mitsuba) converged to a stated noise level,
their integrator, sample batches, files and cache, and whether each reached its target
(`status`).

`integrator` is not imported here: it needs a Mitsuba variant (`base.variant.plugin_module` loads it where it is used).
"""
from .params import REFERENCE_VERSION, REL_ERROR_EPS, SAMPLERS, Reference, ReferenceParams, noise_level
from .render import render_fixed_spp, render_full, render_reference
from .storage import (SCREEN_CHANNELS, ReferenceResult, cache_key, default_cache_dir, get_reference,
                      load_reference, reference_key, save_reference)

__all__ = ["REFERENCE_VERSION", "REL_ERROR_EPS", "SAMPLERS", "Reference", "ReferenceParams", "noise_level",
           "render_fixed_spp", "render_full", "render_reference", "SCREEN_CHANNELS", "ReferenceResult",
           "cache_key", "default_cache_dir", "get_reference", "load_reference", "reference_key",
           "save_reference"]
