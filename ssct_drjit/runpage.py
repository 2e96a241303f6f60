"""`ssct run`: one scene through the whole pipeline with every pre-filter, written as one
HTML page (GBuffer, reference, traces, metrics, FLIP and relative-error maps, timings)."""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from .reference import status as reference_status
from .base.files import write_text_atomic
from .pipeline import DEFAULT_MASKS, FrameSpec, score


def run_scene(spec: FrameSpec, params, out, cache_dir=None, mode: str = "symbolic",
              quiet: bool | None = None) -> tuple[Path, dict]:
    """GBuffer -> reference (cached) -> SSCT with each filter (`params` with its filter
    replaced) -> metrics -> `out`/index.html. Returns (page path, summary dict)."""
    from dataclasses import replace

    from tqdm import tqdm
    from .base.exr import write_exr
    from .gbuffer import save_gbuffer
    from .measure.metrics import METRICS, flip_map
    from .prefilter import PREFILTERS
    from .reference import save_reference
    from .report import scene_page, write_colorbar, write_heatmap
    from .measure.budget import cone_rung
    from .trace import write_png, write_trace_outputs
    from .preflight import check_spec, scene_label
    check_spec(spec, filters=tuple(PREFILTERS))
    import time

    from .pipeline import frame_on_scene
    from .scenes import load_scene
    t0 = time.perf_counter()
    loaded = load_scene(spec.scene, dict(spec.overrides), spec.roughness)   # its errors come before any bar
    scene_s = time.perf_counter() - t0
    out = Path(out)
    quiet = bool(os.environ.get("CI")) if quiet is None else quiet
    stages = tqdm(total=3 + len(PREFILTERS), desc=f"ssct run {scene_label(spec.scene)}", unit="stage", disable=quiet)
    ref_bar = tqdm(total=spec.reference.spp_max, desc="  reference", unit="spp", leave=False, disable=quiet)

    def progress(spp, rel):
        ref_bar.n = spp
        ref_bar.set_postfix_str(f"noise level {rel:.3f} -> {spec.reference.target_rel_error}")
        ref_bar.refresh()

    stages.set_postfix_str("gbuffer + reference")
    frame = frame_on_scene(spec, loaded, cache_dir, progress, scene_s=scene_s)
    ref_bar.close()
    g, ref = frame.gbuffer, frame.reference
    save_gbuffer(g, out / "gbuffer.exr")
    save_reference(ref, out / "reference")
    write_png(out / "reference" / "reference.png", ref.radiance)
    timings = {"gbuffer": round(frame.gbuffer_s, 3),
               "reference" + (" (cached)" if frame.reference_cached else ""): round(frame.reference_s, 3)}
    stages.update()

    masks = DEFAULT_MASKS
    images = {}
    if ref.full is not None:
        write_png(out / "reference" / "full.png", ref.full)
        images["Mitsuba path (context)"] = "reference/full.png"
    images["reference glossy"] = "reference/reference.png"
    write_colorbar(out / "flip_colorbar.png", "magma", "HDR-FLIP (linear, 0 .. 1)")
    write_colorbar(out / "relerr_colorbar.png", "viridis", "|SSCT - ref| / (ref + 0.01), max over RGB")
    write_png(out / "reference" / "composite.png", frame.base + ref.radiance)
    images["reference composite"] = "reference/composite.png"
    metric_rows, runs, cones, results = [], [], {}, {}
    flips, composites = {}, {"reference": frame.base + ref.radiance}
    for name in PREFILTERS:
        stages.set_postfix_str(f"trace {name}")
        s = score(frame, replace(params, filter=name), metrics=tuple(METRICS), masks=masks, warm=2,
                  mode=mode, share_prefilter=False)
        result, first, warm = s.result, s.first, s.warm
        write_trace_outputs(g, result, out / name)
        timings[f"trace {name}: first call"] = round(first["wall_s"], 4)
        timings[f"trace {name}: of which compile"] = round(first["compile_s"], 4)
        timings[f"trace {name}: warm frame"] = round(warm["wall_s"], 4)
        timings[f"trace {name}: warm kernels"] = round(warm["kernel_exec_s"], 4)
        timings[f"trace {name}: warm host"] = round(warm["wall_s"] - warm["kernel_exec_s"], 4)   # tracing, launches, copies
        fmap = flip_map(frame.base + result.reflection, frame.base + ref.radiance)   # on the composite
        write_exr(out / name / "flip.exr", {"Y": fmap.astype(np.float32)})
        write_heatmap(out / name / "flip.png", fmap, "magma", 0.0, 1.0)    # FLIP's own colour map, linear
        rel = (np.abs(result.reflection - ref.radiance) / (ref.radiance + 0.01)).max(-1)
        write_heatmap(out / name / "relerr.png", np.where(ref.glossy, rel, 0.0), "viridis", 0.0, 1.0)
        images[f"composite ({name})"] = f"{name}/composite.png"
        images[f"SSCT {name}"] = f"{name}/reflection.png"
        images[f"HDR-FLIP {name}"] = f"{name}/flip.png"
        images[f"relative error {name}"] = f"{name}/relerr.png"
        flips[name], composites[name] = fmap, frame.base + result.reflection
        cones[name], results[name] = cone_rung(g, replace(params, filter=name), mode=mode), result
        metric_rows += [{"filter": name, **r.to_dict()} for r in s.rows]
        runs.append({"filter": name, "traced": int(result.traced.sum()), "hits": int(result.hit.sum()),
                     "first_call": {k: round(v, 4) for k, v in first.items() if isinstance(v, (int, float))},
                     "warm": {k: round(v, 4) for k, v in warm.items()}})
        stages.update()
    stages.set_postfix_str("error budget")
    t_budget = time.perf_counter()
    budget_rows, budget_info = write_budget(out, frame, params, cones, results, images)
    timings["error budget"] = round(time.perf_counter() - t_budget, 3)
    timings.update({f"error budget: {k}": v for k, v in budget_info.pop("seconds").items()})
    stages.set_postfix_str("report")
    crops = worst_crops(out, composites, flips, ref.glossy)
    timings["total to the page's data"] = round(time.perf_counter() - t0, 3)
    summary = {"scene": scene_label(frame.scene_name), "hash": frame.content_hash, "overrides": frame.overrides,
               "res": list(spec.res), "glossy_pixels": int(g.glossy_mask.sum()),
               "params": {k: v for k, v in params.to_dict().items() if k != "filter"}, "runs": runs,
               "reference": {**reference_status.status(ref.info), "cache_key": ref.info.get("cache_key")},
               "timings": timings, "metrics": metric_rows, "budget": budget_rows, "budget_info": budget_info}
    summary["warnings"] = [w for w in (reference_status.warning(summary["reference"]),) if w]
    write_text_atomic(out / "summary.json", json.dumps(summary, indent=2, default=str))
    stages.update()
    page = scene_page(out, summary, images, metric_rows, crops=crops,
                      slider=("reference/composite.png", "reference/screen_composite.png",
                              "exact/exact_composite.png", *[f"{n}/{k}" for n in PREFILTERS
                                                             for k in ("cone_composite.png", "composite.png")]))
    stages.update()
    stages.close()
    return page, summary


