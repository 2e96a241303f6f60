"""The pre-filter registry (`PREFILTERS`), the container of a frame's pre-filtered channels
(`Prefiltered`) and the entry points that build one on the device.

`build_prefilter` sanitises host arrays (`channels.sanitize_channel`), uploads one flat plane
per component and hands them to `prefilter_device`, which forms depth's (pre, cov) planes
and runs the method's device build ('mip': `mip`; 'gaussian' and 'gaussian-pyramid':
`gaussian`; their edge-aware variants for depth-like channels with depth_filter 'edge'). The atlas is stored in the
build's precision ('float32' or 'float64', `jit_types`), and `lookup.sample` computes in it.
No host copy is made: `Prefiltered.host` reads levels back from the atlas on first access.
"""
from __future__ import annotations

import os
import time
from pathlib import Path
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..base.errors import SSCTError
from ..base.jit_types import check_precision, jit_types, upload
from ..base.settings import setting
from .channels import DEFAULT_CHANNELS, DEPTH_FILTERS, check_depth_filter, is_depth, sanitize_channel
from .levels import frozen_build, level_offsets, level_sizes, max_levels, run_together
from .record import BASELINE, CANDIDATE, FilterMethod, PrefilterKey


def _records() -> dict[str, FilterMethod]:
    """Every pre-filter record: the `RECORDS` of this package's modules, by rank (a new pre-filter
    is its own file here, plus its numpy twin in `ssct_drjit.testing`)."""
    import importlib
    import pkgutil
    found = []
    for info in pkgutil.iter_modules([str(Path(__file__).parent)]):
        if info.name == "registry":
            continue
        mod = importlib.import_module(f"{__package__}.{info.name}")
        found += list(getattr(mod, "RECORDS", ()))
    return {r.name: r for r in sorted(found, key=lambda r: r.rank)}



def question() -> tuple[str, str]:
    """(baseline, candidate): the names of the poster's question, MIP against Gaussian, from the
    records' roles."""
    role = {r.role: r.name for r in PREFILTERS.values() if r.role}
    return role[BASELINE], role[CANDIDATE]


