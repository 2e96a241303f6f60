"""A frame's anatomy: where the time of one SSCT frame goes, beside Mitsuba on the same camera.

`frame_anatomy` traces a built-in scene at several resolutions with both pre-filters and
returns one row per (resolution, filter): the first call (recording + compile) and the warm
frames' median per stage (upload, sanitise/mask, pre-filter, march + refine + shade,
readback), wall against kernel time, and the march / refine / shade kernel split from one
profiled (unfrozen, phase-by-phase evaluated) frame. Beside them, on the same camera and in
the same run (default parameters, and the growing march as written, `first_hit=False`):
Mitsuba's `path` integrator (max_depth 3) at 1 and 4 spp, the package's own
1-spp glossy estimate (`reference.render_fixed_spp`) and the numpy twin; and the first call
of a fresh process with an empty kernel cache (`cold_first_calls`). Used by
`ssct bench` and bench/frame_time.py.
"""
from __future__ import annotations

from ..base.timing import median, median_timings, timed, warm


def _median_timings(runs) -> dict:
    return median_timings([r.timings for r in runs])


def _time(fn, repeats: int) -> tuple[float, float]:
    """(first call, median of `repeats` warm calls), wall seconds after a device sync."""
    first, runs = warm(fn, repeats, kernels=False)
    return first.wall_s, median(runs)


def mitsuba_path(loaded, camera, spp: int, max_depth: int = 3):
    """A callable rendering Mitsuba's `path` image (box filter) at `camera`, `spp` samples."""
    import drjit as dr
    import mitsuba as mi
    from ..gbuffer import path_sensor
    sensor = path_sensor(camera, spp)
    integ = mi.load_dict({"type": "path", "max_depth": max_depth})

    def run():
        img = mi.render(loaded.scene, sensor=sensor, integrator=integ, spp=spp, seed=0)
        dr.eval(img)
        return img
    return run


_COLD_SCRIPT = """
import json, sys
import ssct_drjit
ssct_drjit.use_variant(sys.argv[4])
from ssct_drjit.gbuffer import render_gbuffer
from ssct_drjit.scenes import load_scene
from ssct_drjit.trace import TraceParams, trace
from ssct_drjit.trace.params import FILTERS
w, h = int(sys.argv[2]), int(sys.argv[3])
g = render_gbuffer(load_scene(sys.argv[1]), w, h, direct_spp=1, albedo_spp=1)
out = []
for flt in FILTERS:
    t = trace(g, TraceParams(filter=flt)).timings
    out.append({"filter": flt, "first_wall_s": t["wall_s"], "first_compile_s": t["compile_s"],
                "kernels_compiled": t["kernels_compiled"]})
print(json.dumps(out))
"""


def cold_first_calls(scene: str, res, variant: str) -> list[dict]:
    """The first trace of a fresh process with an EMPTY kernel cache (HOME points at a new
    folder, so ~/.drjit is empty): mip, then gaussian, at `res`. Returns one row per filter."""
    import json
    import os
    import subprocess
    import sys
    import tempfile
    with tempfile.TemporaryDirectory() as home:
        env = {**os.environ, "HOME": home}
        out = subprocess.run([sys.executable, "-c", _COLD_SCRIPT, scene, str(res[0]), str(res[1]), variant],
                             env=env, capture_output=True, text=True, check=True)
    return [{"width": res[0], "height": res[1], **r} for r in json.loads(out.stdout.strip().splitlines()[-1])]


def frame_anatomy(scene: str = "spheres", resolutions=((256, 192), (512, 384), (1280, 720)),
                  filters=None, repeats: int = 5, numpy_res=(256, 192),
                  gbuffer_spp: int = 4, progress=None) -> dict:
    """Measure `filters` (default: every pre-filter, `trace.params.FILTERS`) at each resolution;
    returns {'frames': [...], 'baselines': [...], 'numpy': {...}} (seconds)."""
    from ..gbuffer import render_gbuffer
    from ..reference import render_fixed_spp
    from ..scenes import load_scene
    from ..testing.numpy_tracer import np_trace
    from ..trace import TraceParams, trace
    from ..trace.params import FILTERS
    filters = FILTERS if filters is None else filters

    say = progress or (lambda s: None)
    loaded = load_scene(scene)
    frames, baselines, numpy_row = [], [], None
    for (w, h) in resolutions:
        say(f"gbuffer {w}x{h}")
        g = render_gbuffer(loaded, w, h, direct_spp=gbuffer_spp, albedo_spp=gbuffer_spp)
        for flt, label, kw in [(f, f, {}) for f in filters] + [
                (f, f"{f}, march as written", {"first_hit": False}) for f in filters]:
            say(f"trace {label} {w}x{h}")
            p = TraceParams(filter=flt, **kw)
            first = trace(g, p)
            warm = [trace(g, p) for _ in range(repeats)]
            prof = trace(g, p, profile=True)
            m = _median_timings(warm)
            frames.append({
                "scene": scene, "width": w, "height": h, "filter": label,
                "traced_pixels": first.timings["traced_pixels"], "levels": first.levels,
                "first_wall_s": first.timings["wall_s"], "first_compile_s": first.timings["compile_s"],
                "first_kernels_compiled": first.timings["kernels_compiled"],
                **{f"warm_{k}": v for k, v in m.items()},
                **{f"profile_{k}": prof.timings.get(f"{k}_kernel_s", 0.0) for k in ("march", "refine", "shade")},
                "profile_wall_s": prof.timings["wall_s"],
            })
        for spp in (1, 4):
            say(f"mitsuba path {spp} spp {w}x{h}")
            first_s, warm_s = _time(mitsuba_path(loaded, g.camera, spp), repeats)
            baselines.append({"width": w, "height": h, "what": f"Mitsuba path, max_depth 3, {spp} spp",
                              "first_s": first_s, "warm_s": warm_s})
        say(f"glossy estimate 1 spp {w}x{h}")
        first_s, warm_s = _time(lambda: render_fixed_spp(loaded, g, 1), repeats)
        baselines.append({"width": w, "height": h, "what": "ssct_glossy estimate, 1 spp (render_fixed_spp)",
                          "first_s": first_s, "warm_s": warm_s})
        if (w, h) == tuple(numpy_res):
            say(f"numpy twin {w}x{h}")
            t = timed(lambda: np_trace(g, TraceParams(filter="mip")), kernels=False, sync=False)
            numpy_row = {"width": w, "height": h, "filter": "mip", "wall_s": t.wall_s}
    import mitsuba as mi
    say("cold first calls (empty kernel cache, fresh process)")
    cold = cold_first_calls(scene, resolutions[min(1, len(resolutions) - 1)], mi.variant())
    return {"frames": frames, "baselines": baselines, "numpy": numpy_row, "cold": cold}


