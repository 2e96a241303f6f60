"""`trace`: one GBuffer frame, handed down its stages once each, in order:

1. resolve: the parameters, the camera and the probe;
2. upload and mask (`upload`, `skips`): the sanitised channels on the device, the traced mask
   and the pre-filter levels the frame's widest cone reaches;
3. pre-filter (`prefiltered`): built on the device, or a shared one checked;
4. method (`methods`): the traced pixels compacted into lanes, the method's kernel (frozen in
   'symbolic' mode), its per-pixel outputs scattered to the full frame;
5. outputs: one readback into a `TraceResult`.
Each stage ends with a device sync and is timed (`timing.StageClock`).
"""
from __future__ import annotations

import time
from dataclasses import replace

import drjit as dr
import numpy as np

from .. import prefilter as pf
from ..base.errors import SSCTError
from ..base.jit_types import jit_types, upload as upload_array
from ..probe import probe_view
from . import hiz
from .fallback import resolve_probe
from .methods import get as get_method
from .params import MISS_UV, MODES, TraceParams, TraceResult
from .prefiltered import check_shared, prefilter_frame
from .screen import KernelFrame, KernelShape, make_opaque_params, make_screen
from .skips import frame_mask, level_bound
from ..base.timing import kernel_stats, median_timings
from .timing import StageClock, no_gc
from .upload import upload