@dataclass
class Prefiltered:
    """Pre-filtered channels of one frame, in one flat Dr.Jit atlas per channel.

    `levels` is the number of levels/slices built (0 .. levels-1). Level k of
    channel c starts at texel `offsets[k]` of `atlas[c]` (C floats per texel);
    `host[c][k]` is the same level as an h_k x w_k x C numpy array of the precision's
    dtype, read back from the atlas on first access (per level, then cached): building
    creates no host copy. Coordinates are level-0 pixels (u right, v down, (0, 0) =
    top-left corner).
    """
    method: str
    levels: int
    height: int
    width: int
    channels: tuple[str, ...]
    sizes: tuple[tuple[int, int], ...]      # (h_k, w_k) per level
    texel_sizes: tuple[float, ...]          # texel width of level k in level-0 pixels
    sigmas: tuple[float, ...]               # nominal blur of level k (level-0 pixels)
    offsets: tuple[int, ...]                # first texel of level k in the atlas
    components: dict[str, int]              # floats per texel (depth: 2 = premultiplied, coverage)
    atlas: dict[str, object] = field(repr=False)      # name -> types.Float
    tables: dict[str, object] = field(repr=False)     # offset/width/height (UInt32), inv_texel (Float)
    build_s: float = 0.0
    precision: str = "float32"                        # of host, atlas, inv_texel and every lookup
    depth_filter: str = "plain"                       # DEPTH_FILTERS: how depth-like channels were built
    _host_cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @classmethod
    def from_atlas(cls, method: str, sizes, atlas: dict, components: dict[str, int], precision: str,
                   depth_filter: str, build_s: float = 0.0) -> "Prefiltered":
        """The container of `atlas` (name -> types.Float, levels of `sizes` one after another),
        with the per-level tables the lookups read (opaque level count, offsets, sizes,
        1 / texel size)."""
        import drjit as dr
        T = jit_types(precision)
        filter_method = PREFILTERS[method]
        levels = len(sizes)
        offsets = level_offsets(sizes)
        texel = tuple(filter_method.texel_size(k) for k in range(levels))
        tables = {
            "max_level": dr.opaque(T.Float, float(levels - 1)),   # levels - 1, opaque: not in the code
            "offset": T.UInt32([int(o) for o in offsets]),
            "width": T.UInt32([int(s[1]) for s in sizes]),
            "height": T.UInt32([int(s[0]) for s in sizes]),
            "inv_texel": T.Float([1.0 / t for t in texel]),
        }
        return cls(method=method, levels=levels, height=sizes[0][0], width=sizes[0][1],
                   channels=tuple(atlas), sizes=tuple(sizes), texel_sizes=texel,
                   sigmas=tuple(filter_method.sigma(k) for k in range(levels)), offsets=offsets,
                   components=components, atlas=atlas, tables=tables, build_s=build_s,
                   precision=precision, depth_filter=depth_filter)

    @property
    def key(self) -> PrefilterKey:
        """Its identity (`record.PrefilterKey`): method, levels, precision, depth filter, layers."""
        return PrefilterKey(self.method, self.levels, self.precision, self.depth_filter,
                            2 if "depth1" in self.channels else 1)

    @property
    def types(self):
        """The Dr.Jit types of this pre-filter's precision (`jit_types`)."""
        return jit_types(self.precision)

    @property
    def host(self) -> "_HostLevels":
        """name -> levels (a sequence of h_k x w_k x C arrays), read back lazily (see class doc)."""
        return _HostLevels(self)

    def _host_level(self, name: str, k: int) -> np.ndarray:
        cache = self._host_cache.setdefault(name, [None] * self.levels)
        if cache[k] is None:
            import drjit as dr
            T = self.types
            c = self.components[name]
            h, w = self.sizes[k]
            idx = dr.arange(T.UInt32, h * w * c) + dr.opaque(T.UInt32, self.offsets[k] * c)
            vals = dr.gather(T.Float, self.atlas[name], idx)
            cache[k] = np.array(vals, dtype=T.numpy).reshape(h, w, c)
        return cache[k]


class _HostLevels(Mapping):
    """`Prefiltered.host`: channel name -> `_ChannelLevels`."""

    def __init__(self, pref: Prefiltered):
        self._pref = pref

    def __getitem__(self, name):
        if name not in self._pref.atlas:
            raise KeyError(name)
        return _ChannelLevels(self._pref, name)

    def __iter__(self):
        return iter(self._pref.channels)

    def __len__(self):
        return len(self._pref.channels)


class _ChannelLevels(Sequence):
    """The levels of one channel as numpy arrays, each read back on first access."""

    def __init__(self, pref: Prefiltered, name: str):
        self._pref, self._name = pref, name

    def __len__(self):
        return self._pref.levels

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        k = int(k)
        if k < 0:
            k += len(self)
        if not 0 <= k < len(self):
            raise IndexError(k)
        return self._pref._host_level(self._name, k)


def check_method(method: str) -> FilterMethod:
    """The registered pre-filter `method`, else a one-line SSCTError naming the choices."""
    if method not in PREFILTERS:
        raise SSCTError(f"filter: unknown pre-filter '{method}', choose one of {', '.join(PREFILTERS)}")
    return PREFILTERS[method]


def _check_levels(levels, h: int, w: int) -> int:
    if h < 1 or w < 1:
        raise SSCTError(f"channels: image size {h}x{w} is empty")
    top = max_levels(h, w)
    if levels is None:
        return top
    if int(levels) < 1:
        raise SSCTError(f"levels: must be >= 1, got {levels}")
    return min(int(levels), top)


def _check_build(method: str, precision: str, depth_filter: str):
    check_precision(precision)
    filter_method = check_method(method)
    check_depth_filter(depth_filter)
    return jit_types(precision), filter_method


