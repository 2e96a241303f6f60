"""The two-layer GBuffer (`render_gbuffer(layers=2)`, `TraceParams.layers`): a box in front of
a mirror wall, whose answers are known exactly.

World: a unit cube [-0.5, 0.5] x [-0.5, 0.5] x [0, 1] (diffuse) in front of a perfect mirror
wall (z = -2, facing the camera), the camera at (3, 0.3, 5). The mirror beside the box shows
the box's back face (z = 0, facing the wall), which the camera cannot see: it is layer 1 of
the box's pixels (the camera ray's exit from the cube). A red point light between box and
wall lights that back face; a blue one lights the faces the camera sees, so a hit on the
wrong face shows in the colour. Exact answers: the cube's exit point along each camera ray
(slab intersection, numpy), and each mirror pixel's reflected ray cast with Mitsuba.
"""
import numpy as np
import pytest

import ssct_drjit  # noqa: F401  (points Dr.Jit at libLLVM)
from ssct_drjit.base.errors import SSCTError
from ssct_drjit.gbuffer import load_gbuffer, render_gbuffer, save_gbuffer
from ssct_drjit.scenes import load_scene
from ssct_drjit.testing.mirror import exact_mirror_hits
from ssct_drjit.trace import TraceParams, trace

from cli_helpers import assert_one_line_error, assert_wrote_gbuffer, assert_wrote_trace, run_cli  # noqa: E402

BOX_MIRROR_XML = """<scene version="3.0.0">
  <sensor type="perspective">
    <float name="fov" value="45"/>
    <transform name="to_world"><lookat origin="3, 0.3, 5" target="0, 0, -1" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="96"/><integer name="height" value="72"/></film>
  </sensor>
  <shape type="rectangle" id="wall">
    <transform name="to_world"><scale x="4" y="3"/><translate z="-2"/></transform>
    <bsdf type="conductor"><string name="material" value="none"/></bsdf>
  </shape>
  <shape type="cube" id="box">
    <transform name="to_world"><scale value="0.5"/><translate z="0.5"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.8"/></bsdf>
  </shape>
  <emitter type="point"><point name="position" x="0" y="0" z="-1"/><rgb name="intensity" value="8, 1, 1"/></emitter>
  <emitter type="point"><point name="position" x="3" y="2" z="4"/><rgb name="intensity" value="1, 1, 20"/></emitter>
</scene>
"""
BOX_LO = np.array([-0.5, -0.5, 0.0])
BOX_HI = np.array([0.5, 0.5, 1.0])
W, H = 96, 72


@pytest.fixture(scope="module")
def box_mirror(tmp_path_factory):
    path = tmp_path_factory.mktemp("box") / "box_mirror.xml"
    path.write_text(BOX_MIRROR_XML)
    loaded = load_scene(str(path))
    g = render_gbuffer(loaded, W, H, direct_spp=16, albedo_spp=16, layers=2)
    return path, loaded, g


def _box_exit(camera):
    """(HxW view z of the camera ray's exit from the cube, HxW bool: the ray enters the cube,
    HxW bool: it leaves through the back face z = 0)."""
    px, py = camera.pixel_grid()
    o = camera.origin
    d = camera.view_to_world(camera.pixel_to_view(px, py, np.ones((H, W)))) - o
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (BOX_LO - o) / d
        t2 = (BOX_HI - o) / d
    t_near = np.nanmax(np.minimum(t1, t2), axis=-1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=-1)
    inside = (t_far > t_near) & (t_near > 0)
    exit_world = o + t_far[..., None] * d
    on_back = np.abs(exit_world[..., 2] - BOX_LO[2]) < 1e-6
    return camera.world_to_view_points(exit_world)[..., 2], inside, on_back


def test_layer1_is_the_cube_exit_and_closes_the_box_slab(box_mirror):
    _, _, g = box_mirror
    z_exit, box, on_back = _box_exit(g.camera)
    box &= np.isfinite(g.depth)
    inner = box.copy()        # away from the silhouette (pixel centres near an edge may graze)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            inner &= np.roll(np.roll(box, dy, 0), dx, 1)
    assert inner.sum() > 150
    l1 = g.layer1
    np.testing.assert_allclose(l1.depth[inner], z_exit[inner], rtol=1e-4)
    back = g.layer1.slab_back(g.camera, g.depth)
    # the exit faces point away from the camera: layer 1 closes the box's slab on every box pixel
    assert np.isfinite(back[inner]).all()
    np.testing.assert_array_equal(back[inner], l1.depth[inner])
    # the wall has nothing behind it: no second layer, so the thickness rule applies there
    wall = np.isfinite(g.depth) & ~box
    assert np.isinf(l1.depth[wall]).mean() > 0.99
    assert np.isinf(back[wall]).all()
    # the back face is lit by the red light only
    rgb = l1.direct[inner & on_back]
    assert len(rgb) > 50 and (rgb[:, 0] > 0).all() and (rgb[:, 0] > 4 * rgb[:, 2]).all()


