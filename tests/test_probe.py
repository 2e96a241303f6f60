"""The reflection probe: its GGX pre-filter against a brute-force convolution, the trace's
fallback on a scene whose reflections are all off screen, files and the CLI."""
import numpy as np
import pytest

from ssct_drjit import SSCTError, use_variant
from cli_helpers import assert_one_line_error, assert_wrote_gbuffer, assert_wrote_trace, run_cli

mi = use_variant()

from ssct_drjit import probe as pr  # noqa: E402
from ssct_drjit.pipeline import CI_GBUFFER, CI_REFERENCE, FrameSpec, evaluate_result, prepare_frame  # noqa: E402
from ssct_drjit.scenes import load_scene  # noqa: E402
from ssct_drjit.trace import TraceParams, trace  # noqa: E402

PREFILTER_TOL = 0.02     # mean |level - brute force| / mean radiance (measured 0.002-0.003, 512 samples)
FALLBACK_TOL = 0.02      # the same for the trace's lookups on `dome` (measured 0.004)


@pytest.fixture(scope="module")
def dome_probe():
    return pr.render_probe(load_scene("dome", {}, 0.25), pr.ProbeParams(res=32, spp=8))


def test_a_constant_environment_stays_constant_at_every_level():
    """Energy: the n.l-weighted GGX average of a constant is that constant, at every alpha."""
    probe = pr.Probe(radiance=np.full((16, 32, 3), 0.7, np.float32), distance=np.full((16, 32), np.inf, np.float32),
                     position=np.zeros(3))
    pp = pr.prefilter_probe(probe)
    assert pp.levels_np.shape == (pr.PROBE_LEVELS, 16, 32, 3)
    np.testing.assert_allclose(pp.levels_np, 0.7, rtol=2e-5)


def test_prefiltered_levels_match_a_brute_force_ggx_convolution(dome_probe):
    """Levels alpha >= 0.25 against the sum over every texel (lower alphas have lobes narrower
    than a texel of this 64x32 probe, where the brute force is no reference)."""
    pp = pr.prefilter_probe(dome_probe)
    H, W = dome_probe.height, dome_probe.width
    dirs = pr.texel_directions(H, W)
    sel = [(y, x) for y in range(1, H, 3) for x in range(0, W, 7)]
    d = np.array([dirs[y, x] for y, x in sel])
    for k, alpha in enumerate(pp.alphas):
        if alpha < 0.25:
            continue
        exact = pr.ggx_convolve_numpy(dome_probe.radiance, d, alpha)
        got = np.array([pp.levels_np[k][y, x] for y, x in sel])
        err = np.abs(got - exact).mean() / exact.mean()
        assert err < PREFILTER_TOL, f"level {k} (alpha {alpha:.3f}): error {err:.3f}"
    np.testing.assert_array_equal(pp.levels_np[0], dome_probe.radiance)     # alpha 0: the image


def test_probe_fallback_on_the_dome_is_the_ggx_convolved_environment(dome_probe):
    """Every reflection of `dome` is off screen: the trace's output is the glossy albedo times
    the probe convolved with the pixel's lobe along its mirror direction (an infinitely
    distant probe here, so the expected direction is the ray's)."""
    spec = FrameSpec("dome", 0.25, (40, 30), gbuffer=CI_GBUFFER)
    g = prepare_frame(spec, with_reference=False).gbuffer
    res = trace(g, TraceParams(fallback="probe", probe_parallax=False), probe=dome_probe)
    assert res.traced.all() and not res.hit.any(), "dome: every pixel reflects off screen"
    none = trace(g, TraceParams(), probe=dome_probe)
    assert not none.reflection.any(), "without the fallback every miss is black"
    # the mirror directions, in numpy, in world space
    cam = g.camera
    px, py = cam.pixel_grid()
    P = cam.pixel_to_view(px, py, g.depth.astype(np.float64))
    V = P / np.linalg.norm(P, axis=-1, keepdims=True)
    N = g.normal.astype(np.float64)
    N = N / np.linalg.norm(N, axis=-1, keepdims=True)
    R = V - 2 * np.sum(V * N, -1, keepdims=True) * N
    d = (R @ cam.to_world[:3, :3].T)[::3, ::3].reshape(-1, 3)
    exact = pr.ggx_convolve_numpy(dome_probe.radiance, d, 0.25) * g.glossy_albedo[::3, ::3].reshape(-1, 3)
    got = res.reflection[::3, ::3].reshape(-1, 3)
    err = np.abs(got - exact).mean() / exact.mean()
    assert err < FALLBACK_TOL, f"fallback vs convolved environment: {err:.3f}"


