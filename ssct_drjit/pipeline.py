"""The one experiment chain that `ssct run`, `ssct sweep`, `ssct thresholds` and bench/ share:
scene -> GBuffer -> path-traced reference -> (pre-filter) -> trace -> metrics.

- `FrameSpec` names a frame: scene, roughness, resolution, overrides, GBuffer and reference
  settings (hashable, picklable: it is what a Dask task receives).
- `prepare_frame(spec)` makes its `Frame`: GBuffer, reference (cached on disk), masks and
  composite base. This is the expensive part.
- `score(frame, params)` traces the frame with one `TraceParams` (first call, then warm
  frames) and scores the reflection against the reference: a `Score`.

The settings each caller starts from live here (`RUN_GBUFFER`, `RUN_REFERENCE`, `CI_*`, the
metrics and masks scored, `parse_res`); each stage's own defaults are the fields of its parameter
dataclass (`gbuffer.settings.GBufferSettings`, `reference.ReferenceParams`, `probe.ProbeParams`,
`trace.TraceParams`). A `Frame` pickles without its loaded Mitsuba scene, so it travels between
processes.
"""
from __future__ import annotations

import gc
import time
from collections import OrderedDict
from dataclasses import asdict, dataclass, field

import numpy as np

from .measure.budget import SCREEN_MASKS
from .base.errors import SSCTError
from .gbuffer.settings import GBufferSettings
from .probe import ProbeParams
from .measure.metrics import DEFAULT_METRICS
from .reference import ReferenceParams

DEFAULT_MASKS = SCREEN_MASKS             # every score: the glossy pixels, on and off screen
DEFAULT_RES = (320, 240)                 # W, H of `ssct run`
MAX_PIXELS = 16384 * 16384               # the largest frame a resolution may name


def parse_res(text) -> tuple[int, int]:
    """'WxH' -> (W, H) pixels, both integers >= 1; ValueError saying what is wrong otherwise."""
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise ValueError("expected WxH, e.g. 64x64") from None
    if w < 1 or h < 1:
        raise ValueError("width and height must be >= 1")
    if w * h > MAX_PIXELS:
        raise ValueError(f"{w * h} pixels, more than the {MAX_PIXELS} (16384 x 16384) a frame may have")
    return w, h


# The settings each caller starts from:
RUN_GBUFFER = GBufferSettings(direct_spp=32, albedo_spp=32)   # `ssct run`, `ssct gbuffer`, sweeps without [gbuffer], FrameSpec
REFERENCE_GBUFFER = GBufferSettings(direct_spp=1, albedo_spp=16)   # `ssct reference`: geometry and the glossy mask only
RUN_REFERENCE = ReferenceParams(target_rel_error=0.05, spp_max=1024, full_spp=32)   # `ssct run`: ~15 s at 320x240
SWEEP_REFERENCE = ReferenceParams()                  # sweeps without [reference]: 2% noise, <= 4096 spp
CI_GBUFFER = GBufferSettings(direct_spp=16, albedo_spp=16)          # tests/thresholds.toml's cases (layers 2 where a case traces two)
CI_PROBE = ProbeParams(res=32, spp=8)                # 64x32 probes of the CI cases
# quick; cached per machine. The estimator and allocation tests/thresholds.toml was measured with
# (uniform batches of independent samples, one `direct` call; the defaults now differ)
CI_REFERENCE = ReferenceParams(target_rel_error=0.05, spp_max=512, spp_batch=32, min_batches=4,
                               seed=0, full_spp=0, adaptive=False, sampler="independent",
                               direct_samples=1, estimator="direct")


@dataclass(frozen=True)
class FrameSpec:
    """What one frame is made from. `scene`: a built-in name or a Mitsuba XML path;
    `roughness`: GGX alpha for every roughness key (None: the scene's own); `res`: (W, H)
    pixels; `overrides`: ((stable key, value), ...) applied after the roughness; `path_frame`:
    (motion, frames, step px, k) for frame k of a camera path (`paths.PathSpec`), () for the
    scene's own camera."""
    scene: str
    roughness: float | None = None
    res: tuple[int, int] = DEFAULT_RES
    overrides: tuple[tuple[str, str], ...] = ()
    gbuffer: GBufferSettings = RUN_GBUFFER
    reference: ReferenceParams = ReferenceParams()
    probe: ProbeParams = ProbeParams()
    path_frame: tuple = ()
    # the unit protocol a sweep runs on (paths.PathSpec has the same members)
    is_path = False
    frames = 1
    references_per_frame = 1

    @property
    def still(self) -> "FrameSpec":
        """The frame itself (a path's: its frame 0)."""
        return self

    @property
    def key(self) -> str:
        """A stable hex digest of the spec (the same in every process and machine)."""
        d = [self.scene, self.roughness, list(self.res), [list(o) for o in self.overrides],
             self.gbuffer.key_dict(), asdict(self.reference), asdict(self.probe)]
        from .base.keys import digest
        return digest(d + [list(self.path_frame)] if self.path_frame else d, 16)

    @property
    def label(self) -> str:
        from pathlib import Path
        name = Path(self.scene).stem if self.scene.endswith(".xml") else self.scene
        return f"{name} a={self.roughness if self.roughness is not None else 'scene'} {self.res[0]}x{self.res[1]}"


