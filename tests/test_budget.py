"""The error budget (ssct_drjit/measure/budget.py): rungs R0..R4 between the reference and SSCT, parts
that add up to the total, R1 against an independent shadow-ray estimate, R2's convergence, and
a mirror floor where every part but the screen limit is ~0."""
from dataclasses import replace

import numpy as np
import pytest

import ssct_drjit

mi = ssct_drjit.use_variant()

from ssct_drjit.measure import budget as B  # noqa: E402
from ssct_drjit.pipeline import CI_GBUFFER, FrameSpec, prepare_frame  # noqa: E402
from ssct_drjit.reference import ReferenceParams  # noqa: E402
from ssct_drjit.trace import TraceParams, trace  # noqa: E402

REF = ReferenceParams(target_rel_error=0.03, spp_max=1024, spp_batch=32, min_batches=4, seed=0, full_spp=0)
_FRAMES = {}


def frame(scene, roughness, res=(64, 48), ref=REF):
    spec = FrameSpec(scene=scene, roughness=roughness, res=res, gbuffer=CI_GBUFFER, reference=ref)
    if spec not in _FRAMES:
        _FRAMES[spec] = prepare_frame(spec, with_probe=False)
    return _FRAMES[spec]


def budget_of(f, params):
    result = trace(f.gbuffer, params)
    cone = B.cone_rung(f.gbuffer, params)
    exact = B.exact_integral(f.gbuffer, params, cones=[cone], mask=f.masks["glossy"])
    return B.frame_budget(f.reference, exact, cone, result.reflection, f.masks, f.base), exact


@pytest.mark.parametrize("scene,roughness,flt", [("spheres", 0.1, "mip"), ("corridor", 0.2, "gaussian")])
def test_parts_add_up_to_the_total(scene, roughness, flt):
    f = frame(scene, roughness)
    b, _ = budget_of(f, TraceParams(filter=flt))
    for mask in ("glossy", "onscreen", "offscreen"):
        for metric in ("energy", "relmse"):
            parts = [b.value("part", p, mask, metric) for p, _, _ in B.PARTS]
            total = b.value("part", "total", mask, metric)
            if not np.isfinite(total):
                continue
            assert abs(sum(parts) - total) <= 1e-9 * max(1.0, abs(total)), (mask, metric, parts, total)
    # the total is SSCT's own relMSE against the reference, as the metrics report it
    from ssct_drjit.measure.metrics import relmse
    want = relmse(b.rungs["ssct"], b.rungs["reference"], f.masks["glossy"])[0]
    assert b.value("part", "total", "glossy", "relmse") == pytest.approx(want, rel=1e-12)
    assert b.value("rung", "ssct", "glossy", "relmse") == pytest.approx(want, rel=1e-12)
    # R4 against the rung above it is SSCT against R3
    assert b.value("rung", "ssct", "glossy", "relmse", against="cone") == pytest.approx(
        relmse(b.rungs["ssct"], b.rungs["cone"], f.masks["glossy"])[0], rel=1e-12)


def test_no_nan_and_the_rungs_share_pixels():
    f = frame("spheres", 0.1)
    b, _ = budget_of(f, TraceParams())
    for name, img in b.rungs.items():
        assert img.shape == f.reference.radiance.shape and np.isfinite(img).all(), name
        assert (img[~f.reference.glossy] == 0).all(), f"{name} is lit off the glossy pixels"


def test_screen_masks_leave_black_pixels_out():
    glossy = np.array([[True, True, True, False]])
    r0 = np.array([[[1.0] * 3, [1.0] * 3, [0.0] * 3, [1.0] * 3]])
    r1 = np.array([[[0.95] * 3, [0.5] * 3, [0.0] * 3, [1.0] * 3]])
    m = B.screen_masks(glossy, r0, r1)
    assert m["onscreen"].tolist() == [[True, False, False, False]]
    assert m["offscreen"].tolist() == [[False, True, False, False]]


def _visible_share(ref):
    """|E(R1) - E(R1 by shadow ray)| / E(R1 by shadow ray) over the glossy pixels, and the
    reference's noise level as the same share."""
    l1 = B.luminance(ref.screen.astype(np.float64))[ref.glossy].sum()
    lr = B.luminance(ref.screen_ray.astype(np.float64))[ref.glossy].sum()
    return abs(l1 - lr) / lr


@pytest.mark.parametrize("res", [(64, 48), (96, 72)])
@pytest.mark.parametrize("scene", ["spheres", "occluders", "mirror-wall"])
def test_r1_agrees_with_a_shadow_ray_from_the_camera(scene, res):
    """R1 counts a sample as on screen when the GBuffer shows its hit (`_onscreen`: nearest or
    2x2 pixels' depth, or their plane, within 1%); the shadow-ray test asks the scene instead.
    Their glossy energy agrees within 2% (measured: 0-1.6%)."""
    ref = frame(scene, 0.1, res=res).reference
    assert ref.screen is not None and ref.screen_ray is not None
    assert _visible_share(ref) <= 0.02, _visible_share(ref)


