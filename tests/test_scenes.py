"""Scene library: built-ins load with named glossy materials, stable keys, overrides, real scenes."""
import numpy as np
import pytest

from ssct_drjit import SSCTError
from ssct_drjit.gbuffer import render_gbuffer
from ssct_drjit.scenes import BUILTIN, CORE_SCENES, load_scene, parse_overrides, scene_info

from conftest import skip_without_assets


@pytest.mark.parametrize("name", CORE_SCENES)       # the content scenes: tests/test_content_scenes.py
def test_builtin_roughness_is_reported(mi, name):
    spec = BUILTIN[name]
    skip_without_assets(name)
    loaded = load_scene(name, roughness=0.23 if spec.has_roughness_axis else None)
    g = render_gbuffer(loaded, 24, 24, direct_spp=2, albedo_spp=4)
    mask = g.glossy_mask
    assert mask.sum() >= 10, f"{name}: only {mask.sum()} glossy pixels"
    assert np.isfinite(g.direct).all() and (g.direct >= 0).all()
    if spec.roughness_keys:
        assert np.allclose(g.roughness[mask], 0.23, atol=1e-6), np.unique(g.roughness[mask])
    elif spec.roughness_arg:   # a map scaled by --roughness: puddles 0.023, stone or tiles 0.23
        vals = g.roughness[mask]
        assert vals.min() >= 0.023 - 1e-4 and vals.max() <= 0.23 + 1e-4, (vals.min(), vals.max())
        assert np.isclose(vals.max(), 0.23, atol=2e-3), vals.max()
    else:  # roughness-map: the stripes 0.01 .. 0.5
        vals = np.unique(np.round(g.roughness[mask], 3))
        assert vals.min() >= 0.0099 and vals.max() <= 0.5001 and len(vals) >= 4, vals


def test_stable_keys_across_loads(mi, shared_scenes):
    path = str(shared_scenes / "veach-mis" / "veach_mis.xml")
    a, b = load_scene(path), load_scene(path)
    assert a.stable_keys == b.stable_keys
    assert not any(k.startswith("object_") for k in a.stable_keys)
    assert {"plate1.bsdf.alpha", "plate4.bsdf.alpha"} <= set(a.stable_keys)


def test_override_changes_only_that_plate(mi, shared_scenes):
    path = str(shared_scenes / "veach-mis" / "veach_mis.xml")
    loaded = load_scene(path, {"plate1.bsdf.alpha": "0.3"})
    values = {k: np.ravel(np.array(loaded.params[loaded.aliases[k]]))[0] for k in loaded.roughness_keys}
    assert values["plate1.bsdf.alpha"] == pytest.approx(0.3)
    assert values["plate4.bsdf.alpha"] == pytest.approx(0.1)
    rows = {r["shape"]: r for r in scene_info(loaded)}
    assert rows["plate2"]["glossy"] and not rows["floor"]["glossy"]


def test_shared_scenes_give_sane_gbuffers(mi, shared_scenes):
    for path, glossy in ((shared_scenes / "veach-mis" / "veach_mis.xml", True),
                         (shared_scenes / "cbox" / "cbox-rgb.xml", False)):
        g = render_gbuffer(load_scene(str(path)), 32, 24, direct_spp=4, albedo_spp=4)
        surf = g.surface_mask
        assert surf.mean() > 0.5
        assert (g.depth[surf] > g.camera.near_clip).all() and (g.depth[surf] < g.camera.far_clip).all()
        assert np.allclose(np.linalg.norm(g.normal[surf], axis=-1), 1, atol=1e-3)
        assert g.direct[surf].mean() > 0
        assert (g.glossy_mask.sum() > 0) == glossy
    # Veach's plates: roughplastic, int_ior 2 -> F0 = (1/3)^2
    g = render_gbuffer(load_scene(str(shared_scenes / "veach-mis" / "veach_mis.xml")), 32, 24, 2, 4)
    assert np.allclose(g.f0[g.glossy_mask], 1 / 9, rtol=1e-3)
    found = np.unique(g.roughness[g.glossy_mask])
    assert np.isin(np.round(found, 4), np.float32([0.005, 0.02, 0.05, 0.1])).all(), found


def test_bad_inputs_are_one_line_errors(mi):
    with pytest.raises(SSCTError, match="unknown scene 'nope'"):
        load_scene("nope")
    with pytest.raises(SSCTError, match="unknown parameter 'floor.alpha'"):
        load_scene("spheres", {"floor.alpha": "0.1"})
    with pytest.raises(SSCTError, match="KEY=VALUE"):
        parse_overrides(["floor-bsdf.alpha"])
    with pytest.raises(SSCTError, match="must be a number"):
        load_scene("spheres", {"floor-bsdf.alpha": "rough"})


def test_content_hash_is_deterministic_and_per_scene(mi):
    a, b = load_scene("spheres"), load_scene("spheres")
    assert a.content_hash == b.content_hash
    assert load_scene("corridor").content_hash != a.content_hash


def test_builtin_veach_plates_match_the_shared_scene(mi, shared_scenes):
    """The built-in rebuild of Veach's MIS scene sees what the third-party file sees: the same
    plate roughness values, the same depth and nearly the same glossy pixels."""
    import numpy as np
    from ssct_drjit.gbuffer import render_gbuffer
    from ssct_drjit.scenes import load_scene
    a = render_gbuffer(load_scene("veach-plates"), 96, 64, 1, 2)
    b = render_gbuffer(load_scene(str(shared_scenes / "veach-mis" / "veach_mis.xml")), 96, 64, 1, 2)
    assert set(np.unique(np.round(a.roughness, 4))) == set(np.unique(np.round(b.roughness, 4)))
    both = np.isfinite(a.depth) & np.isfinite(b.depth)
    assert both.mean() > 0.95
    assert np.median(np.abs(a.depth[both] - b.depth[both]) / b.depth[both]) < 0.01
    assert (a.glossy_mask != b.glossy_mask).mean() < 0.05


def test_a_scene_files_roughness_keys_read_as_set_takes_them(mi, tmp_path):
    """Issue 50: `scene info` named a scene file's texture-valued alpha 'floor-metal.alpha.value'
    where a built-in's reads 'floor-bsdf.alpha'; both now read as `--set` takes them."""
    xml = tmp_path / "s.xml"
    xml.write_text("""<scene version="3.0.0">
  <sensor type="perspective"><float name="fov" value="45"/>
    <transform name="to_world"><lookat origin="0, 1, 3" target="0, 0, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="6"/></film></sensor>
  <bsdf type="roughconductor" id="floor-metal"><string name="distribution" value="ggx"/>
    <float name="alpha" value="0.2"/></bsdf>
  <shape type="rectangle" id="floor"><ref id="floor-metal"/>
    <transform name="to_world"><rotate x="1" angle="-90"/><scale value="3"/></transform></shape>
  <emitter type="constant"/>
</scene>""")
    loaded = load_scene(str(xml))
    assert loaded.roughness_keys and not any(k.endswith(".value") for k in loaded.roughness_keys)
    rows = scene_info(loaded)
    assert all(not k.endswith(".value") for r in rows for k in r["roughness_keys"])
    key = loaded.roughness_keys[0]
    set_ = load_scene(str(xml), {key: "0.05"})                 # the key as shown is the key --set takes
    assert set_.overrides == {key: "0.05"}
    rough = load_scene(str(xml), roughness=0.3)
    real = rough.aliases.get(key) or rough.aliases[key + ".value"]
    assert np.ravel(np.array(rough.params[real]))[0] == pytest.approx(0.3)