@dataclass
class Frame:
    """A prepared frame: inputs of the tracer and everything its output is judged against."""
    spec: FrameSpec
    is_path = False               # paths.PreparedPath: True
    gbuffer: object               # gbuffer.GBuffer
    reference: object             # reference.Reference
    masks: dict[str, np.ndarray]  # metrics.standard_masks of the reference (HxW bool)
    base: np.ndarray              # HxWx3 emission + direct: the composite without reflections
    scene_name: str
    content_hash: str
    overrides: dict = field(default_factory=dict)
    gbuffer_s: float = 0.0        # wall seconds to load the scene and render the GBuffer
    scene_s: float = 0.0          # of which loading the scene
    reference_s: float = 0.0      # wall seconds to get the reference (render, or load when cached)
    reference_cached: bool = False
    probe: object = None          # probe.Probe at the camera (fallback 'probe'), None if not made
    probe_s: float = 0.0          # wall seconds to get the probe (render, or load when cached)
    loaded: object = None         # scenes.LoadedScene of this process (not pickled)
    floor_maps: dict = field(default_factory=dict, repr=False)   # metrics.evaluate's noise-floor maps of this reference

    def __getstate__(self):
        state = dict(self.__dict__)
        state["loaded"] = None        # a Mitsuba scene does not pickle; the arrays do
        return state


def prepare_frame(spec: FrameSpec, cache_dir=None, variant: str | None = None, progress=None,
                  with_reference: bool = True, with_probe: bool | None = None) -> Frame:
    """Load the scene, render the GBuffer, get the reference and the reflection probe (both
    from `cache_dir` when there).

    `progress(spp, noise_level)` follows the reference's convergence. `with_reference=False`
    makes the GBuffer only (reference, masks: None); `with_probe` defaults to `with_reference`."""
    from .scenes import load_scene
    from .preflight import check_spec
    check_spec(spec, reference=with_reference)
    t0 = time.perf_counter()
    loaded = load_scene(spec.scene, dict(spec.overrides), spec.roughness, variant)
    return frame_on_scene(spec, loaded, cache_dir, progress, with_reference, with_probe,
                          scene_s=time.perf_counter() - t0)


def frame_on_scene(spec: FrameSpec, loaded, cache_dir=None, progress=None, with_reference: bool = True,
                   with_probe: bool | None = None, scene_s: float = 0.0) -> Frame:
    """`prepare_frame` on a scene already loaded (`scenes.load_scene`), at its sensor's present
    pose (a camera path moves it); `scene_s`: the load's seconds, charged to the GBuffer."""
    from .gbuffer import render_gbuffer
    from .reference import get_reference
    from .trace import composite_base
    t0 = time.perf_counter() - scene_s
    g = render_gbuffer(loaded, *spec.res, direct_spp=spec.gbuffer.direct_spp,
                       albedo_spp=spec.gbuffer.albedo_spp, seed=spec.gbuffer.seed, layers=spec.gbuffer.layers)
    gbuffer_s = time.perf_counter() - t0
    ref, cached, masks, reference_s = None, False, None, 0.0
    if with_reference:
        t1 = time.perf_counter()
        ref, cached = get_reference(loaded, g, spec.reference, cache_dir=cache_dir, progress=progress)
        reference_s = time.perf_counter() - t1
        masks = frame_masks(ref)
    probe, probe_s = None, 0.0
    if with_reference if with_probe is None else with_probe:
        from .probe import get_probe
        t2 = time.perf_counter()
        probe, _ = get_probe(loaded, g, spec.probe, cache_dir=cache_dir)
        probe_s = time.perf_counter() - t2
    gc.collect()      # the render's Mitsuba plugins sit in reference cycles: free them here, not in a later recording
    return Frame(spec=spec, gbuffer=g, reference=ref, masks=masks, base=composite_base(g),
                 scene_name=loaded.name, content_hash=loaded.content_hash,
                 overrides=dict(loaded.overrides), gbuffer_s=gbuffer_s, scene_s=scene_s, reference_s=reference_s,
                 reference_cached=cached, probe=probe, probe_s=probe_s, loaded=loaded)


def frame_masks(ref) -> dict[str, np.ndarray]:
    """all / glossy / onscreen / offscreen of a reference, the screen masks from its rungs
    (`budget.screen_masks`: on screen where R1 carries >= 90% of R0's energy; black pixels in
    neither)."""
    from .measure.budget import screen_masks
    return {"all": np.ones_like(ref.glossy), **screen_masks(ref.glossy, ref.radiance, ref.rung1())}


@dataclass
class Score:
    """One traced and scored configuration of a frame."""
    params: object                # trace.TraceParams
    result: object                # trace.TraceResult of the last (warm) call
    first: dict                   # timings of the first call (recording, compile), seconds
    warm: dict | None             # median timings of the warm calls (None when warm = 0)
    wall_s: float                 # wall seconds of all calls together
    rows: list                    # metrics.MetricRow per (metric, mask)
    prefilter_s: float = 0.0      # seconds to build the shared pre-filter (0 when reused)
    prefilter_shared: bool = False
    score_s: float = 0.0          # wall seconds of the whole `score` call (pre-filter, traces, metrics)
    probe_prefilter_s: float = 0.0   # seconds to GGX-convolve the frame's probe (0: reused or unused)


