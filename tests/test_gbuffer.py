"""GBuffer export: agreement with Mitsuba's own `aov` integrator, convergence, file round trip."""

from pathlib import Path

import numpy as np
import pytest

from ssct_drjit import SSCTError
from ssct_drjit.base.exr import read_exr, write_exr
from ssct_drjit.gbuffer import (GEOMETRY_AOVS, load_gbuffer, pixel_centre_sensor, render_gbuffer,
                                save_gbuffer)
from ssct_drjit.scenes import load_scene

W, H = 40, 30


@pytest.fixture(scope="module")
def spheres(mi):
    loaded = load_scene("spheres")
    return loaded, render_gbuffer(loaded, W, H, direct_spp=8, albedo_spp=8)


def _mitsuba_aov(mi, loaded, camera):
    """Mitsuba's own aov integrator at pixel centres: t, sh_normal, position."""
    sensor = pixel_centre_sensor(camera)
    integ = mi.load_dict({"type": "aov", "aovs": GEOMETRY_AOVS})
    mi.render(loaded.scene, sensor=sensor, integrator=integ, spp=1)
    bmp = sensor.film().bitmap()
    a = np.array(bmp, dtype=np.float64)
    names = [f.name for f in bmp.struct_()]
    ch = {n: a[..., i] for i, n in enumerate(names)}
    return (ch["dd.T"], np.stack([ch[f"nn.{c}"] for c in "XYZ"], -1),
            np.stack([ch[f"pp.{c}"] for c in "XYZ"], -1))


def test_depth_is_view_z_not_ray_t(mi, spheres):
    loaded, g = spheres
    t, _, _ = _mitsuba_aov(mi, loaded, g.camera)
    surf = g.surface_mask
    # Independent conversion: the ray through the pixel centre has unit direction d (view
    # space); sample_ray starts it at near_clip / d.z along d, so z = (t + near/d.z) * d.z.
    px, py = g.camera.pixel_grid()
    d = g.camera.pixel_to_view(px, py, np.ones_like(px))
    dz = d[..., 2] / np.linalg.norm(d, axis=-1)
    z = t * dz + g.camera.near_clip
    assert surf.sum() > 0.5 * W * H
    np.testing.assert_allclose(g.depth[surf], z[surf], rtol=1e-4)
    assert np.abs(g.depth[surf] - t[surf]).max() > 1e-2, "depth must differ from ray t off-centre"
    assert np.isinf(g.depth[~surf]).all()


def test_reprojection_reproduces_positions_and_normals(mi, spheres):
    loaded, g = spheres
    _, n_world, p_world = _mitsuba_aov(mi, loaded, g.camera)
    surf = g.surface_mask
    p = g.camera.view_to_world(g.view_positions())
    scale = np.linalg.norm(p_world[surf] - g.camera.origin, axis=-1)
    err = np.linalg.norm(p[surf] - p_world[surf], axis=-1) / scale
    assert err.max() < 1e-4, err.max()
    n = g.normal[surf] @ g.camera.to_world[:3, :3].T
    np.testing.assert_allclose(n, n_world[surf], atol=1e-4)
    # view space: camera looks along +z; the floor (world +y normal) points up (+y) in view space
    assert (g.depth[surf] > 0).all()
    floor = g.glossy_mask
    assert np.median(g.normal[floor][:, 1]) > 0.9


@pytest.mark.slow       # statistics over renders (13 s): `make test-all` (CI) runs it
def test_direct_converges_at_the_monte_carlo_rate(mi):
    loaded = load_scene("spheres")
    ref = render_gbuffer(loaded, 32, 32, direct_spp=1024, albedo_spp=1, seed=7).direct
    rmse = [np.sqrt(np.mean((render_gbuffer(loaded, 32, 32, direct_spp=n, albedo_spp=1, seed=s).direct
                             - ref) ** 2)) for n, s in ((4, 1), (16, 2))]
    assert rmse[0] > 0, "direct is not noisy at 4 spp: the test would be meaningless"
    assert 1.7 <= rmse[0] / rmse[1] <= 2.3, rmse


