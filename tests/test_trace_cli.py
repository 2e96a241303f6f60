"""`ssct trace` and `ssct run` as a user runs them (subprocess)."""
import json

import numpy as np
import pytest

from ssct_drjit.base.exr import read_exr


from cli_helpers import assert_one_line_error, run_cli as _cli  # noqa: E402


@pytest.fixture(scope="module")
def gbuffer_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("gb")
    r = _cli("gbuffer", "spheres", "--res", "32x24", "--spp", "2", "--albedo-spp", "4",
             "--roughness", "0.1", "-o", "gbuffer.exr", cwd=d)
    assert r.returncode == 0, r.stderr
    return d / "gbuffer.exr"


def test_trace_writes_outputs_and_prints_the_timing_split(gbuffer_file, tmp_path):
    r = _cli("trace", str(gbuffer_file), "--filter", "gaussian", "-o", "OUT", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "OUT"
    assert sorted(p.name for p in out.iterdir()) == ["composite.exr", "composite.png",
                                                      "reflection.exr", "reflection.png"]
    ch, header = read_exr(out / "reflection.exr")
    assert set(ch) == {"R", "G", "B", "confidence", "hit.u", "hit.v", "steps"}
    assert json.loads(header["ssct.trace.params"])["filter"] == "gaussian"
    assert (ch["confidence"] > 0).sum() > 0 and np.isfinite(ch["R"]).all()
    ch, _ = read_exr(out / "composite.exr")
    assert set(ch) == {"R", "G", "B"}
    for word in ("first call", "compile", "warm frame", "its kernels", "prefilter", "trace"):
        assert word in r.stdout, r.stdout


@pytest.mark.parametrize("args,name", [(["--growth", "0.5"], "--growth:"), (["--max-steps", "0"], "--max-steps:")])
def test_trace_bad_parameter_is_a_one_line_error(gbuffer_file, tmp_path, args, name):
    assert_one_line_error(_cli("trace", str(gbuffer_file), *args, "-o", "OUT", cwd=tmp_path),
                          name, tmp_path)


def test_run_writes_the_report(tmp_path):
    r = _cli("run", "mirror-wall", "--res", "24x18", "--spp", "2", "-o", "OUT", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "OUT"
    names = {p.name for p in out.iterdir()}
    assert {"index.html", "summary.json", "gbuffer.exr", "mip", "gaussian"} <= names
    summary = json.loads((out / "summary.json").read_text())
    assert [row["filter"] for row in summary["runs"]] == ["mip", "gaussian", "gaussian-pyramid"]
    for f in ("mip", "gaussian", "gaussian-pyramid"):
        assert {"reflection.exr", "composite.exr", "reflection.png", "composite.png"} <= \
            {p.name for p in (out / f).iterdir()}
    assert {"reference", "mip", "gaussian"} <= names
    assert {"reference.exr", "reference.json", "reference.png"} <= {p.name for p in (out / "reference").iterdir()}
    assert {r["mask"] for r in summary["metrics"]} == {"glossy", "onscreen", "offscreen"}
    page = (out / "index.html").read_text()
    for img in ("mip/reflection.png", "gaussian/reflection.png", "mip/composite.png",
                "gaussian/composite.png", "reference/reference.png", "gaussian/flip.png",
                "mip/relerr.png", "flip_colorbar.png", "relerr_colorbar.png"):
        assert img in page and (out / img).is_file(), img
    assert "relmse" in page and "flip-hdr" in page
    assert "no scene overrides" in page and " spp" in page and "{}" not in page
    assert page.count("<tr class=win>") == 6                # a winner row per mask, in the verdict and the table
    # the verdict first: the winners, the budget's bars, the table, then the images
    assert page.index("<h2>Verdict</h2>") < page.index("<h2>Where the error comes from") \
        < page.index("<h2>Errors against") < page.index("<h2>Images</h2>") < page.index("mip/reflection.png")
    import matplotlib.image as mpimg
    flip = mpimg.imread(out / "gaussian" / "flip.png")[..., :3]
    assert flip.std(axis=-1).max() > 0.05                   # a colour map, not grey


def test_trace_of_a_corrupt_or_missing_gbuffer_is_a_one_line_error(tmp_path):
    bad = tmp_path / "in" / "corrupt.exr"
    bad.parent.mkdir()
    bad.write_bytes(b"\x76\x2f\x31\x01" + b"not an exr" * 20)
    out = tmp_path / "out"
    out.mkdir()
    assert_one_line_error(_cli("trace", str(bad), "-o", "OUT", cwd=out), "not a readable OpenEXR", out)
    assert_one_line_error(_cli("trace", str(tmp_path / "nope.exr"), "-o", "OUT", cwd=out),
                          "no such file", out)


def test_output_naming_an_existing_file_is_a_one_line_error(gbuffer_file, tmp_path):
    (tmp_path / "taken").write_text("not a folder")
    assert_one_line_error(_cli("trace", str(gbuffer_file), "-o", "taken", cwd=tmp_path), "taken")


@pytest.mark.parametrize("value", ["-1", "5"])
def test_roughness_outside_0_1_is_a_one_line_error(tmp_path, value):
    assert_one_line_error(_cli("gbuffer", "spheres", "--res", "8x6", "--roughness", value,
                               "-o", "g.exr", cwd=tmp_path), "--roughness", folder=tmp_path)


def test_run_page_renders_in_headless_chromium(tmp_path):
    """The page of `ssct run` opens from disk in a real browser: Chromium renders it and the
    DOM holds the images, the comparison sliders and the winner rows."""
    import shutil
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("no chromium on this machine (Debian: apt-get install chromium; CI installs it)")
    import subprocess
    r = _cli("run", "mirror-wall", "--res", "32x24", "--spp", "2", "-o", "OUT", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    page = (tmp_path / "OUT" / "index.html").resolve()
    flags = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run(flags + ["--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=120)
    assert "class=\"win\"" in dom.stdout or "class=win" in dom.stdout, dom.stderr[-500:]
    # a slider per filter's composite and cone rung (R3), and for R1 and R2
    from ssct_drjit.prefilter import PREFILTERS
    assert dom.stdout.count('type="range"') == 2 + 2 * len(PREFILTERS) and "flip_colorbar.png" in dom.stdout
    assert "Where the error comes from" in dom.stdout
    text = dom.stdout
    assert text.index(">Verdict<") < text.index("Where the error comes from") < text.index(">Images<"), \
        "the run page's first screen is not the verdict"
    shot = tmp_path / "page.png"
    subprocess.run(flags + ["--window-size=1200,1600", f"--screenshot={shot}", page.as_uri()],
                   capture_output=True, text=True, timeout=120)
    import matplotlib.image as mpimg
    img = mpimg.imread(shot)
    assert img.shape[0] >= 1000 and img[..., :3].std() > 0.05      # a rendered page, not blank