def test_r1_misses_only_sub_pixel_columns_and_less_so_at_higher_resolution():
    """corridor's 4 cm columns are thinner than a pixel far down the corridor: the shadow ray
    sees them, the GBuffer does not (measured 18% of the visible energy at 64x48, 9% at 96x72).
    R1 never counts more than the camera sees there, and the gap closes with resolution."""
    lo, hi = (frame("corridor", 0.1, res=r).reference for r in ((64, 48), (96, 72)))
    for ref in (lo, hi):
        l1, lr = (B.luminance(a.astype(np.float64))[ref.glossy].sum() for a in (ref.screen, ref.screen_ray))
        assert l1 <= lr * 1.005
    assert _visible_share(hi) < 0.7 * _visible_share(lo) and _visible_share(hi) < 0.12


@pytest.mark.slow
@pytest.mark.parametrize("scene", ["spheres", "occluders"])
def test_r1_agrees_with_a_shadow_ray_at_320x240(scene):
    ref = frame(scene, 0.1, res=(320, 240)).reference
    assert _visible_share(ref) <= 0.02, _visible_share(ref)


def test_r1_is_the_reference_where_everything_is_on_screen_and_less_elsewhere():
    ref = frame("spheres", 0.1).reference
    l0, l1 = B.luminance(ref.radiance), B.luminance(ref.screen)
    assert (l1 <= l0 + 1e-6).all()
    share = np.where(l0 > 0, l1 / np.maximum(l0, 1e-30), 1.0)
    assert np.allclose(share[ref.glossy], ref.onscreen[ref.glossy], atol=2e-3)
    assert 0 < np.sum(l1) < np.sum(l0)


def test_r2_is_converged_against_the_cone_part():
    f = frame("spheres", 0.1)
    b, exact = budget_of(f, TraceParams())
    assert b.info["exact_converged"], b.info
    assert exact.runs >= B.EXACT_MIN_RUNS and exact.rays == exact.runs * B.EXACT_RAYS
    # a fixed run count stops there, and its noise falls with more runs
    few = B.exact_integral(f.gbuffer, TraceParams(), runs=2)
    more = B.exact_integral(f.gbuffer, TraceParams(), runs=8)
    m = f.masks["glossy"]
    assert few.runs == 2 and B.noise_floor(more.variance, more.radiance, m) < B.noise_floor(few.variance, few.radiance, m)


def test_on_a_mirror_floor_the_cone_and_fade_parts_vanish():
    """mirror-wall at GGX alpha 0.001 with the fade off: the cone has no width, so R3 is the
    exact march R2 (cone part ~0), the fade part is exactly 0, and what is left is the screen
    limit (~0: the wall is on screen, the sky black) and the march's pixel-resolution radiance
    (the GBuffer's wall at level 0 against the exact mirror image: measured -7% energy)."""
    f = frame("mirror-wall", 0.001)
    b, _ = budget_of(f, TraceParams(edge_fade=0.0))
    for mask in ("glossy", "onscreen"):
        assert abs(b.value("part", "cone", mask, "energy")) < 1e-3, mask
        assert abs(b.value("part", "cone", mask, "relmse")) < 1e-3, mask
        assert b.value("part", "fade", mask, "relmse") == 0.0 and b.value("part", "fade", mask, "energy") == 0.0
    assert abs(b.value("part", "screen", "onscreen", "energy")) < 1e-3      # on screen by definition
    assert -0.02 < b.value("part", "screen", "glossy", "energy") <= 0       # R1 <= R0; the wall is on screen
    assert abs(b.value("part", "march", "onscreen", "energy")) < 0.1


