"""Which GBuffer channels the pre-filters treat as depth, and how every channel is sanitised.

Depth-like channels (`DEPTH_CHANNELS`: view-space z in view units, +inf = no surface) are
filtered as the pair (depth * coverage, coverage), coverage 1 on a surface pixel and 0 on sky
(depth 0 there), both components filtered alike; a lookup whose filtered coverage is below
`SKY_COVERAGE` reads sky (+inf), so no NaN can appear. `depth_filter` (`DEPTH_FILTERS`) picks
how the depth component is reduced: 'plain' like every other channel, 'edge' as the mean of
one depth cluster (`cluster`). Colour and normal channels are plain averages; filtered normals
are not renormalised.
"""
from __future__ import annotations

import numpy as np

from ..base.errors import SSCTError

DEFAULT_CHANNELS = ("depth", "normal", "direct")
DEPTH_CHANNELS = ("depth", "depth1")   # depth-like channels: +inf = no surface, filtered with coverage
SKY_COVERAGE = 0.5          # filtered depth coverage below this reads as sky (+inf)
DEPTH_FILTERS = ("plain", "edge")   # how depth-like channels are filtered


def is_depth(name: str) -> bool:
    """Is `name` a depth-like channel (`DEPTH_CHANNELS`: layer 0's and layer 1's view z)?"""
    return name in DEPTH_CHANNELS


def sanitize_channel(name: str, a: np.ndarray) -> np.ndarray:
    """The sanitisation rule applied to every GBuffer channel before filtering/tracing.

    depth: NaN, <= 0 and -inf become sky (+inf). Other channels: non-finite
    values become 0; colour channels (not `normal`) are also clamped to >= 0.
    Returns a new float32 array.
    """
    a = np.array(a, dtype=np.float32, copy=True)
    if is_depth(name):
        a[~(a > 0)] = np.inf            # NaN, <= 0, -inf -> sky
        return a
    a[~np.isfinite(a)] = 0.0
    if name != "normal":
        np.maximum(a, 0.0, out=a)
    return a


def check_depth_filter(depth_filter) -> str:
    """Return `depth_filter` if it is one of DEPTH_FILTERS, else raise a one-line SSCTError."""
    if depth_filter not in DEPTH_FILTERS:
        raise SSCTError(f"depth_filter: unknown depth filter '{depth_filter}', "
                        f"choose one of {', '.join(DEPTH_FILTERS)}")
    return depth_filter
