"""Camera paths (issue 27, `ssct_drjit/paths.py`, `ssct path`): each motion moves the screen by
its step per frame, and a path renders, scores and animates from the CLI."""
import json

import numpy as np
import pytest

from ssct_drjit import SSCTError, use_variant

mi = use_variant()

from cli_helpers import assert_one_line_error, run_cli  # noqa: E402
from ssct_drjit.gbuffer.camera import Camera  # noqa: E402
from ssct_drjit.paths import MOTIONS, PathParams, motion_cameras  # noqa: E402

W, H = 128, 96


def _camera0():
    m = np.eye(4)
    m[:3, 3] = [0.3, 1.0, -2.0]
    return Camera(m, 60.0, 0.05, 100.0, W, H)


@pytest.mark.parametrize("motion", MOTIONS)
def test_each_motion_moves_the_screen_by_its_step(motion):
    """A world point at the median depth z_m: ahead of the camera for pan and orbit (orbit: one
    nearer than its centre, at z_m / 2), near the image's side edge for dolly (0.9 of the way;
    its first move), anywhere for drift; its projection moves step px a frame (5%)."""
    z_m, step = 4.0, 1.5
    cams = motion_cameras(_camera0(), PathParams(motion, 5, step), z_m)
    c0 = cams[0]
    if motion == "dolly":
        view = np.array([0.9 * z_m * c0.tan_half_fov_x, 0.0, z_m])
    elif motion == "orbit":
        view = np.array([0.0, 0.0, z_m / 2])
    else:
        view = np.array([0.0, 0.0, z_m])
    p = c0.view_to_world(view)
    uv = np.array([c.view_to_pixel(c.world_to_view_points(p)) for c in cams])
    moves = np.linalg.norm(np.diff(uv, axis=0), axis=-1)
    expected = {"dolly": 0.9 * step, "orbit": step}.get(motion, step)
    if motion == "dolly":               # the point comes nearer: its motion grows as 1 / (z - d)
        assert moves[0] == pytest.approx(expected, rel=0.05) and (np.diff(moves) > 0).all()
    else:
        np.testing.assert_allclose(moves, expected, rtol=0.05)
    np.testing.assert_allclose(cams[0].to_world, c0.to_world)


@pytest.mark.parametrize("kw, word", [({"motion": "wobble"}, "motion"), ({"frames": 1}, "frames"),
                                      ({"frames": 2.5}, "frames"), ({"step_px": 0.0}, "step_px"),
                                      ({"step_px": float("inf")}, "step_px")])
def test_path_params_are_validated(kw, word):
    with pytest.raises(SSCTError, match=f"^{word}: "):
        PathParams(**kw).validate()


@pytest.mark.slow       # a path's references (8 s): `make test-all` (CI) runs it
def test_ssct_path_renders_scores_and_animates(tmp_path):
    r = run_cli("path", "mirror-wall", "--roughness", "0.1", "--res", "48x36", "--motion", "drift",
                "--frames", "4", "--step", "0.5", "--spp-max", "256", "-o", str(tmp_path / "p"),
                "--cache-dir", str(tmp_path / "cache"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "p" / "path.json").read_text())
    assert s["path"] == {"motion": "drift", "frames": 4, "step_px": 0.5, "floor": "seeds"}
    assert s["filters"] == ["mip", "gaussian"]
    assert len(s["temporal"]) == 3 * 2 * 2                 # frame pairs x filters x (glossy, discontinuity)
    for f in ("mip", "gaussian"):
        g = s["summary"][f]["glossy"]
        for k in ("temporal-relmse", "temporal-flip", "flicker"):
            assert np.isfinite(g[k]["mean"]) and g[k]["mean"] >= 0
        assert 0 < g["temporal-relmse"]["noise_floor"] < g["temporal-relmse"]["mean"]
        # against the second reference: the same change plus the other seed's noise
        assert 0 < g["temporal-relmse"]["second_ref"] < 3 * g["temporal-relmse"]["mean"]
        assert g["relmse"]["max"] >= g["relmse"]["p95"] >= g["relmse"]["mean"]
        assert set(s["summary"][f]) == {"glossy", "discontinuity"}
    from PIL import Image
    with Image.open(tmp_path / "p" / "path.webp") as im:      # filters and the reference; error maps below
        assert im.n_frames == 3 and im.size == (48 * 3, 36 * 2)     # from frame 1: each pair's map
    assert (tmp_path / "p" / "frames.csv").read_text().count("\n") == 1 + 4 * 2 * 2 * 2
    page = (tmp_path / "p" / "index.html").read_text()
    assert 'src="path.webp"' in page and 'src="curves_glossy.png"' in page and str(tmp_path) not in page
    assert any(f"Closer to the true change over glossy pixels: {v}." in page for v in ("Gaussian", "MIP", "within the noise"))
    assert (tmp_path / "p" / "curves_glossy.png").stat().st_size > 1000


def test_bad_path_flags_fail_in_one_line(tmp_path):
    assert_one_line_error(run_cli("path", "spheres", "--frames", "1", "-o", "p", cwd=tmp_path), "--frames: must be")
    assert_one_line_error(run_cli("path", "nosuch", "-o", "p", cwd=tmp_path), "unknown scene 'nosuch'")
    assert not (tmp_path / "p").exists()


