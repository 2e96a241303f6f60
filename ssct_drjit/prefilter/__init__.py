"""The `prefilter` stage: pre-filtered GBuffer channels that a cone samples at its footprint.

Two methods share one registry and dispatcher (`PREFILTERS`, `build_prefilter`), so the same
cone code drives all: 'mip', a 2x2 box pyramid (`mip`), 'gaussian', a stack of
full-resolution slices blurred with sigma_k = 2^(k-1) level-0 pixels (`gaussian`), and
'gaussian-pyramid', the same slices with slice k >= 3 stored on MIP level k - 2's grid
(texels sigma_k / 2 wide; about half the stack's build). Every
channel's levels live in one flat Dr.Jit array (`levels`), built on the device and sampled
trilinearly at a continuous level (`lookup`); depth-like channels are filtered with a
coverage channel (`channels`), and with depth_filter 'edge' never across a depth
discontinuity (`cluster`). The numpy host builds, the oracles of the device builds, live in
`ssct_drjit.testing.numpy_prefilter`.

Modules: `record` (what a pre-filter declares: `FilterMethod`; a built one's identity:
`PrefilterKey`), `registry` (PREFILTERS, gathered from the modules' `RECORDS`, Prefiltered,
build_prefilter, prefilter_device), `channels`, `levels` (level geometry, `reduce_levels`), `mip`
and `gaussian` (each declaring its records), `cluster`, `lookup`.
Nothing here imports Dr.Jit before it is called.
"""
from .channels import (DEFAULT_CHANNELS, DEPTH_CHANNELS, DEPTH_FILTERS, SKY_COVERAGE, check_depth_filter,
                       is_depth, sanitize_channel)
from .cluster import EDGE_TOLERANCE
from .gaussian import (GAUSS_TAPS, GAUSS_TAPS_FIRST, PYRAMID_TAPS, cascade_step, cascade_support,
                       discrete_gaussian, gaussian_sigma, pyramid_step, pyramid_support)
from .levels import (PYRAMID_FULL_SLICES, divmod_opaque, frozen_build, level_offsets, level_sizes, max_levels,
                     mip_texel_size, pyramid_texel_size, reduce_levels)
from .record import BASELINE, CANDIDATE, PrefilterKey
from .lookup import footprint_level, level_info, sample, sample_bilateral, texel
from .registry import (PREFILTERS, FilterMethod, Prefiltered, build_prefilter, check_method, host_inputs,
                       prefilter_device, question)

__all__ = ["DEFAULT_CHANNELS", "DEPTH_CHANNELS", "DEPTH_FILTERS", "SKY_COVERAGE", "EDGE_TOLERANCE",
           "GAUSS_TAPS", "GAUSS_TAPS_FIRST", "PREFILTERS", "FilterMethod", "Prefiltered",
           "build_prefilter", "prefilter_device", "check_method", "host_inputs", "check_depth_filter",
           "is_depth", "sanitize_channel", "max_levels", "level_sizes", "level_offsets", "reduce_levels",
           "divmod_opaque", "frozen_build", "footprint_level", "sample", "sample_bilateral", "texel", "level_info", "gaussian_sigma", "discrete_gaussian",
           "cascade_step", "cascade_support", "PYRAMID_TAPS", "PYRAMID_FULL_SLICES", "pyramid_step",
           "pyramid_support", "pyramid_texel_size", "mip_texel_size", "BASELINE", "CANDIDATE", "PrefilterKey",
           "question"]