def trace(gbuffer, params: TraceParams | None = None, mode: str = "symbolic",
          prefiltered: "pf.Prefiltered | None" = None, profile: bool = False, probe=None,
          pixels: np.ndarray | None = None) -> TraceResult:
    """Trace glossy reflections of one GBuffer frame (`ssct` or `sssr` by params.method).

    `mode` ('symbolic' | 'evaluated') is forwarded to every loop's `dr.hint`; in 'symbolic'
    mode the method kernel is a frozen function, replayed on repeated frames of the same
    configuration. `prefiltered`: a `prefilter.Prefiltered` of this GBuffer (same filter and
    size, at least `levels_needed` levels; exactly that many when `params.levels` caps them)
    to share between calls (sweeps); else the needed levels of depth, normal and direct are
    built here, on the device. Results are the same either way.
    `params.precision`: 'float32' computes with mi.Float / mi.Vector3f exactly, 'float64' with
    Float64 / Array3f64 (pre-filter included); outputs are float32, 'float64' also keeps the
    uncast reflection in `TraceResult.reflection64`.
    `profile`: evaluate the march, refinement and shading separately (unfrozen) to time them.
    `probe` (params.fallback 'probe'): a `probe.Probe`, its `probe.PrefilteredProbe`, or a
    probe EXR path; a Probe is pre-filtered once per process (`fallback.prefiltered_probe`).
    `pixels` (HxW bool): trace only these of the pixels the mask would trace (the rest as not
    traced); the pre-filter still reads the whole frame (`budget.exact_integral`'s extra runs).

    Timings (seconds, wall clock per stage, each ending with a device sync): upload_s,
    mask_s (sanitise, traced mask, skips, level bound), prefilter_s (device build, 0 when
    shared), trace_s (compaction, the method kernel, full-frame scatter), readback_s, wall_s
    (the whole call), host_other_s (wall_s minus the stages: argument checks, result
    assembly and history_s, the time spent fetching Dr.Jit's kernel history at each stage's
    end, the cost of measuring kernel time: each JIT kernel's entry carries its IR); kernel_exec_s / jit_compile_s / jit_codegen_s / kernels / kernels_compiled from
    `dr.kernel_history()` over the whole call, and per stage `<stage>_kernel_s`; compile_s =
    jit_compile_s + jit_codegen_s (0 on a warm frame); with `profile`, march_kernel_s /
    refine_kernel_s / shade_kernel_s.
    """
    t_call = time.perf_counter()
    # 1. resolve
    params = (params or TraceParams()).validate()
    if mode not in MODES:
        raise SSCTError(f"mode: unknown loop mode '{mode}', choose one of {', '.join(MODES)}")
    cam = gbuffer.camera
    H, W = int(gbuffer.height), int(gbuffer.width)
    if (cam.height, cam.width) != (H, W):
        raise SSCTError(f"gbuffer: camera size {cam.width}x{cam.height} differs from depth {W}x{H}")
    max_t = float(params.max_distance) if params.max_distance is not None else float(cam.far_clip)
    pprobe = resolve_probe(probe, params.precision) if params.fallback == "probe" else None
    T = jit_types(params.precision)          # the trace's Dr.Jit types, derived once

    with dr.scoped_set_flag(dr.JitFlag.KernelHistory):
        clock = StageClock()
        # 2. upload and mask
        f = upload(gbuffer, need_f0=params.min_f0 > 0, layers=params.layers)
        dr.eval(f.depth, f.normal, f.direct, f.glossy_albedo, f.roughness, f.rough_ok, f.f0_max,
                f.depth1, f.direct1)
        clock.lap("upload")
        mask = frame_mask(f, params)
        if pixels is not None:
            sel = np.asarray(pixels, bool)
            if sel.shape != (H, W):
                raise SSCTError(f"pixels: shape {sel.shape}, the frame is {H}x{W}")
            mask &= type(mask)(sel.ravel())
        dr.eval(mask)
        # a method without cones (sssr's rays) reads level 0 only
        reads_cones = get_method(params.method).reads_cones
        reach = level_bound(f, replace(params, levels=None), mask, cam, T) if reads_cones else 1
        levels = reach if params.levels is None else min(reach, int(params.levels))
        clock.lap("mask")

        # 3. pre-filter
        if prefiltered is not None:
            check_shared(prefiltered, params, f, levels, cap_binds=levels < reach)
            pref = prefiltered
        else:
            pref = prefilter_frame(f, pf.PrefilterKey.of(params, levels), T)
            dr.eval(pref.atlas)
        clock.lap("prefilter")

        # 4. method
        idx = dr.compress(mask)             # only the traced pixels are traced
        n = dr.width(idx)
        full = _run_method(idx, f, pref, params, T, cam, max_t, pprobe, mode, clock if profile else None) if n else None
        clock.lap("trace")

        # 5. outputs
        arrays = _read_back(full, mask, H, W, T.numpy)
        clock.lap("readback")

    stats = kernel_stats(clock.history)
    timings = {**{f"{k}_s": v for k, v in clock.wall.items()},
               **{f"{k}_kernel_s": v for k, v in clock.kern.items()},
               "prefilter_shared": prefiltered is not None, "traced_pixels": int(n),
               "frozen": mode == "symbolic" and not profile, "history_s": clock.history_s,
               **stats, "compile_s": stats["jit_compile_s"] + stats["jit_codegen_s"]}
    if profile:
        timings.update({f"{k}_kernel_s": v for k, v in clock.marks.items()})
    refl = arrays["reflection"]
    result = TraceResult(
        reflection=refl.astype(np.float32, copy=False),
        confidence=arrays["confidence"], hit_u=arrays["hit_u"], hit_v=arrays["hit_v"],
        steps=arrays["steps"], traced=arrays["traced"],
        params={**params.to_dict(), "mode": mode, "max_distance_used": max_t},
        timings=timings,
        levels=pref.levels,
        levels_full=pf.max_levels(H, W),
        levels_needed=levels,
        refine_iterations=arrays["refine_iterations"],
        reflection64=refl.astype(np.float64) if params.precision == "float64" else None,
    )
    timings["wall_s"] = time.perf_counter() - t_call
    timings["host_other_s"] = timings["wall_s"] - sum(clock.wall.values())
    return result