def write_budget(out: Path, frame, params, cones: dict, results: dict, images: dict) -> tuple[list, dict]:
    """The rungs of every filter's trace (budget.py): R1 as reference/screen.exr, R2 (shared)
    as exact/exact.exr, R3 as <filter>/cone.exr (R, G, B; variances where estimated), PNGs of
    each added to `images`. Returns (budget rows with a 'filter' key, info per filter)."""
    from .measure import budget as B
    from .base.exr import write_exr
    from .trace import write_png
    ref = frame.reference
    rgb = lambda a: {c: np.asarray(a[..., i], np.float32) for i, c in enumerate("RGB")}  # noqa: E731
    var = lambda a: {f"variance.{c}": np.asarray(a[..., i], np.float32) for i, c in enumerate("RGB")}  # noqa: E731
    t0 = time.perf_counter()
    exact = B.exact_integral(frame.gbuffer, params, cones=list(cones.values()), mask=frame.masks["glossy"])
    exact_s = time.perf_counter() - t0
    score_s = 0.0
    r1 = ref.rung1()
    write_exr(out / "reference" / "screen.exr", {**rgb(r1), **(var(ref.screen_variance)
                                                                if ref.screen_variance is not None else {})})
    write_exr(out / "exact" / "exact.exr", {**rgb(exact.radiance), **var(exact.variance)},
              {"ssct.exact": json.dumps({"runs": exact.runs, "rays": exact.rays, "method": "sssr, no fade"})})
    for path, img in (("reference/screen.png", r1), ("exact/exact.png", exact.radiance)):
        write_png(out / path, img)
        write_png(out / path.replace(".png", "_composite.png"), frame.base + img)
    images[B.RUNG_LABELS["screen"]] = "reference/screen.png"
    images[B.RUNG_LABELS["exact"]] = "exact/exact.png"
    rows, info = [], {}
    for name, cone in cones.items():
        write_exr(out / name / "cone.exr", rgb(cone))
        write_png(out / name / "cone.png", cone)
        write_png(out / name / "cone_composite.png", frame.base + cone)
        images[f"{B.RUNG_LABELS['cone']} ({name})"] = f"{name}/cone.png"
        t1 = time.perf_counter()
        b = B.frame_budget(ref, exact, cone, results[name].reflection, frame.masks, frame.base)
        score_s += time.perf_counter() - t1
        rows += [{"filter": name, **r} for r in b.rows]
        info[name] = b.info
    info["seconds"] = {"R2 exact rays": round(exact_s, 3), "scoring the rungs": round(score_s, 3),
                       "files": round(time.perf_counter() - t0 - exact_s - score_s, 3)}
    return rows, info