@pytest.mark.slow       # statistics over renders (10 s): `make test-all` (CI) runs it
def test_lobe_channels(mi):
    g = render_gbuffer(load_scene("mirror-wall"), 24, 24, direct_spp=1, albedo_spp=4)
    m = g.glossy_mask
    # smooth 'none' conductor scaled by 0.9: mirror lobe albedo and F0 are exactly 0.9
    np.testing.assert_allclose(g.glossy_albedo[m], 0.9, rtol=1e-4)
    np.testing.assert_allclose(g.f0[m], 0.9, rtol=1e-4)
    assert (g.albedo[m] == 0).all() and (g.roughness[m] == 0).all()
    g = render_gbuffer(load_scene("cbox-glossy", roughness=0.2), 24, 24, direct_spp=1, albedo_spp=16)
    plastic = g.glossy_mask & (g.albedo.max(-1) > 0)   # the roughplastic floor (int_ior 1.9)
    assert plastic.sum() > 5
    np.testing.assert_allclose(g.f0[plastic], (0.9 / 2.9) ** 2, rtol=2e-3)
    assert (g.glossy_albedo[plastic] < 1).all()


def test_round_trip_is_exact(spheres, tmp_path):
    _, g = spheres
    path = save_gbuffer(g, tmp_path / "g.exr")
    g2 = load_gbuffer(path)
    for layer in ("depth", "normal", "emission", "direct", "glossy_albedo", "roughness", "f0", "albedo"):
        assert np.array_equal(g.layer(layer), g2.layer(layer)), layer
    assert g2.camera.to_json() == g.camera.to_json() and g2.scene == g.scene
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.exr"], "temporary file left behind"
    channels, header = read_exr(path)
    assert {"depth", "normal.X", "normal.Y", "normal.Z", "direct.R", "glossy_albedo.B",
            "roughness", "f0.G", "albedo.R", "emission.B"} <= set(channels)
    assert channels["depth"].dtype == np.float32 and "ssct.camera" in header


@pytest.mark.parametrize("damage,match", [
    (lambda ch: ch.pop("normal.Y"), "channel 'normal.Y' is missing"),
    (lambda ch: ch["direct.R"].__setitem__((0, 0), np.nan), "channel 'direct.R' has 1 NaN"),
    (lambda ch: ch["normal.X"].__setitem__((5, 20), 3.0), "non-unit normal"),
    (lambda ch: ch.__setitem__("depth", ch["depth"].astype(np.float16)), "'depth' is float16"),
])
def test_load_rejects_bad_files(spheres, tmp_path, damage, match):
    _, g = spheres
    ch = {k: v.copy() for k, v in g.channels().items()}
    ch["normal.X"][g.surface_mask] = ch["normal.X"][g.surface_mask]  # no-op: keep types
    damage(ch)
    path = write_exr(tmp_path / "bad.exr", ch, {"ssct.camera": g.camera.to_json()})
    with pytest.raises(SSCTError, match=match) as e:
        load_gbuffer(path)
    assert str(path) in str(e.value) and "\n" not in str(e.value)


def test_corrupt_file(tmp_path):
    p = tmp_path / "corrupt.exr"
    p.write_bytes(b"\x76\x2f\x31\x01garbage" * 10)
    with pytest.raises(SSCTError, match="not a readable OpenEXR"):
        load_gbuffer(p)


from cli_helpers import assert_one_line_error, run_cli as _cli  # noqa: E402


@pytest.mark.parametrize("args,match", [
    (["gbuffer", "no-such-scene", "--res", "8x8", "-o", "out.exr"], "unknown scene"),
    (["gbuffer", "spheres", "--res", "8x8", "--set", "floor.alpha=0.1", "-o", "out.exr"],
     "unknown parameter 'floor.alpha'"),
    (["gbuffer", "spheres", "--res", "8x8", "--set", "floor-bsdf.alpha", "-o", "out.exr"], "KEY=VALUE"),
    (["--variant", "foo", "gbuffer", "spheres", "--res", "8x8", "-o", "out.exr"], "unknown variant 'foo'"),
    (["gbuffer", str(Path(__file__)), "--res", "8x8", "-o", "out.exr"], "unknown scene"),
])
def test_cli_errors_are_one_line_and_write_nothing(tmp_path, args, match):
    assert_one_line_error(_cli(*args, cwd=tmp_path), match, tmp_path)