def _run_method(idx, f, pref, params: TraceParams, T, cam, max_t: float, pprobe, mode: str, clock) -> tuple:
    """The method's kernel over the traced pixels `idx` in the types `T` (`jit_types`); its
    per-pixel outputs scattered to full-frame arrays (reflection, confidence, hit_u, hit_v,
    steps, refine_iterations). `clock`: profile the kernel's phases (unfrozen)."""
    import mitsuba as mi
    method = get_method(params.method)
    screen = make_screen(T, cam, max_t)
    opaque = make_opaque_params(T, params)
    shape = KernelShape(components=tuple(sorted(pref.components.items())),
                        precision=params.precision, cone_mapping=params.cone_mapping,
                        max_rejections=int(params.max_rejections), fade=params.edge_fade > 0,
                        first_hit=bool(params.first_hit), march=params.march, mode=mode,
                        method=params.method, rays=method.lanes(params),
                        fallback=pprobe is not None, parallax=bool(params.probe_parallax),
                        resolve=params.resolve == "ratio",      # validate: only a method that reads it
                        layers=int(params.layers), depth_filter=params.depth_filter)
    need_pyramid = params.first_hit or params.march == "hiz"
    pyramid = hiz.min_pyramid(f.depth, f.height, f.width, T) if need_pyramid else None
    lanes, extra = method.prepare(idx, params, T)
    frame = KernelFrame(lanes, f.depth, f.normal, f.glossy_albedo, f.roughness, pref.atlas, pref.tables,
                        pyramid, probe_view(pprobe, cam, T) if pprobe is not None else None)
    if clock is not None:
        out = method.kernel(frame, screen, opaque, shape, extra, mark=clock.mark)
    elif mode == "symbolic":
        with no_gc():
            out = method.frozen(frame, screen, opaque, shape, extra, key=repr(shape))
    else:
        with no_gc():
            out = method.kernel(frame, screen, opaque, shape, extra)
    per_pixel = method.finish(out, idx, lanes, extra, f, screen, T, params, mode)

    n_pix = f.height * f.width
    full = (dr.zeros(T.Vector3f, n_pix), dr.zeros(mi.Float, n_pix), dr.full(mi.Float, MISS_UV, n_pix),
            dr.full(mi.Float, MISS_UV, n_pix), dr.zeros(T.UInt32, n_pix), dr.zeros(T.UInt32, n_pix))
    for dst, src in zip(full, per_pixel):
        dr.scatter(dst, src, idx)
    dr.eval(*full)
    return full


def _read_back(full, mask, H: int, W: int, refl_dtype) -> dict:
    """Host arrays of the full-frame outputs (the empty frame's when nothing was traced);
    the reflection in the trace precision, the rest float32 / uint32."""
    if full is None:
        return {"reflection": np.zeros((H, W, 3), refl_dtype), "confidence": np.zeros((H, W), np.float32),
                "hit_u": np.full((H, W), MISS_UV, np.float32), "hit_v": np.full((H, W), MISS_UV, np.float32),
                "steps": np.zeros((H, W), np.uint32), "refine_iterations": np.zeros((H, W), np.uint32),
                "traced": np.asarray(mask).reshape(H, W).astype(bool)}
    refl, conf, hu, hv, steps, riter = full

    def image(x, dtype):
        return np.asarray(x).reshape(H, W).astype(dtype, copy=False)

    # per component: converting the Vector3f at once runs a (size-specialised) kernel
    return {"reflection": np.stack([np.asarray(refl[c]) for c in range(3)], -1).reshape(H, W, 3),
            "confidence": image(conf, np.float32), "hit_u": image(hu, np.float32), "hit_v": image(hv, np.float32),
            "steps": image(steps, np.uint32), "refine_iterations": image(riter, np.uint32),
            "traced": image(mask, bool)}


def timed_frames(gbuffer, params: TraceParams | None = None, mode: str = "symbolic",
                 prefiltered: "pf.Prefiltered | None" = None, warm: int = 2, probe=None):
    """Trace a frame once (first call: recording and any compile), then `warm` more times
    (replayed frames). Returns (result of the last call, first call's timings, the warm frames'
    median timings); with warm = 0 the third item is None."""
    first = trace(gbuffer, params, mode, prefiltered, probe=probe)
    runs = [trace(gbuffer, params, mode, prefiltered, probe=probe) for _ in range(max(0, int(warm)))]
    if not runs:
        return first, first.timings, None
    return runs[-1], first.timings, median_timings([r.timings for r in runs])


def levels_needed(gbuffer, params: TraceParams | None = None, mask: np.ndarray | None = None) -> int:
    """Pre-filter levels the widest cone of the frame can reach (at most `params.levels`);
    `mask` (HxW bool) replaces what `trace` traces (default). See `level_bound`."""
    import mitsuba as mi
    params = (params or TraceParams()).validate()
    f = upload(gbuffer, need_f0=params.min_f0 > 0)
    m = frame_mask(f, params) if mask is None else upload_array(mi.Bool, np.asarray(mask, bool))
    return level_bound(f, params, m, gbuffer.camera, jit_types(params.precision))
