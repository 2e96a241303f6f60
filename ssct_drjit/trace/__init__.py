"""The `trace` stage: Screen Space Cone Tracing (Hermanns & Franke) on Dr.Jit.

One frame is: one upload of the GBuffer channels (`skips.upload`), then device kernels only
(sanitising, the traced mask and skips, the level bound, the pre-filter, compaction, the
march, refinement and shading: `kernels`), then one readback of the outputs. See
`kernels` for the algorithm, `skips` for the sanitisation rule, `params` for TraceParams.

`from ssct_drjit.trace import trace, TraceParams` is the API; the submodules are
params (no Dr.Jit), cones, skips, kernels, outputs.
"""
from __future__ import annotations

import contextlib
import gc
import sys
import time
from dataclasses import replace

import drjit as dr  # the package __init__ has pointed Dr.Jit at libLLVM already
import numpy as np

from ..errors import SSCTError
from ..jit_types import jit_types
from .. import prefilter as pf
from ..probe import probe_view
from . import hiz, kernels
from .cones import CONE_MAPPINGS, cone_ggx_energy, cone_roughness
from .outputs import composite, composite_base, to_srgb8, write_png, write_trace_outputs
from .params import (CONE_MAPPING_NAMES, FILTERS, GGX_ENERGY_SHARE, MAX_CONE_ANGLE, MIN_NORMAL_LENGTH,
                     MISS_UV, MODES, TraceParams, TraceResult)
from .skips import (LAYER1_CHANNELS, LEVEL_MARGIN, TRACE_CHANNELS, frame_mask, level_bound, levels_needed, skipped_pixels,
                    traced_mask, upload)

__all__ = ["trace", "TraceParams", "prefiltered_probe", "TraceResult", "CONE_MAPPINGS", "MODES", "MISS_UV", "TRACE_CHANNELS",
           "levels_needed", "traced_mask", "skipped_pixels", "composite", "composite_base",
           "write_trace_outputs", "write_png", "to_srgb8"]


def _check_prefiltered(pref, params: TraceParams, f, needed: int, cap_binds: bool) -> None:
    """A shared pre-filter must be this frame's: same method, precision and size, the traced channels,
    level-0 depth coverage equal to the frame's (checked on the device), and enough levels
    (exactly `needed` when the `levels` cap binds, since the clamp to the last level then shapes
    the result)."""
    H, W = f.height, f.width
    if not isinstance(pref, pf.Prefiltered):
        raise SSCTError(f"prefiltered: expected a prefilter.Prefiltered, got {type(pref).__name__}")
    if pref.method != params.filter:
        raise SSCTError(f"prefiltered: built with filter '{pref.method}', the trace uses '{params.filter}'")
    if pref.precision != params.precision:
        raise SSCTError(f"prefiltered: built in precision '{pref.precision}', "
                        f"the trace uses '{params.precision}'")
    if (pref.height, pref.width) != (H, W):
        raise SSCTError(f"prefiltered: size {pref.width}x{pref.height} differs from the GBuffer's {W}x{H}")
    if getattr(pref, "depth_filter", "plain") != params.depth_filter:
        raise SSCTError(f"prefiltered: built with depth_filter '{getattr(pref, 'depth_filter', 'plain')}', "
                        f"the trace uses '{params.depth_filter}'")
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


def prefilter_frame(f, method: str, levels: int, precision: str = "float32",
                    depth_filter: str = "plain") -> "pf.Prefiltered":
    """Pre-filter the traced channels of an uploaded frame (`skips.upload`) on the device
    (with a second layer also its slab back `depth1` and colour `direct1`)."""
    T = jit_types(precision)
    planes = {"depth": [T.Float(f.depth)],
              "normal": [T.Float(f.normal[c]) for c in range(3)],
              "direct": [T.Float(f.direct[c]) for c in range(3)]}
    if f.depth1 is not None:
        planes["depth1"] = [T.Float(f.depth1)]
        planes["direct1"] = [T.Float(f.direct1[c]) for c in range(3)]
    return pf.prefilter_device(planes, f.height, f.width, method, levels, precision,
                               depth_filter=depth_filter)


