"""The content scenes (issue 38): each loads with its class, the GBuffer carries what it needs
(textured colour, the baked normal map's shading normals, the roughness map, cut-outs as
absent, radiance far above 1), and the wrappers the export cannot read are named."""
import re
from pathlib import Path

import numpy as np
import pytest

from ssct_drjit.scenes import BUILTIN, CONTENT_SCENES, MARCH_SCENES, content_class, load_scene
from ssct_drjit.scenes import content as C

from conftest import skip_without_assets
from sweep_configs import write_sweep


def test_every_scene_has_a_known_content_class_and_the_content_library_covers_them():
    assert {s.content for s in BUILTIN.values()} <= set(C.CONTENT_CLASSES)
    classes = {BUILTIN[n].content for n in CONTENT_SCENES}
    assert {"textured", "normal-mapped", "thin", "hdr", "outdoor"} <= classes
    assert not set(CONTENT_SCENES) & set(MARCH_SCENES), "the CI cases' library is unchanged"
    assert content_class("my/scene.xml") == "user"
    assert all(BUILTIN[n].has_roughness_axis for n in CONTENT_SCENES)


def test_every_content_class_has_three_scenes_in_the_content_sweep():
    """A class's answer is not one scene's (issue 49): bench/configs/content.toml sweeps at least
    three scenes of each class."""
    import tomllib
    cfg = tomllib.loads((Path(__file__).parents[1] / "bench" / "configs" / "content.toml").read_text())
    scenes = cfg["grid"]["scenes"]
    for c in C.CONTENT_CLASSES:
        n = [s for s in scenes if content_class(s) == c]
        assert len(n) >= 3, (c, n)


def test_every_photograph_used_has_its_licence_stated():
    src = "".join(Path(C.__file__).with_name(f).read_text() for f in ("content.py", "content_more.py"))
    used = set(re.findall(r'photo\("([a-z_]+)"', src)) | set(re.findall(r'_picture\(mi, "([a-z_]+)"', src))
    assert used and used <= set(C.PHOTOS), used - set(C.PHOTOS)
    assert all(("public domain" in v) or ("CC0" in v) for v in C.PHOTOS.values())


def test_photo_is_linear_reflectance_of_the_photograph():
    img = C.photo("coffee", size=64)
    assert 32 < img.shape[1] <= 64 and img.shape[2] == 3 and img.dtype == np.float32
    assert 0.0 <= img.min() and img.max() <= 0.85 + 1e-6 and img.std() > 0.05


def test_cutout_keeps_exactly_the_opaque_texels(mi):
    op = np.zeros((4, 6))
    op[1, 2] = op[3, 5] = 1.0
    op[0, 0] = 0.49                                   # below the alpha test
    m = C.cutout(mi, "c", op, (0.0, 0.0, 0.0), 6.0, {"type": "diffuse"})
    assert m.face_count() == 4                        # two quads
    scene = mi.load_dict({"type": "scene", "c": m})
    def hit(x, y):
        ray = mi.Ray3f(mi.Point3f(x, y, 1.0), mi.Vector3f(0, 0, -1))
        return bool(np.asarray(scene.ray_intersect(ray).is_valid())[0])
    # texel (row 1, col 2) spans x in [-1, 0], y in [0, 1]; (row 0, col 0) is cut away
    assert hit(-0.5, 0.5) and not hit(-2.5, 1.5) and not hit(0.5, 0.5)


def test_grid_floor_bakes_the_normal_map_into_its_shading_normals(mi):
    nm = np.zeros((8, 8, 3))
    nm[..., 2] = 1.0
    nm[:, 4:, 0] = 0.6                                # tilted toward +x on the right half
    nm /= np.linalg.norm(nm, axis=-1, keepdims=True)
    m = C.grid_floor(mi, "f", 2.0, 2.0, nm, {"type": "diffuse"})
    scene = mi.load_dict({"type": "scene", "f": m})
    o = mi.Point3f([-0.9, 0.9], [1.0, 1.0], [0.0, 0.0])
    si = scene.ray_intersect(mi.Ray3f(o, mi.Vector3f(0, -1, 0)))
    n = np.stack([np.asarray(si.sh_frame.n[i]) for i in range(3)], -1)
    np.testing.assert_allclose(n[0], [0, 1, 0], atol=1e-5)
    assert n[1, 0] > 0.45 and abs(n[1, 2]) < 1e-5     # the map's tilt, in world space


