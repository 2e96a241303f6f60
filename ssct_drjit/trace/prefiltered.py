"""The pre-filter stage of `trace`: build the traced channels' pre-filter on the device, or
check that a shared one (sweeps) belongs to this frame and configuration."""
from __future__ import annotations

import drjit as dr

from .. import prefilter as pf
from ..base.errors import SSCTError
from ..base.jit_types import jit_types
from .params import TraceParams
from .upload import LAYER1_CHANNELS, TRACE_CHANNELS, upload


def check_shared(pref, params: TraceParams, f, needed: int, cap_binds: bool) -> None:
    """A shared pre-filter must be this frame's: same method, precision and size, the traced channels,
    level-0 depth coverage equal to the frame's (checked on the device), and enough levels
    (exactly `needed` when the `levels` cap binds, since the clamp to the last level then shapes
    the result)."""
    H, W = f.height, f.width
    if not isinstance(pref, pf.Prefiltered):
        raise SSCTError(f"prefiltered: expected a prefilter.Prefiltered, got {type(pref).__name__}")
    have, want = pref.key, pf.PrefilterKey.of(params, needed)
    for field, what in (("method", "with filter"), ("precision", "in precision"), ("depth_filter", "with depth_filter")):
        if getattr(have, field) != getattr(want, field):
            raise SSCTError(f"prefiltered: built {what} '{getattr(have, field)}', the trace uses '{getattr(want, field)}'")
    if (pref.height, pref.width) != (H, W):
        raise SSCTError(f"prefiltered: size {pref.width}x{pref.height} differs from the GBuffer's {W}x{H}")
    want = TRACE_CHANNELS + (LAYER1_CHANNELS if params.layers == 2 else ())
    missing = [c for c in want if c not in pref.channels]
    if missing:
        raise SSCTError(f"prefiltered: channels {missing} are missing")
    if cap_binds and pref.levels != needed:
        raise SSCTError(f"prefiltered: has {pref.levels} levels, levels={params.levels} needs exactly {needed}")
    if pref.levels < needed:
        raise SSCTError(f"prefiltered: has {pref.levels} levels, this frame needs {needed}")
    T = pref.types
    i = dr.arange(T.UInt32, H * W)
    pre = dr.gather(T.Float, pref.atlas["depth"], 2 * i)
    cov = dr.gather(T.Float, pref.atlas["depth"], 2 * i + 1)
    finite = dr.isfinite(f.depth)
    same = dr.all(((cov > 0) == finite) & (pre == T.Float(dr.select(finite, f.depth, 0.0))))
    if not bool(same):
        raise SSCTError("prefiltered: its depth differs from this GBuffer's (built for another frame?)")


def prefilter_frame(f, key: "pf.PrefilterKey", T=None) -> "pf.Prefiltered":
    """Pre-filter the traced channels of an uploaded frame (`upload.upload`) on the device
    (with a second layer also its slab back `depth1` and colour `direct1`): the pre-filter `key`
    names (method, levels, precision, depth filter), in the types `T` (None: `jit_types` of the
    key's precision)."""
    T = jit_types(key.precision) if T is None else T
    planes = {"depth": [T.Float(f.depth)],
              "normal": [T.Float(f.normal[c]) for c in range(3)],
              "direct": [T.Float(f.direct[c]) for c in range(3)]}
    if f.depth1 is not None:
        planes["depth1"] = [T.Float(f.depth1)]
        planes["direct1"] = [T.Float(f.direct1[c]) for c in range(3)]
    return pf.prefilter_device(planes, f.height, f.width, key.method, key.levels, T.precision,
                               depth_filter=key.depth_filter)


def prefilter_gbuffer(gbuffer, params: TraceParams, levels: int) -> "pf.Prefiltered":
    """The pre-filter `trace(gbuffer, params)` would build, with `levels` levels: to share
    between the configurations of a sweep (`trace(..., prefiltered=)`)."""
    f = upload(gbuffer, layers=params.layers)
    return prefilter_frame(f, pf.PrefilterKey.of(params, levels))