@pytest.mark.slow       # a run with the budget's exact integral (10 s): `make test-all` (CI) runs it
def test_run_writes_the_rungs_and_the_budget(tmp_path):
    import json
    from ssct_drjit.runpage import run_scene
    spec = FrameSpec(scene="spheres", roughness=0.1, res=(64, 48), gbuffer=CI_GBUFFER, reference=REF)
    page, summary = run_scene(spec, TraceParams(), tmp_path, quiet=True)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert {"filter", "kind", "name", "mask", "metric", "value"} <= set(s["budget"][0])
    for flt in ("mip", "gaussian"):
        parts = [r["value"] for r in s["budget"] if r["filter"] == flt and r["kind"] == "part"
                 and r["mask"] == "glossy" and r["metric"] == "relmse" and r["name"] != "total"]
        total = [r["value"] for r in s["budget"] if r["filter"] == flt and r["kind"] == "part"
                 and r["mask"] == "glossy" and r["metric"] == "relmse" and r["name"] == "total"]
        assert len(parts) == 4 and sum(parts) == pytest.approx(total[0], rel=1e-9)
        assert (tmp_path / flt / "cone.exr").is_file()
    from ssct_drjit.base.exr import read_exr
    ch, _ = read_exr(tmp_path / "reference" / "screen.exr")
    assert {"R", "G", "B", "variance.R"} <= set(ch)
    ch, _ = read_exr(tmp_path / "exact" / "exact.exr")
    assert {"R", "G", "B", "variance.B"} <= set(ch)
    html = page.read_text()
    assert "Where the error comes from" in html and "cone and pre-filter (R2-R3)" in html
    # another implementation's image on the run's rungs: here SSCT's own, so its total and the
    # screen and march parts are the run's
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "ssct_drjit.cli", "budget", str(tmp_path / "mip" / "reflection.exr"),
                        "--run", str(tmp_path), "--json"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    ext = {(x["name"], x["mask"], x["metric"]): x["value"] for x in json.loads(r.stdout) if x["kind"] == "part"}
    own = {(x["name"], x["mask"], x["metric"]): x["value"] for x in s["budget"]
           if x["kind"] == "part" and x["filter"] == "mip"}
    for k in (("total", "glossy", "relmse"), ("screen", "glossy", "relmse"), ("march", "onscreen", "energy")):
        assert ext[k] == pytest.approx(own[k], rel=1e-5, abs=1e-7), k
    assert ext[("method", "glossy", "relmse")] == pytest.approx(
        own[("cone", "glossy", "relmse")] + own[("fade", "glossy", "relmse")], rel=1e-5, abs=1e-7)
    bad = subprocess.run([sys.executable, "-m", "ssct_drjit.cli", "budget", str(tmp_path / "mip" / "reflection.exr"),
                          "--run", str(tmp_path / "nope")], capture_output=True, text=True)
    assert bad.returncode == 2 and "is missing (a folder written by `ssct export` or `ssct run`)" in bad.stderr, bad.stderr


def test_the_filter_verdict_on_the_cone_part_ignores_r2s_noise():
    """R2 is the frame's, shared by both filters: it cancels in the difference of their cone
    parts, so a difference above the reference's noise floor is a verdict however noisy R2 is."""
    import pandas as pd
    from ssct_drjit.report.tables import budget_answer_md
    rows = []
    for flt, cone in (("mip", 0.030), ("gaussian", 0.028)):
        r = {"scene": "s", "roughness": 0.1, "filter": flt, "cone_mapping": "ggx-energy", "metric": "relmse",
             "mask": "glossy", "method": "ssct", "march": "growing", "fallback": "none", "layers": 1,
             "depth_filter": "plain", "noise_floor": 0.001, "budget_exact_noise_floor": 0.01,
             "budget_screen_relmse": 0.01, "budget_march_relmse": 0.005, "budget_cone_relmse": cone,
             "budget_fade_relmse": 0.0}
        r["budget_total_relmse"] = r["value"] = 0.015 + cone
        rows.append(r)
    line = [ln for ln in budget_answer_md(pd.DataFrame(rows)).splitlines() if ln.startswith("| s | 0.1 |")][0]
    assert line.endswith("| Gaussian | Gaussian |"), line


def test_the_report_page_shows_the_budget_as_tables():
    """The budget's Markdown becomes HTML headings, paragraphs and tables on the report page."""
    from ssct_drjit.report.pages import md_html
    page = md_html("## Title\n\nSome words:\n\n| a | b |\n|---|---|\n| 1 | **2** |\n\nAfter.")
    assert page == ("<h3>Title</h3><p>Some words:</p><table><tr><th>a</th><th>b</th></tr>"
                    "<tr><td>1</td><td><b>2</b></td></tr></table><p>After.</p>")
    from pathlib import Path
    html = (Path(__file__).resolve().parents[1] / "reports" / "filters" / "index.html").read_text()
    section = html[html.index("<h2>Where the error comes from</h2>"):]
    assert "<pre>" not in section and "<table>" in section and "| alpha |" not in section


def test_budget_rows_say_which_image_each_metric_compared():
    """Issue 50: HDR-FLIP compares the composites, relMSE the reflections; the rows say so."""
    from ssct_drjit.measure.budget import split
    rng = np.random.default_rng(0)
    r0 = rng.uniform(0.1, 1.0, (6, 8, 3))
    rungs = {"reference": r0, "screen": r0 * 0.9, "exact": r0 * 0.8, "cone": r0 * 0.7, "ssct": r0 * 0.6}
    rows = split(rungs, {"glossy": np.ones((6, 8), bool)}, base=np.full((6, 8, 3), 0.5))
    images = {(r["metric"], r["image"]) for r in rows if r["kind"] == "rung"}
    assert images == {("relmse", "reflection"), ("flip-hdr", "composite")}