@pytest.mark.slow       # a path's references (14 s): `make test-all` (CI) runs it
def test_the_api_renders_a_path_with_the_variance_floor(tmp_path):
    """`ssct_drjit.render_path` with floor 'variance': no second references, a floor from the
    references' variances; every frame pair scored over both masks, and the frames' specs are
    told apart (each frame builds its own pre-filter)."""
    import ssct_drjit
    from ssct_drjit.pipeline import CI_GBUFFER, CI_REFERENCE, FrameSpec
    spec = FrameSpec("mirror-wall", 0.1, (32, 24), gbuffer=CI_GBUFFER, reference=CI_REFERENCE)
    r = ssct_drjit.render_path(spec, ssct_drjit.PathParams("pan", 3, 0.5, floor="variance"),
                               ssct_drjit.TraceParams(), filters=("mip",), cache_dir=tmp_path)
    assert r.prepared.second is None and len(r.prepared.frames) == 3
    assert len({f.spec.key for f in r.prepared.frames}) == 3
    t = [x for x in r.temporal if x["mask"] == "glossy"]
    assert [x["frame"] for x in t] == [1, 2] and all(x["floor"] > 0 for x in t)
    refl = r.scores["mip"].reflections
    assert not np.array_equal(refl[0], refl[1])                  # the camera moved: another frame


PROBE = """<!doctype html><body><pre id=out>pending</pre><script>
const out = document.getElementById('out');
fetch('%s').then(r => r.arrayBuffer()).then(async data => {
  const dec = new ImageDecoder({data, type: 'image/webp'});
  await dec.tracks.ready;
  const t = dec.tracks.selectedTrack;
  out.textContent = `frames ${t.frameCount} animated ${t.animated}`;
}).catch(e => { out.textContent = 'error ' + e; });
</script></body>"""


def test_the_path_page_plays_its_video_in_headless_chromium(tmp_path):
    """`ssct path`'s page names its animated WebP, Chromium's own image decoder (WebCodecs'
    ImageDecoder, reading the file through the page's folder) takes it for an animation with
    every frame, and Chromium renders the page. (Decoding a frame runs off the page's thread and
    may outlast the virtual time budget on a loaded machine: the frame count is what is asserted.)"""
    import re
    import shutil
    import subprocess
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("no chromium on this machine (Debian: apt-get install chromium; CI installs it)")
    r = run_cli("path", "mirror-wall", "--roughness", "0.1", "--res", "32x24", "--motion", "pan", "--frames", "5",
                "--step", "1", "--spp-max", "256", "--floor", "variance", "-o", "p",
                "--cache-dir", str(tmp_path / "cache"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    page = tmp_path / "p" / "index.html"
    videos = re.findall(r'<img src="([^"]+\.webp)"', page.read_text())
    assert videos == ["path.webp"]
    (tmp_path / "p" / "probe.html").write_text(PROBE % videos[0])
    flags = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--allow-file-access-from-files", f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run(flags + ["--virtual-time-budget=15000", "--dump-dom", (tmp_path / "p" / "probe.html").as_uri()],
                         capture_output=True, text=True, timeout=120)
    assert "frames 4 animated true" in dom.stdout, dom.stdout[-300:] + dom.stderr[-300:]
    shot = tmp_path / "page.png"
    subprocess.run(flags + ["--window-size=1000,1200", f"--screenshot={shot}", page.as_uri()],
                   capture_output=True, text=True, timeout=120)
    import matplotlib.image as mpimg
    assert mpimg.imread(shot)[..., :3].std() > 0.05


def test_jod_without_colorvideovdp_fails_before_any_render(tmp_path):
    from ssct_drjit.measure.video_quality import available
    if available():
        pytest.skip("ColorVideoVDP is installed here: the missing-package message cannot show")
    r = run_cli("path", "spheres", "--jod", "-o", "p", cwd=tmp_path)
    assert_one_line_error(r, "--jod needs ColorVideoVDP: pip install 'ssct-eval[video]'")
    assert not (tmp_path / "p").exists()


def test_jod_ranks_a_sequence_nearer_the_reference_higher():
    """ColorVideoVDP (optional): a sequence equal to the reference scores ~10 JOD, one with a
    flicker of 10% on alternate frames less, a larger flicker less still."""
    from ssct_drjit.measure.video_quality import available, jod
    if not available():
        pytest.skip("ColorVideoVDP is not installed (optional: pip install 'ssct-eval[video]'; it pulls PyTorch)")
    rng = np.random.default_rng(0)
    ref = np.repeat(rng.uniform(0.2, 0.8, (1, 48, 64, 3)), 8, axis=0)
    sign = np.where(np.arange(8) % 2 == 0, 1.0, -1.0)[:, None, None, None]
    same, small, large = jod(ref, ref), jod(ref * (1 + 0.05 * sign), ref), jod(ref * (1 + 0.2 * sign), ref)
    assert same > 9.9 and same > small > large