def host_inputs(gbuffer_or_arrays, method: str, levels, channels, precision: str, depth_filter: str):
    """Validated arguments of a build from host arrays (a GBuffer, or a dict name -> HxW /
    HxWxC array): (types, FilterMethod, name -> array, h, w, levels clamped to `max_levels`)."""
    T, filter_method = _check_build(method, precision, depth_filter)
    if isinstance(gbuffer_or_arrays, dict):
        missing = [c for c in channels if c not in gbuffer_or_arrays]
        if missing:
            raise SSCTError(f"channels: {missing} not among the given arrays {sorted(gbuffer_or_arrays)}")
        arrays = {c: gbuffer_or_arrays[c] for c in channels}
    else:
        arrays = {c: getattr(gbuffer_or_arrays, c) for c in channels}
    shapes = {np.shape(a)[:2] for a in arrays.values()}
    if len(shapes) != 1:
        raise SSCTError(f"channels: all channels must share one HxW size, got {sorted(shapes)}")
    h, w = shapes.pop()
    return T, filter_method, arrays, h, w, _check_levels(levels, h, w)


def build_prefilter(gbuffer_or_arrays, method: str = "mip", levels: int | None = None,
                    channels: tuple[str, ...] = DEFAULT_CHANNELS,
                    precision: str = "float32", depth_filter: str = "plain") -> Prefiltered:
    """Pre-filter `channels` of a GBuffer (or a dict name -> HxW / HxWxC array) on the device.

    `levels`: number of levels to build (None = down to 1x1, see `max_levels`;
    larger values are clamped to that). Inputs are sanitised with
    `sanitize_channel` first (to float32), uploaded as one flat array per component in
    `precision` ('float32' | 'float64', the precision of the atlas and of `sample`), and
    filtered by `prefilter_device`. `depth_filter` ('plain' | 'edge', see `cluster`): how
    the depth-like channels are filtered.
    """
    t0 = time.perf_counter()
    T, _, arrays, h, w, levels = host_inputs(gbuffer_or_arrays, method, levels, channels, precision,
                                             depth_filter)
    planes = {}
    for name, a in arrays.items():
        a = sanitize_channel(name, a)
        a = a[..., None] if a.ndim == 2 else a
        planes[name] = [upload(T.Float, np.ascontiguousarray(a[..., c], dtype=T.numpy))
                        for c in range(a.shape[2])]
    pref = prefilter_device(planes, h, w, method, levels, precision, depth_filter)
    pref.build_s = time.perf_counter() - t0
    return pref


# a build is traced once per static shape and replayed (`_frozen_build`); $SSCT_FREEZE_BUILDS=0
# traces every build (the time it saves: bench/results/frame_time.md against a run with it off)
FREEZE_BUILDS = os.environ.get("SSCT_FREEZE_BUILDS", "1") != "0"
_FROZEN: dict[tuple, tuple] = {}      # key -> (the recording, its constants)


def _build_atlas(planes: dict[str, list], h: int, w: int, levels: int, T, filter_method, depth_filter: str) -> dict:
    """Every channel's atlas: depth as its (depth x coverage, coverage) pair, each built by the
    filter's steps (`edge_steps` for depth-like channels with `depth_filter` 'edge'), the
    channels side by side (`levels.run_together`)."""
    import drjit as dr
    builds = []
    for name, arrs in planes.items():
        if is_depth(name):
            cov = dr.isfinite(arrs[0])
            arrs = [dr.select(cov, arrs[0], 0.0), T.Float(cov)]
        steps = filter_method.edge_steps if (depth_filter == "edge" and is_depth(name)) else filter_method.steps
        builds.append(steps(list(arrs), h, w, levels, T))
    return dict(zip(planes, run_together(builds)))      # one kernel per pass for all channels


def _frozen_build(method: str, depth_filter: str, h: int, w: int, levels: int, precision: str,
                  layout: tuple) -> Callable:
    """`_build_atlas` traced once and replayed per static setting (filter, depth filter, size,
    levels, precision, channels and their planes; `levels.frozen_build`): a small frame's
    build costs its kernels, not Python's tracing."""
    T = jit_types(precision)
    filter_method = PREFILTERS[method]
    return frozen_build(_FROZEN, (method, depth_filter, h, w, levels, precision, layout),
                        lambda planes: _build_atlas(planes, h, w, levels, T, filter_method, depth_filter))


