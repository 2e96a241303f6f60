"""What a pre-filter declares about itself, in its own file (`FilterMethod`, listed in the file's
`RECORDS`; `registry.PREFILTERS` collects them), and what makes two built pre-filters of one
GBuffer the same (`PrefilterKey`): the pipeline's cache, a shared pre-filter's check and the
device build read these, never a filter's name."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

BASELINE, CANDIDATE = "baseline", "candidate"    # FilterMethod.role: the poster's question, MIP against Gaussian


@dataclass(frozen=True)
class FilterMethod:
    """A pre-filter: its `name` (TraceParams.filter), `label` in reports, `rank` in choice lists
    and tables, `role` in the poster's question (BASELINE, CANDIDATE or ''), how wide a level's
    texels are (`texel_size`: level k -> level-0 pixels), its nominal blur (`sigma`, level-0
    pixels, documentation), its cost (`texels(w, h, levels)`: texels of one channel's atlas, for
    the memory estimate) and its device builds ((planes, h, w, levels, types) -> atlas of
    types.Float; `edge_device` for a depth channel's (pre, cov) planes with depth_filter 'edge';
    `steps`, `edge_steps`: the same builds as steps, `levels.run_together`)."""
    name: str
    label: str
    rank: int
    texel_size: Callable[[int], float]
    sigma: Callable[[int], float]
    texels: Callable[[int, int, int], float]
    device: Callable
    edge_device: Callable
    steps: Callable
    edge_steps: Callable
    role: str = ""


@dataclass(frozen=True)
class PrefilterKey:
    """The identity of a frame's pre-filter: method, levels built, precision, depth filter and
    the depth layers its channels hold."""
    method: str
    levels: int
    precision: str
    depth_filter: str
    layers: int

    @classmethod
    def of(cls, params, levels: int) -> "PrefilterKey":
        """The pre-filter a trace with `params` (TraceParams) builds with `levels` levels."""
        return cls(params.filter, int(levels), params.precision, params.depth_filter, int(params.layers))

    def astuple(self) -> tuple:
        return (self.method, self.levels, self.precision, self.depth_filter, self.layers)