def prefilter_gbuffer(gbuffer, params: TraceParams, levels: int) -> "pf.Prefiltered":
    """The pre-filter `trace(gbuffer, params)` would build, with `levels` levels: to share
    between the configurations of a sweep (`trace(..., prefiltered=)`)."""
    f = upload(gbuffer, layers=params.layers)
    return prefilter_frame(f, params.filter, levels, params.precision, params.depth_filter)


def _ratio_resolve(idx, lanes, sto, samples, own, f, screen, T, n, n_pix, params, mode):
    """The reflection of `kernels.ratio_resolve`: the lanes' samples laid out per pixel and
    ray over the full frame (pdf 0 where none), resolved over 3x3 pixels, times the albedo."""
    n_r = int(params.rays)
    slot = lanes * n_r + sto.ray_id
    full = []
    for x in samples:
        z = dr.zeros(type(x), n_pix * n_r)
        dr.scatter(z, x, slot)
        full.append(z)
    dr.eval(*full)
    resolved, use = kernels.ratio_resolve(idx, n_r, f.depth, f.normal, f.roughness, tuple(full), screen,
                                          own, T, mode)
    albedo = T.Vector3f(dr.gather(type(f.glossy_albedo), f.glossy_albedo, idx))
    out = dr.select(use, resolved * albedo, own)
    return T.Vector3f(*(dr.select(dr.isfinite(out[i]), out[i], 0.0) for i in range(3)))


_TABLES: dict = {}


def _albedo_table(T):
    """brdf_table's A(alpha, mu) (GGX albedo without Fresnel) on the device, once per precision."""
    from ..brdf_table import table
    key = T.numpy
    if key not in _TABLES:
        _TABLES[key] = T.Float(np.ascontiguousarray(table()[0]).ravel().astype(T.numpy))
    return _TABLES[key]


def _kernel_stats(history) -> dict:
    jit = [h for h in history if h.get("type") == dr.KernelType.JIT]
    return {"kernels": len(jit),
            "kernel_exec_s": sum(h.get("execution_time", 0.0) for h in history) / 1e3,
            "jit_compile_s": sum(h.get("backend_time", 0.0) for h in jit) / 1e3,
            "jit_codegen_s": sum(h.get("codegen_time", 0.0) for h in jit) / 1e3,
            "kernels_compiled": sum(1 for h in jit if not h.get("cache_hit", 0))}


class _Clock:
    """Wall time and kernel history per stage; each stage ends with a device sync."""

    def __init__(self):
        self.t = time.perf_counter()
        self.wall, self.kern = {}, {}
        self.history = []
        dr.kernel_history_clear()

    def lap(self, name):
        dr.sync_thread()
        now = time.perf_counter()
        self.wall[name] = self.wall.get(name, 0.0) + now - self.t
        h = dr.kernel_history()
        dr.kernel_history_clear()
        self.kern[name] = self.kern.get(name, 0.0) + sum(x.get("execution_time", 0.0) for x in h) / 1e3
        self.history += h
        self.t = time.perf_counter()


def _probe_for(probe, params: TraceParams):
    """A PrefilteredProbe in the trace's precision, from a Probe, a PrefilteredProbe or a path."""
    from .. import probe as pr
    if probe is None:
        raise SSCTError("fallback: 'probe' needs a probe (trace(..., probe=...), --probe FILE)")
    if isinstance(probe, (str, bytes)) or hasattr(probe, "__fspath__"):
        probe = _loaded_probe(probe)
    if isinstance(probe, pr.Probe):
        probe = prefiltered_probe(probe, params.precision)
    if not isinstance(probe, pr.PrefilteredProbe):
        raise SSCTError(f"probe: expected a probe.Probe or probe.PrefilteredProbe, got {type(probe).__name__}")
    if probe.precision != params.precision:
        raise SSCTError(f"probe: pre-filtered in precision '{probe.precision}', the trace uses '{params.precision}'")
    return probe


_PROBES: dict = {}
_PROBE_FILES: dict = {}


def _loaded_probe(path):
    """A probe file, loaded once per (path, modification time): a path given to every `trace`
    call would otherwise be read and GGX-convolved again on every frame."""
    import os
    from .. import probe as pr
    key = os.path.realpath(os.fsdecode(path))
    try:
        stamp = os.stat(key).st_mtime_ns
    except OSError:
        return pr.load_probe(path)            # names the missing file
    hit = _PROBE_FILES.get(key)
    if hit is None or hit[0] != stamp:
        _PROBE_FILES.clear()                  # one file kept: a sweep of files would hold them all
        hit = _PROBE_FILES[key] = (stamp, pr.load_probe(path))
    return hit[1]