def worst_crops(out: Path, composites: dict, flips: dict, glossy) -> dict[str, str]:
    """Matched crops (x4, nearest) of the reference and each filter's composite around the
    glossy pixel with the largest HDR-FLIP error of either filter; name -> relative path."""
    from .trace import write_png
    err = np.max([np.where(glossy, f, -1.0) for f in flips.values()], axis=0)
    H, W = err.shape
    cy, cx = np.unravel_index(int(np.argmax(err)), err.shape)
    r = max(4, min(H, W) // 8)
    y0, x0 = int(np.clip(cy - r, 0, max(H - 2 * r, 0))), int(np.clip(cx - r, 0, max(W - 2 * r, 0)))
    crops = {}
    for name, img in composites.items():
        c = np.repeat(np.repeat(img[y0:y0 + 2 * r, x0:x0 + 2 * r], 4, 0), 4, 1)
        path = out / "crops" / f"{name}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        write_png(path, c)
        crops[f"{name} (pixels {x0}..{x0 + 2 * r}, {y0}..{y0 + 2 * r})"] = f"crops/{name}.png"
    return crops



def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    """Left-aligned text columns, two spaces apart."""
    widths = [max(len(str(c)) for c in col) for col in zip(header, *rows)]
    return ["  ".join(str(c).ljust(w) for c, w in zip(r, widths)).rstrip() for r in [header, *rows]]


def console_summary(summary: dict) -> str:
    """What `ssct run` prints: the verdict per metric and mask (each filter's value, the reference's
    noise, the winner), the error budget's parts per filter, the timings: aligned tables."""
    from .measure.budget import PART_LABELS, PARTS
    from .report.tables import winners
    rows = summary["metrics"]
    filters = list(dict.fromkeys(r["filter"] for r in rows))
    unconverged = summary.get("reference", {}).get("converged") is False
    win = winners(rows)
    val = {(r["filter"], r["mask"], r["metric"]): r for r in rows}
    body = []
    for mask in dict.fromkeys(r["mask"] for r in rows):
        for metric in dict.fromkeys(r["metric"] for r in rows):
            cells = [val.get((f, mask, metric)) for f in filters]
            if not any(cells):
                continue
            noise = next((c["noise_floor"] for c in cells if c and c.get("noise_floor") is not None), None)
            body.append([metric, mask, *(f"{c['value']:.4g}" if c else "-" for c in cells),
                         "-" if noise is None else f"{noise:.2g}",
                         reference_status.mark(win.get((mask, metric), "-"), unconverged)])
    out = _table(["metric", "mask", *filters, "noise", "winner"], body)
    budget = {(r["filter"], r["name"]): r["value"] for r in summary.get("budget", [])
              if r["kind"] == "part" and r["mask"] == "glossy" and r["metric"] == "relmse"}
    if budget:
        parts = [(PART_LABELS[p], p) for p, _, _ in PARTS] + [("total (R0-R4)", "total")]
        out += ["", "where the error comes from (glossy relMSE, parts add up to the total):"]
        out += _table(["part", *filters], [[label, *(f"{budget.get((f, p), float('nan')):.4g}" for f in filters)]
                                          for label, p in parts])
    timings = summary.get("timings", {})
    if timings:
        out += ["", "timings (s):"] + _table(["stage", "s"], [[k, f"{v:.3g}" if isinstance(v, (int, float)) else str(v)]
                                                            for k, v in timings.items()])
    return "\n".join(out)
