"""Preflight: what `run`, `trace`, `reference`, `sweep` and the API check before any stage
starts, and what a frame will need.

`check_scene` resolves a scene name or file before any work (one line naming the choices);
`scene_label` is how pages and rows name a scene given as a file (its path relative to the
working directory when it lies under it, else its file name: never a path of the machine);
`memory_estimate` sizes a frame's stages (bytes, float32) from its resolution, pre-filters,
layers and the reference's batch, and `check_memory` refuses a frame whose largest stage does
not fit this machine's memory, in one line that says what it needs and what there is.

The model (`memory_estimate`): the GBuffer's host and device channels (GBUFFER_FLOATS per
pixel, LAYER1_FLOATS more with a second layer); each pre-filter's atlas of the traced channels
(PREFILTER_FLOATS per texel; MIP's levels 4/3 of level 0, the Gaussian stack one full slice per
level, the Gaussian pyramid 3 full slices plus a MIP tail) twice over (the build's passes); the
tracer's lanes (TRACE_LANE_BYTES of loop state each); a reference launch (spp_batch samples per
pixel, at most `reference.LAUNCH_SAMPLES_MAX` in one wavefront, REFERENCE_SAMPLE_BYTES each, as
Mitsuba's path state holds them) and its per-pixel accumulators (REFERENCE_PIXEL_BYTES).
"""
from __future__ import annotations

import os
import platform
from pathlib import Path

from .base.errors import SSCTError

GBUFFER_FLOATS = 40          # the channels on host and device, and the render's AOV buffers
LAYER1_FLOATS = 20           # a second layer's channels and its render
PREFILTER_FLOATS = 8         # depth (pre, cov), normal, direct: the traced channels
TRACE_LANE_BYTES = 256       # a lane's loop state and outputs (march, refinement, shading)
REFERENCE_SAMPLE_BYTES = 160  # one path sample's wavefront state in Mitsuba's LLVM backend
REFERENCE_PIXEL_BYTES = 96    # a reference pixel's accumulators (sums, squares, batch means)
GIB = 1024 ** 3


def check_scene(source: str) -> str:
    """`source` if it names a built-in scene or an existing Mitsuba .xml file; else a one-line
    SSCTError naming the choices (before any stage runs; `scenes.check_source`)."""
    from .scenes.loading import check_source
    return check_source(source)


def check_loads(sources) -> None:
    """Load every Mitsuba file among `sources` once (built-ins are code): malformed XML, a
    misspelt plugin or a bad default are one-line errors before a sweep's first bar."""
    from .scenes import BUILTIN, load_scene
    for source in dict.fromkeys(str(s) for s in sources):
        if source not in BUILTIN:
            load_scene(source)


def scene_label(source: str) -> str:
    """How pages name a scene: a built-in's name; a file's path relative to the working
    directory when it lies below it, else the file's name (no machine path)."""
    from .scenes import BUILTIN
    source = str(source)
    if source in BUILTIN:
        return source
    path = Path(source)
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return path.name


def _levels(w: int, h: int) -> int:
    from .prefilter import max_levels
    return max_levels(h, w)


def prefilter_texels(method: str, w: int, h: int) -> float:
    """Texels of one channel's atlas, all levels (level 0 = w h): the filter record's estimate."""
    from .prefilter import PREFILTERS
    return PREFILTERS[method].texels(w, h, _levels(w, h))


def memory_estimate(res, filters=("mip",), layers: int = 1, spp_batch: int = 64, lanes: int = 1,
                    reference: bool = True) -> dict[str, float]:
    """Bytes each stage of one frame holds at its peak (float32), by stage name:
    'gbuffer', 'prefilter <method>' per pre-filter, 'trace', 'reference' (see the module doc)."""
    w, h = (int(v) for v in res)
    n = w * h
    out = {"gbuffer": n * 4.0 * (GBUFFER_FLOATS + (LAYER1_FLOATS if layers == 2 else 0))}
    for f in filters:
        out[f"prefilter {f}"] = 2.0 * 4.0 * PREFILTER_FLOATS * (1 + (layers == 2)) * prefilter_texels(f, w, h)
    out["trace"] = n * float(lanes) * TRACE_LANE_BYTES
    if reference:
        from .reference.batches import LAUNCH_SAMPLES_MAX
        out["reference"] = (min(n * float(spp_batch), LAUNCH_SAMPLES_MAX) * REFERENCE_SAMPLE_BYTES
                            + n * REFERENCE_PIXEL_BYTES)
    return out


def path_held_bytes(res, frames: int, layers: int = 1, references: int = 2) -> float:
    """Bytes a camera path holds besides its current frame's peak stage: every other frame's
    GBuffer and its references' pixels (`references` per frame: 2 with floor 'seeds')."""
    w, h = (int(v) for v in res)
    n = w * h
    per_frame = n * 4.0 * (GBUFFER_FLOATS + (LAYER1_FLOATS if layers == 2 else 0)) + references * n * REFERENCE_PIXEL_BYTES
    return max(0, int(frames) - 1) * per_frame


STAGE_NAMES = {"gbuffer": "the GBuffer", "prefilter mip": "the MIP pyramid",
               "prefilter gaussian": "the Gaussian stack", "prefilter gaussian-pyramid": "the Gaussian pyramid",
               "trace": "the tracer's lanes", "reference": "a reference batch"}


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo), else platform.processor()."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_memory() -> int:
    """This machine's memory in bytes (MemTotal; the cgroup limit when one is set and lower)."""
    total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    for f in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            v = Path(f).read_text().strip()
        except OSError:
            continue
        if v.isdigit() and 0 < int(v) < total:
            total = int(v)
    return int(total)


def check_memory(res, filters=("mip",), layers: int = 1, spp_batch: int = 64, lanes: int = 1,
                 reference: bool = True, what: str | None = None, available: int | None = None,
                 held: float = 0.0) -> dict:
    """`memory_estimate`, refused with a one-line SSCTError when the largest stage needs more
    than `available` (default: this machine's memory). `what`: the flag that set the size."""
    est = memory_estimate(res, filters, layers, spp_batch, lanes, reference)
    have = machine_memory() if available is None else int(available)
    stage, need = max(est.items(), key=lambda kv: kv[1])
    need += held
    if need > have:
        w, h = (int(v) for v in res)
        extra = " and a camera path's other frames" if held else ""
        raise SSCTError(f"{what or f'--res {w}x{h}'}: ~{_gib(need)} GiB for {STAGE_NAMES.get(stage, stage)}{extra}, "
                        f"this machine has {_gib(have)} GiB")
    return est


def _gib(b: float) -> str:
    return f"{b / GIB:.1f}" if b < 10 * GIB else f"{b / GIB:.0f}"


def check_spec(spec, filters=("mip",), lanes: int = 1, reference: bool = True, path=None) -> None:
    """A `pipeline.FrameSpec` before any stage: its scene, its settings and its memory (with
    `path`, a `paths.PathParams`, that of a camera path's held frames too)."""
    check_scene(spec.scene)
    spec.gbuffer.validate()
    spec.reference.validate()
    held = 0.0 if path is None else path_held_bytes(spec.res, path.frames, spec.gbuffer.layers,
                                                    path.references_per_frame)
    check_memory(spec.res, filters, spec.gbuffer.layers, spec.reference.spp_batch, lanes, reference, held=held)