def prefiltered_probe(probe, precision: str = "float32"):
    """The pre-filtered levels of a `probe.Probe` (built once per probe object and precision in
    this process, like an engine's offline probe bake; not part of a frame's time)."""
    from .. import probe as pr
    key = (id(probe), precision)
    hit = _PROBES.get(key)
    if hit is None or hit[0] is not probe:
        if len(_PROBES) >= 4:
            _PROBES.pop(next(iter(_PROBES)))
        hit = _PROBES[key] = (probe, pr.prefilter_probe(probe, precision=precision))
    return hit[1]


def trace(gbuffer, params: TraceParams | None = None, mode: str = "symbolic",
          prefiltered: "pf.Prefiltered | None" = None, profile: bool = False, probe=None) -> TraceResult:
    """Trace glossy reflections of one GBuffer frame (see `kernels` for the algorithm).

    `mode` ('symbolic' | 'evaluated') is forwarded to both loops' `dr.hint`; in 'symbolic'
    mode the per-ray work is a frozen function (`kernels.rays_frozen`), replayed on repeated
    frames of the same configuration. `prefiltered`: a `prefilter.Prefiltered` of this GBuffer
    (same filter and size, at least `levels_needed` levels; exactly that many when
    `params.levels` caps them) to share between calls (sweeps); else the needed levels of
    depth, normal and direct are built here, on the device. Results are the same either way.
    `params.precision`: 'float32' computes with mi.Float / mi.Vector3f exactly, 'float64' with
    Float64 / Array3f64 (pre-filter included); outputs are float32, 'float64' also keeps the
    uncast reflection in `TraceResult.reflection64`.
    `profile`: evaluate the march, refinement and shading separately (unfrozen) to time them.
    `probe` (params.fallback 'probe'): a `probe.Probe`, its `probe.PrefilteredProbe`, or a
    probe EXR path; a Probe is pre-filtered once per process (`prefiltered_probe`).

    Timings (seconds, wall clock per stage, each ending with a device sync): upload_s,
    mask_s (sanitise, traced mask, skips, level bound), prefilter_s (device build, 0 when
    shared), trace_s (compaction, march, refinement, shading, full-frame scatter),
    readback_s, wall_s (the whole call), host_other_s (wall_s minus the stages: argument
    checks and result assembly); kernel_exec_s / jit_compile_s / jit_codegen_s /
    kernels / kernels_compiled from `dr.kernel_history()` over the whole call, and per stage
    `<stage>_kernel_s`; compile_s = jit_compile_s + jit_codegen_s (0 on a warm frame);
    with `profile`, march_kernel_s / refine_kernel_s / shade_kernel_s.
    """
    import mitsuba as mi
    t_call = time.perf_counter()
    params = (params or TraceParams()).validate()
    if mode not in MODES:
        raise SSCTError(f"mode: unknown loop mode '{mode}', choose one of {', '.join(MODES)}")
    T = jit_types(params.precision)
    cam = gbuffer.camera
    H, W = int(gbuffer.height), int(gbuffer.width)
    if (cam.height, cam.width) != (H, W):
        raise SSCTError(f"gbuffer: camera size {cam.width}x{cam.height} differs from depth {W}x{H}")
    max_t = float(params.max_distance) if params.max_distance is not None else float(cam.far_clip)
    N_PIX = H * W
    pprobe = _probe_for(probe, params) if params.fallback == "probe" else None

    with dr.scoped_set_flag(dr.JitFlag.KernelHistory):
        clock = _Clock()
        f = upload(gbuffer, need_f0=params.min_f0 > 0, layers=params.layers)
        dr.eval(f.depth, f.normal, f.direct, f.glossy_albedo, f.roughness, f.rough_ok, f.f0_max,
                f.depth1, f.direct1)
        clock.lap("upload")

        mask = frame_mask(f, params)
        dr.eval(mask)
        levels_full = pf.max_levels(H, W)
        # sssr traces rays (zero cones): level 0 is all it reads
        reach = 1 if params.method == "sssr" else level_bound(f, replace(params, levels=None), mask, cam)
        levels = reach if params.levels is None else min(reach, int(params.levels))
        cap_binds = levels < reach          # the `levels` cap, not the cones, decides the count
        clock.lap("mask")

        if prefiltered is not None:
            _check_prefiltered(prefiltered, params, f, levels, cap_binds)
            pref = prefiltered
        else:
            pref = prefilter_frame(f, params.filter, levels, params.precision, params.depth_filter)
            dr.eval(pref.atlas)
        clock.lap("prefilter")

        idx = dr.compress(mask)             # only the traced pixels are marched
        n = dr.width(idx)
        marks = {}
        if n > 0:
            screen = kernels.make_screen(T, cam, max_t)
            knobs = kernels.make_knobs(T, params)
            st = kernels.Static(components=tuple(sorted(pref.components.items())),
                                precision=params.precision, cone_mapping=params.cone_mapping,
                                max_rejections=int(params.max_rejections), fade=params.edge_fade > 0,
                                first_hit=bool(params.first_hit), march=params.march, mode=mode,
                                method=params.method, rays=int(params.rays),
                                fallback=pprobe is not None, parallax=bool(params.probe_parallax),
                                resolve=params.method == "sssr" and params.resolve == "ratio",
                                layers=int(params.layers), depth_filter=params.depth_filter)
            need_pyr = params.first_hit or params.march == "hiz"
            pyr = hiz.min_pyramid(f.depth, H, W, params.precision) if need_pyr else None
            pview = probe_view(pprobe, cam, T) if pprobe is not None else None
            lanes, sto = idx, None
            if params.method == "sssr":
                n_r = int(params.rays)
                lanes = dr.repeat(idx, n_r)     # a pixel's rays in adjacent lanes
                sto = kernels.Stochastic(ray_id=dr.arange(T.UInt32, n * n_r) % n_r,
                                         seed=dr.opaque(T.UInt32, int(params.ray_seed)),
                                         albedo_table=_albedo_table(T))
            args = (lanes, f.depth, f.normal, f.glossy_albedo, f.roughness, pref.atlas, pref.tables,
                    screen, knobs, st, pyr, pview, sto)
            if profile:
                def mark(name, *xs):
                    dr.eval(*xs)
                    dr.sync_thread()
                    h = dr.kernel_history()
                    clock.history += h
                    dr.kernel_history_clear()
                    marks[name] = marks.get(name, 0.0) + sum(x.get("execution_time", 0.0) for x in h) / 1e3
                out = kernels.rays(*args, mark=mark)
            elif mode == "symbolic":
                with _no_gc():
                    out = kernels.rays_frozen(*args, key=repr(st))
            else:
                with _no_gc():
                    out = kernels.rays(*args)
            if params.method == "sssr":
                out = kernels.average_rays(out[:6], sto.ray_id, int(params.rays)) + tuple(out[6:])
            refl, conf, hu, hv, steps, riter = out[:6]
            if st.resolve:
                refl = _ratio_resolve(idx, lanes, sto, out[6:], refl, f, screen, T, n, N_PIX, params, mode)
            full_refl = dr.zeros(T.Vector3f, N_PIX)
            full_conf = dr.zeros(mi.Float, N_PIX)
            full_u = dr.full(mi.Float, MISS_UV, N_PIX)
            full_v = dr.full(mi.Float, MISS_UV, N_PIX)
            full_steps = dr.zeros(T.UInt32, N_PIX)
            full_riter = dr.zeros(T.UInt32, N_PIX)
            for dst, src in ((full_refl, refl), (full_conf, conf), (full_u, hu), (full_v, hv),
                             (full_steps, steps), (full_riter, riter)):
                dr.scatter(dst, src, idx)
            dr.eval(full_refl, full_conf, full_u, full_v, full_steps, full_riter)
        clock.lap("trace")

        if n > 0:
            # per component: converting the Vector3f at once runs a (size-specialised) kernel
            refl_np = np.stack([np.asarray(full_refl[c]) for c in range(3)], -1).reshape(H, W, 3)
            conf_np = np.asarray(full_conf).reshape(H, W)
            u_np = np.asarray(full_u).reshape(H, W)
            v_np = np.asarray(full_v).reshape(H, W)
            steps_np = np.asarray(full_steps).reshape(H, W)
            riter_np = np.asarray(full_riter).reshape(H, W)
        else:
            refl_np = np.zeros((H, W, 3), T.numpy)
            conf_np = np.zeros((H, W), np.float32)
            u_np = np.full((H, W), MISS_UV, np.float32)
            v_np = np.full((H, W), MISS_UV, np.float32)
            steps_np = np.zeros((H, W), np.uint32)
            riter_np = np.zeros((H, W), np.uint32)
        traced_np = np.asarray(mask).reshape(H, W).astype(bool)
        clock.lap("readback")

    stats = _kernel_stats(clock.history)
    timings = {**{f"{k}_s": v for k, v in clock.wall.items()},
               **{f"{k}_kernel_s": v for k, v in clock.kern.items()},
               "prefilter_shared": prefiltered is not None, "traced_pixels": int(n),
               "frozen": mode == "symbolic" and not profile,
               **stats, "compile_s": stats["jit_compile_s"] + stats["jit_codegen_s"]}
    if profile:
        timings.update({f"{k}_kernel_s": v for k, v in marks.items()})
    result = TraceResult(
        reflection=refl_np.astype(np.float32, copy=False),
        confidence=conf_np.astype(np.float32, copy=False),
        hit_u=u_np.astype(np.float32, copy=False),
        hit_v=v_np.astype(np.float32, copy=False),
        steps=steps_np.astype(np.uint32, copy=False),
        traced=traced_np,
        params={**params.to_dict(), "mode": mode, "max_distance_used": max_t},
        timings=timings,
        levels=pref.levels,
        levels_full=levels_full,
        levels_needed=levels,
        refine_iterations=riter_np.astype(np.uint32, copy=False),
        reflection64=refl_np.astype(np.float64) if params.precision == "float64" else None,
    )
    # the whole call: the stages plus argument checks and result assembly on the host
    timings["wall_s"] = time.perf_counter() - t_call
    timings["host_other_s"] = timings["wall_s"] - sum(clock.wall.values())
    return result