# Pre-filters of recent frames, shared by configurations that need the same one (per process), keyed
# by the GBuffer's content (`GBuffer.content_key`): never by the frame's spec, which a GBuffer rendered
# again on another CPU, or read from committed inputs, shares without sharing its content.
_PREFILTERS: OrderedDict = OrderedDict()
_PREFILTER_KEEP = 4


def shared_prefilter(frame: Frame, params) -> tuple[object, float, bool]:
    """(Prefiltered, build seconds, reused?) of `frame` for `params`' filter, level cap and
    precision: every level down to 1x1 (or `params.levels`), so that any cone mapping or
    quality setting can share it, in any order, on any worker. Results equal a trace that
    builds its own pre-filter (`trace`'s contract, tested)."""
    from .prefilter import PrefilterKey, max_levels
    from .trace import prefilter_gbuffer
    g = frame.gbuffer
    full = max_levels(g.height, g.width)
    n = full if params.levels is None else min(int(params.levels), full)
    key = (g.content_key(), *PrefilterKey.of(params, n).astuple())
    if key in _PREFILTERS:
        _PREFILTERS.move_to_end(key)
        return _PREFILTERS[key][0], 0.0, True
    t0 = time.perf_counter()
    pref = prefilter_gbuffer(g, params, n)
    _PREFILTERS[key] = (pref, time.perf_counter() - t0)
    while len(_PREFILTERS) > _PREFILTER_KEEP:
        _PREFILTERS.popitem(last=False)
    return pref, _PREFILTERS[key][1], False


MASK_NAMES = ("all", "glossy", "onscreen", "offscreen", "discontinuity")   # what a score's `masks` may name


def frame_discontinuity(frame: Frame) -> np.ndarray:
    """The frame's discontinuity mask (`discontinuity`): glossy pixels whose footprint at the hit
    of SSCT with the poster's defaults (MIP; one tracer for every configuration of the frame, so
    that the mask is the frame's) straddles a depth discontinuity."""
    from .measure.discontinuity import poster_mask
    return poster_mask(frame.gbuffer, frame.masks["glossy"])


def evaluate_result(frame: Frame, result, metrics=DEFAULT_METRICS, masks=DEFAULT_MASKS) -> list:
    """MetricRows of a TraceResult of this frame's GBuffer against the frame's reference (the
    same result can be judged against the references of several seeds)."""
    from .measure.metrics import evaluate
    if "discontinuity" in masks and "discontinuity" not in frame.masks:
        frame.masks["discontinuity"] = frame_discontinuity(frame)
    chosen = {m: frame.masks[m] for m in masks if m in frame.masks}
    return evaluate(result.reflection, frame.reference.radiance, chosen, list(metrics),
                    variance=frame.reference.variance, base=frame.base, floor_maps=frame.floor_maps)


def score(frame: Frame, params, metrics=DEFAULT_METRICS, masks=DEFAULT_MASKS, warm: int = 1,
          mode: str = "symbolic", share_prefilter: bool = True) -> Score:
    """Trace `frame` with `params` (a first call, then `warm` timed calls) and score the
    reflection against the reference over `masks`: relMSE etc. on the glossy contribution,
    the perceptual metrics on the composite (base + reflection)."""
    from .trace import timed_frames
    t_score = time.perf_counter()
    params = params.validate()
    if frame.reference is None:
        raise SSCTError(f"{frame.spec.label}: the frame was prepared without a reference")
    pref, pref_s, reused = shared_prefilter(frame, params) if share_prefilter else (None, 0.0, False)
    probe, probe_s = frame_probe(frame, params)
    t0 = time.perf_counter()
    result, first, warm_t = timed_frames(frame.gbuffer, params, mode=mode, prefiltered=pref, warm=warm,
                                         probe=probe)
    wall = time.perf_counter() - t0
    rows = evaluate_result(frame, result, metrics, masks)
    return Score(params=params, result=result, first=first, warm=warm_t, wall_s=wall, rows=rows,
                 prefilter_s=pref_s, prefilter_shared=reused, score_s=time.perf_counter() - t_score,
                 probe_prefilter_s=probe_s)


def frame_probe(frame: Frame, params) -> tuple[object, float]:
    """(the frame's pre-filtered probe, seconds spent pre-filtering it now) for a trace with
    `params`; (None, 0) without the probe fallback. Pre-filtered once per process and probe,
    like an engine's offline bake, so it is not part of a frame's time."""
    if params.fallback != "probe":
        return None, 0.0
    if frame.probe is None:
        raise SSCTError(f"{frame.spec.label}: fallback 'probe' needs the frame's probe "
                        "(prepare_frame(..., with_probe=True))")
    from .trace import prefiltered_probe
    t0 = time.perf_counter()
    return prefiltered_probe(frame.probe, params.precision), time.perf_counter() - t0