def test_cli_writes_a_gbuffer(tmp_path):
    r = _cli("gbuffer", "mirror-wall", "--res", "16x12", "--spp", "2", "-o", "g.exr", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    g = load_gbuffer(tmp_path / "g.exr")
    assert (g.width, g.height) == (16, 12) and g.meta["direct_spp"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.exr"]


_LOOP_SCENE = """<scene version="3.0.0">
  <integrator type="ssct_gbuffer"><integer name="direct_samples" value="2"/></integrator>
  <sensor type="perspective"><float name="fov" value="40"/>
    <transform name="to_world"><lookat origin="0,0,5" target="0,0,0" up="0,1,0"/></transform>
    <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="8"/><rfilter type="box"/></film>
  </sensor>
  <shape type="sphere"><bsdf type="roughconductor"><float name="alpha" value="0.3"/></bsdf></shape>
  SHAPES
  <emitter type="constant"/>
</scene>"""


def test_integrator_is_usable_from_a_scene_file(mi, tmp_path):
    xml = tmp_path / "s.xml"
    xml.write_text(_LOOP_SCENE.replace("SHAPES", ""))
    scene = mi.load_file(str(xml))
    mi.render(scene, spp=1)
    bmp = scene.sensors()[0].film().bitmap()
    names = [f.name for f in bmp.struct_()]
    assert {"glossy_albedo.R", "roughness", "f0.B", "direct.G"} <= set(names)
    rough = np.array(bmp)[..., names.index("roughness")]
    assert np.isclose(rough[4, 4], 0.3) and rough[0, 0] == 0




def test_plugin_constructors_load_nothing_while_the_scene_loads(mi, tmp_path):
    """`mi.load_file` builds plugins on worker threads in parallel; the package's integrators
    make their helper plugins on first use, never inside the constructor (a nested load there
    raced with the outer one: a corrupted heap, then a segfault in `mi.render`)."""
    xml = tmp_path / "s.xml"
    xml.write_text(_LOOP_SCENE.replace("SHAPES", ""))
    scene = mi.load_file(str(xml))
    integ = scene.integrator()
    assert integ._helpers is None
    mi.render(scene, spp=1)
    assert integ._helpers is not None
    from ssct_drjit.reference.integrator import SSCTGlossyIntegrator
    assert SSCTGlossyIntegrator(mi.Properties())._direct is None


def test_integrator_from_a_scene_file_in_a_loop_in_fresh_processes(tmp_path):
    """The crash reproduced only now and then: 2 fresh processes x 15 parallel loads (with 30
    other plugins built beside ours) and renders each, any crash or wrong image a failure."""
    import subprocess
    import sys
    shapes = "".join(f'<shape type="sphere"><point name="center" x="{i - 15}" y="2" z="-3"/>'
                     '<float name="radius" value="0.2"/><bsdf type="diffuse"/>'
                     '<emitter type="area"><rgb name="radiance" value="1"/></emitter></shape>'
                     for i in range(30))
    xml = tmp_path / "s.xml"
    xml.write_text(_LOOP_SCENE.replace("SHAPES", shapes))
    code = (f"import numpy as np, ssct_drjit\nmi = ssct_drjit.use_variant()\n"
            f"for _ in range(15):\n"
            f"    s = mi.load_file({str(xml)!r}); mi.render(s, spp=1)\n"
            f"    b = s.sensors()[0].film().bitmap(); names = [f.name for f in b.struct_()]\n"
            f"    r = np.array(b)[..., names.index('roughness')]\n"
            f"    assert np.isclose(r[4, 4], 0.3) and r[0, 0] == 0, r\n"
            f"print('ok')\n")
    for _ in range(2):
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
        assert r.returncode == 0 and r.stdout.strip() == "ok", (r.returncode, r.stderr[-2000:])