def test_probe_fallback_on_the_dome_matches_the_path_traced_reference():
    """With parallax correction the fallback is close to Mitsuba's glossy reference on `dome`,
    where SSCT alone is black."""
    frame = prepare_frame(FrameSpec("dome", 0.25, (40, 30), gbuffer=CI_GBUFFER, reference=CI_REFERENCE,
                                    probe=pr.ProbeParams(res=32, spp=8)))
    rows = {}
    for fb in ("none", "probe"):
        r = trace(frame.gbuffer, TraceParams(fallback=fb), probe=frame.probe)
        rows[fb] = {x.metric: x.value for x in evaluate_result(frame, r, ("relmse",), ("glossy",))}
    assert rows["none"]["relmse"] > 0.8
    assert rows["probe"]["relmse"] < 0.03, rows


def test_probe_file_round_trip_and_bad_files(dome_probe, tmp_path):
    path = pr.save_probe(dome_probe, tmp_path / "p.exr")
    back = pr.load_probe(path)
    np.testing.assert_array_equal(back.radiance, dome_probe.radiance)
    np.testing.assert_array_equal(back.distance, dome_probe.distance)
    np.testing.assert_allclose(back.position, dome_probe.position)
    from ssct_drjit.base.exr import write_exr
    z = np.zeros((8, 16), np.float32)
    write_exr(tmp_path / "no_b.exr", {"R": z, "G": z})
    with pytest.raises(SSCTError, match="no_b.exr: channel 'B' is missing"):
        pr.load_probe(tmp_path / "no_b.exr")
    write_exr(tmp_path / "square.exr", {"R": z[:, :8], "G": z[:, :8], "B": z[:, :8]})
    with pytest.raises(SSCTError, match="square.exr: a probe is equirectangular, 2:1"):
        pr.load_probe(tmp_path / "square.exr")
    nan = z.copy()
    nan[0, 0] = np.nan
    write_exr(tmp_path / "nan.exr", {"R": nan, "G": z, "B": z})
    with pytest.raises(SSCTError, match="nan.exr: channels R, G, B have 1 non-finite"):
        pr.load_probe(tmp_path / "nan.exr")
    # a plain RGB environment map loads, at infinite distance
    write_exr(tmp_path / "env.exr", {"R": z + 1, "G": z, "B": z})
    env = pr.load_probe(tmp_path / "env.exr")
    assert np.isinf(env.distance).all()


def test_probe_cli_and_trace_with_it(tmp_path):
    r = run_cli("probe", "dome", "--res", "16", "--spp", "2", "-o", "p.exr", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    probe = pr.load_probe(tmp_path / "p.exr")                  # checks channels, 2:1 and finiteness
    assert (probe.width, probe.height) == (32, 16) and probe.radiance.max() > 0
    at = ", ".join(f"{c:.3f}" for c in probe.position)
    assert f"wrote p.exr  (32x16 equirect at ({at}), 2 rays per texel;" in r.stdout, r.stdout
    r = run_cli("gbuffer", "dome", "--res", "16x12", "--spp", "2", "--albedo-spp", "2", "-o", "g.exr", cwd=tmp_path)
    assert_wrote_gbuffer(r, tmp_path, "g.exr", 16, 12, layers=1)
    r = run_cli("trace", "g.exr", "--probe", "p.exr", "--method", "sssr", "--rays", "2",
                "--warm-frames", "0", "-o", "out", cwd=tmp_path)
    ch, params = assert_wrote_trace(r, tmp_path, "out", 16, 12)
    assert "SSSR 2 rays, probe fallback" in r.stdout
    assert (params["method"], params["rays"], params["fallback"]) == ("sssr", 2, "probe")
    assert ch["R"].max() > 0, "the probe lights the off-screen reflections"


@pytest.mark.parametrize("args, match", [
    (["probe", "dome", "--res", "2", "-o", "x.exr"], "--res: must be >= 4 texels"),
    (["probe", "dome", "--at", "1,2", "-o", "x.exr"], "--at '1,2': expected three finite numbers"),
    (["probe", "dome", "-o", "x.png"], "-o x.png: the probe is an OpenEXR file"),
])
def test_probe_bad_arguments_are_one_line_errors(tmp_path, args, match):
    assert_one_line_error(run_cli(*args, cwd=tmp_path), match, tmp_path)


def test_fallback_without_a_probe_is_a_one_line_error(tmp_path):
    r = run_cli("gbuffer", "dome", "--res", "8x6", "--spp", "1", "--albedo-spp", "1", "-o", "g.exr", cwd=tmp_path)
    assert_wrote_gbuffer(r, tmp_path, "g.exr", 8, 6, layers=1)
    out = tmp_path / "out"
    out.mkdir()
    assert_one_line_error(run_cli("trace", "g.exr", "--fallback", "probe", "-o", "out", cwd=tmp_path),
                          "--fallback probe: needs --probe FILE", out)
    assert_one_line_error(run_cli("trace", "g.exr", "--probe", "g.exr", "-o", "out", cwd=tmp_path),
                          "g.exr: channel 'R' is missing", out)
    with pytest.raises(SSCTError, match="fallback: 'probe' needs a probe"):
        from ssct_drjit.gbuffer import load_gbuffer
        trace(load_gbuffer(tmp_path / "g.exr"), TraceParams(fallback="probe"))