@pytest.mark.parametrize("name", CONTENT_SCENES)
def test_content_scene_gbuffer(mi, name):
    from ssct_drjit.gbuffer import render_gbuffer
    skip_without_assets(name)
    g = render_gbuffer(load_scene(name, roughness=0.2), 40, 30, direct_spp=2, albedo_spp=4)
    m = g.glossy_mask
    assert m.mean() > 0.15, m.mean()
    assert np.isfinite(g.direct).all() and g.direct.max() > 0.1
    r = g.roughness[m]
    if BUILTIN[name].roughness_keys:
        assert np.allclose(r, 0.2, atol=1e-6), np.unique(r)
    else:                     # roughness_arg: a map scaled by --roughness (puddles 0.02, stone or tiles 0.2)
        assert r.min() >= 0.02 - 1e-4 and np.isclose(r.max(), 0.2, atol=2e-3), (r.min(), r.max())
    if BUILTIN[name].content == "hdr":
        assert g.direct.max() > 5.0, g.direct.max()       # the sunlit facade, far above 1
    if name == "puddles":                                 # the roughness map and the normal map
        r = g.roughness[m]
        assert r.min() < 0.05 and r.max() > 0.19, (r.min(), r.max())
        n = g.normal[m & (g.roughness > 0.15)]
        assert np.degrees(np.arccos(np.clip(n @ n.mean(0) / np.linalg.norm(n.mean(0)), -1, 1))).max() > 3


def test_the_export_names_the_wrappers_it_cannot_read(mi, capsys):
    from ssct_drjit.gbuffer import render_gbuffer
    from ssct_drjit.scenes.loading import unsupported_bsdfs
    d = C.scene_railing(mi)
    d["wall"]["bsdf"] = {"type": "mask", "opacity": 0.5, "bsdf": {"type": "diffuse"}}
    import ssct_drjit.scenes.builtin as B
    spec = B.BUILTIN["railing"]
    B.BUILTIN["railing-masked"] = B.BuiltinScene("railing-masked", lambda mi, a=0.1: d, spec.roughness_keys, "t")
    try:
        loaded = load_scene("railing-masked")
        lines = unsupported_bsdfs(loaded)
        assert len(lines) == 1 and "'wall'" in lines[0] and "mask" in lines[0]
        g = render_gbuffer(loaded, 8, 6, direct_spp=1, albedo_spp=1)
        assert g.meta["unsupported"] == lines
        assert "ssct: warning: scene railing-masked: shape 'wall'" in capsys.readouterr().err
        assert unsupported_bsdfs(load_scene("railing")) == []
    finally:
        del B.BUILTIN["railing-masked"]


def test_asset_scenes_without_the_assets_fail_in_one_line_and_sweeps_skip_them(monkeypatch, tmp_path, capsys):
    from ssct_drjit import SSCTError
    from ssct_drjit.scenes import assets_missing
    from ssct_drjit.sweeps import load_config
    monkeypatch.setenv("SSCT_SHARED_DIR", str(tmp_path / "nowhere"))
    assert "assets-tiles: skipped" in assets_missing("assets-tiles") and assets_missing("gallery") is None
    with pytest.raises(SSCTError, match=r"^floor_tiles.jpg: missing from ../shared/scenes/assets"):
        C.scene_assets_tiles(None)
    cfg = write_sweep(tmp_path, grid={"scenes": ["gallery", "assets-tiles"], "roughness": [0.1], "res": ["16x12"]})
    sweep = load_config(cfg)
    assert {c.scene for c in sweep.configs} == {"gallery"}
    assert "ssct: scene assets-tiles: skipped" in capsys.readouterr().err
