"""The renderer on its own: a sample of the committed inputs (tests/data) rendered again with
Mitsuba and compared with robust statistics whose limits are statements about the quantities
(`render_check.gbuffer_change` / `GBUFFER_LIMITS`: pixels whose coverage flips, depth moves by
more than 1e-4 relative, normal turns by more than 0.5 degrees, colour changes; a reference's
tile and image sums against both variances), not about the machine that wrote the files. Planted
defects (the camera turned by a pixel, a wrong roughness, two AOVs swapped) must fail them.

The golden and threshold tests read the same files and never render (`no_mitsuba`)."""
from dataclasses import replace

import numpy as np
import pytest

import ssct_drjit

mi = ssct_drjit.use_variant()

from ssct_drjit.ci import case_inputs as ci  # noqa: E402
from ssct_drjit.ci import render_check as rc  # noqa: E402
from ssct_drjit.ci import golden  # noqa: E402
from ssct_drjit.ci import thresholds as th  # noqa: E402

GOLDEN_META, GOLDEN_STORE = ci.load(golden.inputs_file())
THRESHOLD_META, THRESHOLD_STORE = ci.load(th.inputs_file())
# a sample: corridor's far, grazing walls (what moved most between CPUs), curved silhouettes with
# a second layer, a rough and a textured-roughness frame
GBUFFER_SAMPLE = ("corridor-sharp", "spheres-medium", "veach-plates-rough", "roughness-map-scene")
REFERENCE_SAMPLE = ("spheres-medium", "corridor-sharp")
NEW_SEED = 7           # independent of the committed references' seeds (0..4)


def _case(fid):
    return next(c for c in th.cases() if ci.frame_id(c) == fid)


def _render_gbuffer(fid, roughness=None):
    return rc.rerender_gbuffer(_case(fid), GOLDEN_STORE[fid].gbuffer, roughness)


@pytest.mark.parametrize("fid", GBUFFER_SAMPLE)
def test_gbuffer_renders_as_committed(fid):
    new = _render_gbuffer(fid)
    old = GOLDEN_STORE[fid].gbuffer
    assert new.scene["hash"] == GOLDEN_STORE[fid].keys["scene"], "the scene's content changed"
    assert new.camera.to_json() == old.camera.to_json()
    change = rc.gbuffer_change(new, old)
    bad = rc.gbuffer_verdict(change)
    assert not bad, f"{fid} rendered on this machine differs from tests/data ({GOLDEN_META['cpu']}): " + "; ".join(bad)
    if old.layer1 is not None:
        c1 = rc.layer1_change(new, old)
        assert c1["coverage"] <= rc.GBUFFER_LIMITS["coverage"] and c1["depth"] <= rc.GBUFFER_LIMITS["depth"], c1


def test_planted_gbuffer_defects_fail_and_float_rounding_passes(monkeypatch):
    """corridor-sharp: the same statistics fail for the camera turned by one pixel, the roughness
    1.5x the bucket's, and the diffuse and glossy albedo AOVs swapped in the integrator; a copy
    with every float rounded to the next representable value passes."""
    from ssct_drjit.gbuffer import render as gb
    from ssct_drjit.gbuffer import integrator as integrators
    fid = "corridor-sharp"
    old = GOLDEN_STORE[fid].gbuffer
    rounded = replace(old, **{k: np.nextafter(getattr(old, k), np.float32(np.inf)).astype(np.float32)
                              for k in ("depth", "normal", "direct", "glossy_albedo", "albedo", "f0")})
    assert not rc.gbuffer_verdict(rc.gbuffer_change(rounded, old))
    verdicts = {}
    with monkeypatch.context() as m:
        scene_camera = gb.scene_camera
        m.setattr(gb, "scene_camera", lambda *a: rc.turned(scene_camera(*a)))
        verdicts["camera turned by a pixel"] = rc.gbuffer_verdict(rc.gbuffer_change(_render_gbuffer(fid), old))
    verdicts["roughness 1.5x"] = rc.gbuffer_verdict(rc.gbuffer_change(
        _render_gbuffer(fid, roughness=1.5 * _case(fid).roughness), old))
    with monkeypatch.context() as m:
        names = list(integrators.GBUFFER_AOVS)
        i, j = names.index("albedo.R"), names.index("glossy_albedo.R")
        names[i:i + 3], names[j:j + 3] = names[j:j + 3], names[i:i + 3]
        m.setattr(integrators, "GBUFFER_AOVS", names)
        verdicts["albedo and glossy_albedo swapped"] = rc.gbuffer_verdict(
            rc.gbuffer_change(_render_gbuffer(fid), old))
    missed = [k for k, v in verdicts.items() if not v]
    assert not missed, f"planted defects pass the renderer check: {missed}"


def _render_reference(fid, seed, roughness=None):
    return rc.rerender_reference(_case(fid), THRESHOLD_STORE[fid].gbuffer, seed, roughness)


@pytest.mark.slow       # reference renders (8 s each): `make test-all` (CI) runs it
@pytest.mark.parametrize("fid", REFERENCE_SAMPLE)
def test_reference_renders_as_committed_within_its_noise(fid):
    """A reference of another seed against the committed one of seed 0: each 8x8 tile's and the
    image's radiance sum agree within their standard errors (Sidak over the tiles, alpha 1e-3)."""
    new = _render_reference(fid, NEW_SEED)
    old = THRESHOLD_STORE[fid].references[0]
    z = rc.reference_z(new, old)
    limit = rc.reference_limit(3 * z["n_tiles"] + 3)
    assert z["n_tiles"] >= 4
    assert z["image"] <= limit and z["tiles"] <= limit, (
        f"{fid}: reference differs from tests/data ({THRESHOLD_META['cpu']}) beyond its noise: {z}, limit {limit:.2f}")


@pytest.mark.slow       # reference renders (6 s): `make test-all` (CI) runs it
def test_planted_reference_defects_fail():
    """The same Z statistics fail for a roughness 1.5x the bucket's and for radiance scaled by
    1.05, and pass for the committed reference of another seed."""
    fid = "spheres-medium"
    refs = THRESHOLD_STORE[fid].references
    old = refs[0]
    same = rc.reference_z(refs[1], old)
    limit = rc.reference_limit(3 * same["n_tiles"] + 3)
    assert same["image"] <= limit and same["tiles"] <= limit, same
    wrong = _render_reference(fid, NEW_SEED, roughness=1.5 * _case(fid).roughness)
    z = rc.reference_z(wrong, old)
    assert max(z["image"], z["tiles"]) > limit, f"roughness 1.5x passes: {z}"
    scaled = replace(refs[1], radiance=refs[1].radiance * np.float32(1.05))
    z = rc.reference_z(scaled, old)
    assert max(z["image"], z["tiles"]) > limit, f"radiance x1.05 passes: {z}"


def test_no_mitsuba_makes_every_render_fail(no_mitsuba):
    """The guard the golden and threshold tests run under."""
    from conftest import RenderCalled
    from ssct_drjit import gbuffer, reference, scenes
    with pytest.raises(RenderCalled):
        scenes.load_scene("spheres")
    with pytest.raises(RenderCalled):
        mi.load_dict({"type": "scene"})
    with pytest.raises(RenderCalled):
        mi.load_dict({"type": "path"})
    assert mi.load_dict({"type": "roughconductor"}) is not None     # a BSDF (SSSR's GGX) is no render
    with pytest.raises(RenderCalled):
        gbuffer.render_gbuffer(None, 4, 4)
    with pytest.raises(RenderCalled):
        reference.render_reference(None, None)