def anatomy_table(res: dict) -> str:
    """Markdown tables of `frame_anatomy`'s result, with the ratios the targets name."""
    ms = lambda s: f"{1e3 * s:.1f}"     # noqa: E731
    out = ["| frame | traced px | first call (compile) | warm wall | upload | mask | pre-filter | "
           "march+refine+shade | readback | other host (history fetch) | kernels | wall / kernels | march / refine / shade kernels |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for f in res["frames"]:
        ratio = f["warm_wall_s"] / f["warm_kernel_exec_s"] if f["warm_kernel_exec_s"] > 0 else float("inf")
        out.append(f"| {f['width']}x{f['height']} {f['filter']} | {f['traced_pixels']} | "
                   f"{ms(f['first_wall_s'])} ({ms(f['first_compile_s'])}) | {ms(f['warm_wall_s'])} | "
                   f"{ms(f['warm_upload_s'])} | {ms(f['warm_mask_s'])} | {ms(f['warm_prefilter_s'])} | "
                   f"{ms(f['warm_trace_s'])} | {ms(f['warm_readback_s'])} | {ms(f['warm_host_other_s'])} "
                   f"({ms(f.get('warm_history_s', 0.0))}) | "
                   f"{ms(f['warm_kernel_exec_s'])} | "
                   f"{ratio:.2f} | {ms(f['profile_march'])} / {ms(f['profile_refine'])} / "
                   f"{ms(f['profile_shade'])} |")
    if res.get("cold"):
        out += ["", "| first call of a fresh process, empty kernel cache | wall (compile) | kernels compiled |",
                "|---|---|---|"]
        for c in res["cold"]:
            out.append(f"| {c['width']}x{c['height']} {c['filter']} | {ms(c['first_wall_s'])} "
                       f"({ms(c['first_compile_s'])}) | {c['kernels_compiled']} |")
    out += ["", "| baseline, same camera | first call | warm |", "|---|---|---|"]
    for b in res["baselines"]:
        out.append(f"| {b['width']}x{b['height']} {b['what']} | {ms(b['first_s'])} | {ms(b['warm_s'])} |")
    out += ["", "| ratio | value |", "|---|---|"]
    from ..prefilter import question
    B = question()[0]
    by = {(f["width"], f["height"], f["filter"]): f for f in res["frames"]}
    path1 = {(b["width"], b["height"]): b["warm_s"] for b in res["baselines"] if b["what"].endswith(" 1 spp")
             and b["what"].startswith("Mitsuba")}
    for (w, h, flt), f in by.items():
        out.append(f"| {w}x{h} {flt}: warm wall / kernels | {f['warm_wall_s'] / max(f['warm_kernel_exec_s'], 1e-12):.2f} |")
        if (w, h) in path1:
            out.append(f"| {w}x{h} {flt}: warm frame / Mitsuba path 1 spp | {f['warm_wall_s'] / path1[(w, h)]:.2f} |")
        name, sep, variant = flt.partition(", ")          # e.g. 'gaussian, march as written'
        base = (w, h, B + sep + variant if name != B else None)          # against the baseline filter, MIP
        if base in by:
            m = by[base]
            out.append(f"| {w}x{h}: {flt} frame / {B} frame | {f['warm_wall_s'] / m['warm_wall_s']:.2f} |")
            out.append(f"| {w}x{h}: {flt} pre-filter / {B} pre-filter | "
                       f"{f['warm_prefilter_s'] / max(m['warm_prefilter_s'], 1e-12):.2f} |")
    n = res.get("numpy")
    if n and (n["width"], n["height"], n["filter"]) in by:
        d = by[(n["width"], n["height"], n["filter"])]
        out.append(f"| {n['width']}x{n['height']} mip: numpy twin / Dr.Jit warm frame | {n['wall_s'] / d['warm_wall_s']:.0f} |")
    return "\n".join(out)