def timed_frames(gbuffer, params: TraceParams | None = None, mode: str = "symbolic",
                 prefiltered: "pf.Prefiltered | None" = None, warm: int = 2, probe=None):
    """Trace a frame once (first call: recording and any compile), then `warm` more times
    (replayed frames). Returns (result of the last call, first call's timings, the warm frames'
    median timings); with warm = 0 the third item is None."""
    first = trace(gbuffer, params, mode, prefiltered, probe=probe)
    runs = [trace(gbuffer, params, mode, prefiltered, probe=probe) for _ in range(max(0, int(warm)))]
    if not runs:
        return first, first.timings, None
    med = {k: float(np.median([r.timings[k] for r in runs])) for k, v in runs[0].timings.items()
           if isinstance(v, float)}
    return runs[-1], first.timings, med


def timing_line(first: dict, warm: dict | None) -> str:
    """'first call 0.81 s (compile 0.70 s); warm frame 21.3 ms = 1.4x its kernels (15.2 ms): ...'."""
    s = f"first call {first['wall_s']:.3f} s (compile {first['compile_s']:.3f} s)"
    if warm:
        parts = ", ".join(f"{k[:-2]} {1e3 * warm[k]:.1f}" for k in
                          ("upload_s", "mask_s", "prefilter_s", "trace_s", "readback_s") if k in warm)
        ratio = warm["wall_s"] / warm["kernel_exec_s"] if warm["kernel_exec_s"] > 0 else float("inf")
        s += (f"; warm frame {1e3 * warm['wall_s']:.1f} ms = {ratio:.2f}x its kernels "
              f"({1e3 * warm['kernel_exec_s']:.1f} ms; ms per stage: {parts})")
    return s


@contextlib.contextmanager
def _no_gc():
    """Python's cyclic garbage collector off while the march is recorded: a collection there
    frees other objects' Dr.Jit variables (Mitsuba plugins in reference cycles, e.g. an
    integrator of an earlier reference) in the middle of a frozen function's recording, and
    Dr.Jit aborts (seen once in a full test run, inside `first_texel`). The garbage is
    collected at the next collection after the phase."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


class _CallableModule(type(sys.modules[__name__])):
    """`from ssct_drjit import trace` gives this package; calling it runs `trace.trace`, so the
    stage reads as a function in notebooks while `trace.TraceParams` etc. stay reachable."""

    def __call__(self, *args, **kwargs):
        return trace(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