def prefilter_device(planes: dict[str, list], height: int, width: int, method: str, levels: int,
                     precision: str = "float32", depth_filter: str = "plain") -> Prefiltered:
    """Pre-filter flat Dr.Jit planes on the device; no per-pixel host work, no host copy.

    `planes[name]`: a list of `jit_types(precision).Float` arrays of width height * width
    (row-major), one per component, already sanitised (`sanitize_channel`'s rule); for
    `depth` ONE array (+inf = sky), from which the (depth * coverage, coverage) pair is
    formed here. `levels` is clamped to `max_levels` (None = all). Returns the atlas layout
    and tables of `Prefiltered.from_atlas`; `host` reads back lazily. `depth_filter` 'edge':
    the depth-like channels are built by the method's `edge_device`, the others as with 'plain'.
    """
    import drjit as dr

    T, filter_method = _check_build(method, precision, depth_filter)
    h, w = int(height), int(width)
    levels = _check_levels(levels, h, w)
    t0 = time.perf_counter()
    inputs = {}
    for name, arrs in planes.items():
        arrs = [arrs] if dr.is_array_v(arrs) else list(arrs)
        if is_depth(name) and len(arrs) != 1:
            raise SSCTError(f"channels: depth takes one plane (the sanitised depth), got {len(arrs)}")
        if not 1 <= len(arrs) <= 3:
            raise SSCTError(f"channels: {name} has {len(arrs)} planes, expected 1 to 3")
        for a in arrs:
            if not isinstance(a, T.Float):
                raise SSCTError(f"channels: {name} planes must be {T.Float.__name__} ({precision}), "
                                f"got {type(a).__name__}")
            if dr.width(a) != h * w:
                raise SSCTError(f"channels: {name} plane has {dr.width(a)} values, expected {h}x{w} = {h * w}")
        inputs[name] = arrs
    comps = {name: 2 if is_depth(name) else len(arrs) for name, arrs in inputs.items()}
    build = _frozen_build(method, depth_filter, h, w, levels, precision,
                          tuple((name, len(arrs)) for name, arrs in inputs.items())) if FREEZE_BUILDS else \
        (lambda planes_: _build_atlas(planes_, h, w, levels, T, filter_method, depth_filter))
    import gc
    enabled = gc.isenabled()
    gc.disable()        # a collection inside a recording can free other Dr.Jit variables: Dr.Jit aborts
    try:
        atlas = build(inputs)
    finally:
        if enabled:
            gc.enable()
    dr.eval(*atlas.values())
    dr.sync_thread()
    return Prefiltered.from_atlas(method, level_sizes(PREFILTERS[method].texel_size, h, w, levels), atlas, comps, precision,
                                  depth_filter, build_s=time.perf_counter() - t0)


PREFILTERS: dict[str, FilterMethod] = _records()     # name -> record, by rank ('mip', 'gaussian', 'gaussian-pyramid')


@dataclass
class Settings:
    """The pre-filter's settings (TraceParams fields): which filter, how many levels, and how
    depth-like channels are averaged."""
    filter: str = setting("mip", "pre-filter of depth, normals and colour", tuple(PREFILTERS), place=10)
    levels: int | None = setting(None, "pre-filter levels to build (None = down to 1x1)", place=12)
    depth_filter: str = setting("plain", "depth pre-filter: 'plain' (averaged as the filter says, as the poster) or 'edge' (a footprint's depth is the mean of its nearest surface: no average across a depth discontinuity)", DEPTH_FILTERS, place=27)

    def check(self) -> None:
        check_method(self.filter)
        if self.levels is not None and int(self.levels) < 1:
            raise SSCTError(f"levels: must be >= 1, got {self.levels}")
        check_depth_filter(self.depth_filter)