def test_two_layer_gbuffer_file_round_trip_and_errors(box_mirror, tmp_path):
    _, _, g = box_mirror
    p = save_gbuffer(g, tmp_path / "g.exr")
    h = load_gbuffer(p)
    assert h.layers == 2
    for name in ("depth", "normal", "direct"):
        np.testing.assert_array_equal(getattr(h.layer1, name), getattr(g.layer1, name))
    from ssct_drjit.base.exr import read_exr, write_exr
    ch, header = read_exr(p)
    del ch["layer1.normal.Y"]
    attrs = {k: str(v) for k, v in header.items() if k.startswith("ssct.")}
    write_exr(tmp_path / "bad.exr", ch, attrs)
    with pytest.raises(SSCTError, match=r"bad.exr: channel 'layer1.normal.Y' is missing"):
        load_gbuffer(tmp_path / "bad.exr")
    one = load_gbuffer(p)
    one.layer1 = None
    with pytest.raises(SSCTError, match="layers: 2 needs a GBuffer with a second layer"):
        trace(one, TraceParams(layers=2))
    with pytest.raises(SSCTError, match="layers: must be 1 or 2"):
        TraceParams(layers=3).validate()


def test_second_layer_finds_the_back_face_the_mirror_shows(box_mirror):
    _, loaded, g = box_mirror
    back = g.layer1.slab_back(g.camera, g.depth)
    r1 = trace(g, TraceParams(layers=1))
    r2 = trace(g, TraceParams(layers=2))
    ex = exact_mirror_hits(loaded, g, r2.traced, back)
    m = ex.checkable & (ex.layer == 1)          # mirror pixels whose exact hit is the back face
    assert m.sum() >= 60
    near = {}
    for name, r in (("1", r1), ("2", r2)):
        d = np.hypot(r.hit_u - ex.u, r.hit_v - ex.v)
        near[name] = r.hit & m & (d <= 1.0)
    assert near["2"].sum() >= 0.8 * m.sum(), (near["2"].sum(), m.sum())
    assert near["1"].sum() <= 0.05 * m.sum(), (near["1"].sum(), m.sum())   # one layer cannot see it
    # shaded from layer 1's direct at the hit: red, as the back face is
    ok = near["2"]
    ju = np.clip(np.floor(np.nan_to_num(ex.u)).astype(int), 0, W - 1)
    jv = np.clip(np.floor(np.nan_to_num(ex.v)).astype(int), 0, H - 1)
    expected = g.glossy_albedo[ok] * g.layer1.direct[jv[ok], ju[ok]]
    got = r2.reflection[ok] / r2.confidence[ok, None]
    assert 0.9 < np.median(got[:, 0] / expected[:, 0]) < 1.1
    assert (got[:, 0] > 3 * got[:, 2]).all()
    for r in (r1, r2):
        assert np.isfinite(r.reflection).all()
    # where no layer 1 closes a slab, two layers trace exactly as one (the thickness rule)
    import copy
    open_back = copy.copy(g)
    open_back.layer1 = copy.copy(g.layer1)
    open_back.layer1.depth = np.full_like(g.layer1.depth, np.inf)
    r_open = trace(open_back, TraceParams(layers=2))
    np.testing.assert_array_equal(r_open.reflection, r1.reflection)
    np.testing.assert_array_equal(r_open.confidence, r1.confidence)


def test_reference_counts_layer1_hits_as_on_screen(box_mirror, tmp_path):
    from ssct_drjit.reference import ReferenceParams, render_reference
    _, loaded, g = box_mirror
    params = ReferenceParams(target_rel_error=0.5, spp_max=32, spp_batch=16, min_batches=2, full_spp=0)
    one = load_gbuffer(save_gbuffer(g, tmp_path / "g.exr"))
    one.layer1 = None
    ref2 = render_reference(loaded, g, params)
    ref1 = render_reference(loaded, one, params)
    np.testing.assert_array_equal(ref1.radiance, ref2.radiance)     # same samples, same quantity
    back = g.layer1.slab_back(g.camera, g.depth)
    ex = exact_mirror_hits(loaded, g, g.glossy_mask, back)
    m = ex.checkable & (ex.layer == 1)
    assert ref1.onscreen[m].mean() < 0.05
    assert ref2.onscreen[m].mean() > 0.95
    from ssct_drjit.reference import cache_key
    assert cache_key(one, params) != cache_key(g, params)


def test_cli_gbuffer_layers_and_trace(box_mirror, tmp_path):
    path, _, _ = box_mirror
    r = run_cli("gbuffer", str(path), "--res", "48x36", "--spp", "2", "--albedo-spp", "2",
                "--layers", "2", "-o", "g2.exr", cwd=tmp_path)
    g2 = assert_wrote_gbuffer(r, tmp_path, "g2.exr", 48, 36, layers=2)
    assert np.isfinite(g2.layer1.depth).sum() > 20              # the box's exit faces
    r = run_cli("trace", "g2.exr", "--layers", "2", "--warm-frames", "0", "-o", "out", cwd=tmp_path)
    ch, params = assert_wrote_trace(r, tmp_path, "out", 48, 36)
    assert params["layers"] == 2 and ", 2 depth layers," in r.stdout
    # what the command traced is the two-layer trace of the file it read
    np.testing.assert_array_equal(ch["confidence"], trace(g2, TraceParams(layers=2)).confidence)
    r = run_cli("gbuffer", str(path), "--res", "48x36", "--spp", "2", "--albedo-spp", "2",
                "-o", "g1.exr", cwd=tmp_path)
    assert_wrote_gbuffer(r, tmp_path, "g1.exr", 48, 36, layers=1)
    (tmp_path / "bad").mkdir()
    r = run_cli("trace", "g1.exr", "--layers", "2", "-o", "bad/out", cwd=tmp_path)
    assert_one_line_error(r, "g1.exr: --layers 2 needs a GBuffer with a second layer", tmp_path / "bad")
