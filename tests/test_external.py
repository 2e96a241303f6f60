"""The workflow of a team scoring its own SSR (docs/exchange.md), through the CLI: export frames,
write images the way the docs say, record thresholds from a baseline's images, gate on them
(exit 0 / 1 / 2, JUnit XML), and the input checks (the composite, a black image, a TIFF under an
.exr name, wrong size / channels / values) with their one-line reasons."""
import json
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import ssct_drjit

mi = ssct_drjit.use_variant()

from pathlib import Path  # noqa: E402

import cli_helpers  # noqa: E402
from ssct_drjit.outside import exchange, gate  # noqa: E402

RES = "48x36"
ROOT = Path(__file__).resolve().parents[1]


def run_cli(argv):
    r = cli_helpers.run_cli(*argv, cwd=ROOT)
    return r.returncode, r.stdout, r.stderr


def write_test_exr(path, rgb):
    """The docs' snippet: an HxWx3 float32 array of L_glossy as an OpenEXR file."""
    import OpenEXR
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    channels = {c: np.ascontiguousarray(rgb[..., i], dtype=np.float32) for i, c in enumerate("RGB")}
    with OpenEXR.File(header, channels) as f:
        f.write(str(path))


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """spheres at two roughness values, and an 'engine' (SSCT MIP on the exported GBuffer) that
    wrote one image per frame."""
    d = tmp_path_factory.mktemp("ext")
    code, out, err = run_cli(["export", "spheres", "--roughness-values", "0.1", "0.3", "--res", RES,
                              "--spp", "4", "--albedo-spp", "8", "--target-rel-error", "0.1",
                              "--spp-max", "256", "-o", str(d / "exports")])
    assert code == 0, err
    exports = exchange.find_exports(d / "exports")
    assert [e.frame for e in exports] == [f"spheres-a0.1-{RES}", f"spheres-a0.3-{RES}"]
    from ssct_drjit.trace import TraceParams, trace
    (d / "baseline").mkdir()
    (d / "engine").mkdir()
    for e in exports:
        r = trace(e.gbuffer, TraceParams(filter="mip")).reflection
        write_test_exr(d / "baseline" / f"{e.frame}.exr", r)
        write_test_exr(d / "engine" / f"{e.frame}.exr", r)
    return d, exports


def test_export_writes_the_documented_files(exported):
    d, exports = exported
    e = exports[0]
    m = json.loads((e.path / "manifest.json").read_text())
    assert m["format"] == exchange.FORMAT and m["version"] == exchange.VERSION
    assert set(m["files"].values()) <= {p.relative_to(e.path).as_posix() for p in e.path.rglob("*") if p.is_file()}
    assert "L_glossy" in m["test_image"]["quantity"] and "Rec.709" in m["test_image"]["colour_space"]
    cam = json.loads((e.path / "camera.json").read_text())
    P, V = np.array(cam["projection"]), np.array(cam["world_to_view"])
    # a GBuffer pixel's surface point projects back to that pixel through the stated matrices
    g = e.gbuffer
    y, x = np.argwhere(g.surface_mask)[len(np.argwhere(g.surface_mask)) // 2]
    p_view = g.view_positions()[y, x]
    p_world = g.camera.view_to_world(p_view)
    clip = P @ (V @ np.append(p_world, 1.0))
    ndc = clip[:3] / clip[3]
    u, v = (ndc[0] + 1) / 2 * g.width, (1 - ndc[1]) / 2 * g.height
    assert abs(u - (x + 0.5)) < 1e-3 and abs(v - (y + 0.5)) < 1e-3 and -1 <= ndc[2] <= 1


def test_record_then_check_passes_and_a_degraded_image_fails(exported, tmp_path):
    d, exports = exported
    t = tmp_path / "gate.toml"
    code, out, err = run_cli(["thresholds", "record", str(d / "baseline"), "--exports", str(d / "exports"),
                              "-o", str(t)])
    assert code == 0, err
    meta, entries = gate.load(t)
    assert len(entries) >= 2 * 2 * 2 and {e["frame"] for e in entries} == {e.frame for e in exports}
    for e in entries:
        assert e["threshold"] >= e["baseline"] and e["threshold"] >= e["noise_floor"]
    code, out, err = run_cli(["check", str(d / "engine"), "--exports", str(d / "exports"), "--thresholds", str(t),
                              "--junit-xml", str(tmp_path / "j.xml")])
    assert code == 0, out + err
    assert out.strip().splitlines()[-1] == f"{len(entries)} passed"
    suite = ET.parse(tmp_path / "j.xml").getroot().find("testsuite")
    assert suite.get("tests") == str(len(entries)) and suite.get("failures") == "0"
    # a worse engine: its reflections 20% too dark on one frame
    worse = tmp_path / "worse"
    worse.mkdir()
    for e in exports:
        r = exchange.read_test_image(d / "engine" / f"{e.frame}.exr", e)
        write_test_exr(worse / f"{e.frame}.exr", r * (0.8 if e is exports[0] else 1.0))
    code, out, err = run_cli(["check", str(worse), "--exports", str(d / "exports"), "--thresholds", str(t),
                              "--junit-xml", str(tmp_path / "j2.xml")])
    assert code == 1, out + err
    last = out.strip().splitlines()[-1]
    n_fail = int(re.fullmatch(r"(\d+) passed, (\d+) failed", last).group(2))
    assert n_fail >= 1 and all(exports[0].frame in line for line in out.splitlines() if "FAILED" in line)
    suite = ET.parse(tmp_path / "j2.xml").getroot().find("testsuite")
    assert suite.get("failures") == str(n_fail)


@pytest.mark.parametrize("kind", ["composite", "black", "direct"])
def test_the_wrong_quantity_is_refused_with_its_reason(exported, tmp_path, kind):
    d, exports = exported
    e = exports[0]
    r = exchange.read_test_image(d / "engine" / f"{e.frame}.exr", e)
    img = {"composite": e.base + r, "black": np.zeros_like(r), "direct": e.base}[kind]
    p = tmp_path / f"{e.frame}.exr"
    write_test_exr(p, img)
    code, out, err = run_cli(["budget", str(p), "--run", str(e.path)])
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert f"refused ({kind})" in err, err          # direct light is named as such (issue 50), not 'composite'
    assert "--accept-implausible" in err
    code, out, err = run_cli(["budget", str(p), "--run", str(e.path), "--accept-implausible"])
    assert code == 0 and "implausible" in err, err
    # the gate refuses it too (exit 2: bad input, not a failed threshold), before scoring anything
    t = tmp_path / "gate.toml"
    assert run_cli(["thresholds", "record", str(d / "baseline" / f"{e.frame}.exr"), "--exports", str(e.path),
                    "-o", str(t)])[0] == 0
    code, out, err = run_cli(["check", str(p), "--exports", str(e.path), "--thresholds", str(t)])
    assert code == 2 and "refused (" in err and len(err.strip().splitlines()) == 1, err


def test_bad_test_images_are_one_line_errors(exported, tmp_path):
    d, exports = exported
    e = exports[0]
    r = exchange.read_test_image(d / "engine" / f"{e.frame}.exr", e)
    import imageio.v3 as iio
    tiff = tmp_path / "tiff.exr"
    iio.imwrite(tiff, r.astype(np.float32), extension=".tif")
    small = tmp_path / "small.exr"
    write_test_exr(small, r[:-1])
    nan = r.copy()
    nan[3, 4, 1] = np.nan
    write_test_exr(tmp_path / "nan.exr", nan)
    write_test_exr(tmp_path / "neg.exr", r - 1.0)
    from ssct_drjit.base.exr import write_exr
    write_exr(tmp_path / "y.exr", {"Y": r[..., 0]})
    (tmp_path / "empty.exr").write_bytes(b"")
    (tmp_path / "text.exr").write_text("R G B\n0 0 0\n")
    cases = {tiff: "a TIFF file, not OpenEXR", small: f"is {e.gbuffer.width}x{e.gbuffer.height}",
             tmp_path / "empty.exr": "empty.exr: an empty file (0 bytes), not OpenEXR",
             tmp_path / "text.exr": "text.exr: not an OpenEXR file (its first bytes",
             tmp_path / "nan.exr": "channel 'G' has 1 NaN/Inf", tmp_path / "neg.exr": "negative pixel",
             tmp_path / "y.exr": "channel 'R' is missing", tmp_path / "none.exr": "no such file"}
    for path, want in cases.items():
        code, out, err = run_cli(["budget", str(path), "--run", str(e.path)])
        assert code == 2 and want in err and len(err.strip().splitlines()) == 1, (path, err)


def test_gate_bad_input_exits_2(exported, tmp_path):
    d, exports = exported
    code, out, err = run_cli(["check", str(d / "engine"), "--exports", str(d / "exports"),
                              "--thresholds", "tests/thresholds.toml"])
    assert code == 2 and "not an ssct-gate thresholds file" in err, err
    (tmp_path / "imgs").mkdir()
    t = tmp_path / "g.toml"
    assert run_cli(["thresholds", "record", str(d / "baseline"), "--exports", str(d / "exports"), "-o", str(t)])[0] == 0
    code, out, err = run_cli(["check", str(tmp_path / "imgs"), "--exports", str(d / "exports"), "--thresholds", str(t)])
    assert code == 2 and "no image for frame(s)" in err, err


def test_gate_margins_are_not_below_the_suites_pooled_spread():
    """gate.POOLED_REL_SD follows tests/thresholds.toml's measured pooled relative sd."""
    from ssct_drjit.ci import thresholds as th
    meta, _ = th.load(ROOT / th.REPO_FILE)
    for m, v in meta["pooled_rel_sd"].items():
        assert gate.POOLED_REL_SD[m.replace("_", "-")] >= v, (m, v)


def test_export_of_a_sweep_configs_frames(tmp_path):
    """`ssct export --config`: every still frame of a sweep config (scene x roughness x res), once."""
    code, out, err = run_cli(["export", "--config", "bench/configs/tiny.toml", "-o", str(tmp_path / "x")])
    assert code == 0, err
    frames = sorted(e.frame for e in exchange.find_exports(tmp_path / "x"))
    assert frames == sorted(f"{s}-a{a}-24x18" for s in ("mirror-wall", "spheres") for a in ("0.05", "0.2"))
    code, out, err = run_cli(["export", "-o", str(tmp_path / "y")])
    assert code == 2 and "give a scene" in err


def test_plausibility_follows_what_the_screen_shows():
    """Black is implausible only where the screen-visible reference R1 carries energy; an image
    far below R1 or far above R0 is implausible; one like R0 is not."""
    from types import SimpleNamespace
    H, W = 8, 8
    glossy = np.zeros((H, W), bool)
    glossy[2:, :] = True
    r0 = np.where(glossy[..., None], 0.5, 0.0) * np.ones((H, W, 3))

    def export(r1_share):
        ref = SimpleNamespace(glossy=glossy, radiance=r0, rung1=lambda: r0 * r1_share)
        return SimpleNamespace(reference=ref, base=np.where(glossy[..., None], 0.0, 1.0) * np.ones((H, W, 3)))
    codes = lambda img, e: [c for c, _ in exchange.plausibility(img, e)]  # noqa: E731
    assert codes(np.zeros_like(r0), export(0.5)) == ["black"]
    assert codes(np.zeros_like(r0), export(0.0)) == []                # all off screen: black is fine
    assert codes(0.9 * r0, export(0.5)) == []
    assert codes(0.01 * r0, export(0.5)) == ["energy"]                 # 0.02x R1
    assert codes(0.01 * r0, export(0.0)) == []
    assert codes(20 * r0, export(0.5)) == ["energy"]


def _gate_file(tmp_path, text, name="t.toml"):
    p = tmp_path / name
    p.write_text(text) if isinstance(text, str) else p.write_bytes(text)
    return p


GOOD_ENTRY = 'frame = "f"\nmetric = "relmse"\nmask = "glossy"\nthreshold = 0.5\nhigher_is_better = false\n'


@pytest.mark.parametrize("text, want", [
    ('meta = 3\n', "'meta' must be a table"),
    ('[meta]\nformat = "ssct-gate"\nversion = 99\n[[threshold]]\n' + GOOD_ENTRY, "meta.version 99, this suite reads up to"),
    ('[meta]\nformat = "ssct-gate"\nversion = "1"\n[[threshold]]\n' + GOOD_ENTRY, "meta.version must be a whole number"),
    ('threshold = 5\n[meta]\nformat = "ssct-gate"\nversion = 1\n', "must be an array of tables"),
    ('[meta]\nformat = "ssct-gate"\nversion = 1\n[[threshold]]\n' + GOOD_ENTRY.replace("0.5", '"abc"'),
     "key 'threshold' must be a number, got 'abc'"),
    ('[meta]\nformat = "ssct-gate"\nversion = 1\n[[threshold]]\n' + GOOD_ENTRY.replace("= false", '= "no"'),
     "key 'higher_is_better' must be true or false, got 'no'"),
    ('[meta]\nformat = "ssct-gate"\nversion = 1\n[[threshold]]\n' + GOOD_ENTRY.replace("0.5", "true"),
     "key 'threshold' must be a number, got True"),
    ('[meta]\nformat = "ssct-gate"\nversion = 1\n[[threshold]]\n' + GOOD_ENTRY.replace("0.5", "nan"),
     "must be finite"),
    (b"\x89PNG\r\n\x1a\n\x00\xff\xfe", "not a text file"),
])
def test_malformed_thresholds_files_exit_2_with_one_line(exported, tmp_path, text, want):
    """Exit 2 (bad input), never 1 (which CI reads as a regression), and no traceback."""
    d, _ = exported
    t = _gate_file(tmp_path, text)
    code, out, err = run_cli(["check", str(d / "engine"), "--exports", str(d / "exports"), "--thresholds", str(t)])
    assert code == 2 and len(err.strip().splitlines()) == 1 and want in err and "Traceback" not in err, err


@pytest.mark.parametrize("manifest, want", [
    ("[]", "must be a JSON object, got list"), ("null", "must be a JSON object, got NoneType"),
    ("3", "must be a JSON object, got int"), ('{"format": "ssct-exchange", "version": true}', "not an ssct-exchange"),
    (None, "key 'res' is [1, 2]"), (b"\xff\xfe\x00", "not JSON"),
])
def test_malformed_manifests_exit_2_with_one_line(exported, tmp_path, manifest, want):
    import shutil
    d, exports = exported
    e = exports[0]
    copy = tmp_path / "exports" / e.frame
    shutil.copytree(e.path, copy)
    m = copy / exchange.MANIFEST
    if manifest is None:
        good = json.loads(m.read_text())
        m.write_text(json.dumps({**good, "res": [1, 2]}))
    else:
        m.write_text(manifest) if isinstance(manifest, str) else m.write_bytes(manifest)
    code, out, err = run_cli(["budget", str(d / "engine" / f"{e.frame}.exr"), "--run", str(copy)])
    assert code == 2 and len(err.strip().splitlines()) == 1 and want in err and "Traceback" not in err, err


def test_an_exr_of_the_wrong_size_is_refused_from_its_header(exported, tmp_path):
    """A 4000x3000 image for a 48x36 frame: refused by the header's size, before its pixels are
    read; a truncated EXR is one line, without OpenEXR's own messages."""
    d, exports = exported
    e = exports[0]
    big = tmp_path / "big.exr"
    write_test_exr(big, np.zeros((3000, 4000, 3), np.float32))
    import OpenEXR
    opened = []
    real = OpenEXR.File

    def spy(*args, **kwargs):
        opened.append(kwargs)
        return real(*args, **kwargs)
    OpenEXR.File = spy
    try:
        with pytest.raises(ssctError(), match=r"4000x3000 \(from its header\), the frame is 48x36"):
            exchange.read_test_image(big, e)
    finally:
        OpenEXR.File = real
    assert opened == [{"header_only": True}], opened     # the pixels were never read
    good = d / "engine" / f"{e.frame}.exr"
    cut = tmp_path / "cut.exr"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    code, out, err = run_cli(["budget", str(cut), "--run", str(e.path)])
    assert code == 2 and err.strip().splitlines() == [err.strip()] and "not a readable OpenEXR file" in err, err
    assert "0 parts" not in err and "Warning" not in err and "Warning" not in out    # OpenEXR warns on stdout too
    # every reader says what a file is (here `ssct metrics`, which docs/own-ssr.md uses), not only the gate's
    (tmp_path / "empty.exr").write_bytes(b"")
    code, out, err = run_cli(["metrics", str(tmp_path / "empty.exr"), str(good), "--metric", "relmse"])
    assert code == 2 and err.strip() == f"ssct: error: {tmp_path / 'empty.exr'}: an empty file (0 bytes), not OpenEXR", err


def ssctError():
    from ssct_drjit.base.errors import SSCTError
    return SSCTError


def test_a_subset_of_a_multi_frame_gate_is_checked_with_frame(exported, tmp_path):
    """Issue 50: one image (or some frames) against a gate of several frames: --frame names them;
    an image in the folder that matches no export is said; '.EXR' counts."""
    d, exports = exported
    t = tmp_path / "gate.toml"
    assert run_cli(["thresholds", "record", str(d / "baseline"), "--exports", str(d / "exports"), "-o", str(t)])[0] == 0
    one = d / "engine" / f"{exports[1].frame}.exr"
    code, out, err = run_cli(["check", str(one), "--exports", str(d / "exports"), "--thresholds", str(t)])
    assert code == 2 and "--frame" in err                    # which frame the one image shows
    code, out, err = run_cli(["check", str(one), "--exports", str(d / "exports"), "--thresholds", str(t),
                              "--frame", exports[1].frame, "-v"])
    assert code == 0, out + err
    assert out.splitlines() and all(exports[1].frame in line for line in out.splitlines()[:-1])
    code, out, err = run_cli(["check", str(one), "--exports", str(d / "exports"), "--thresholds", str(t),
                              "--frame", "no-such-frame"])
    assert code == 2 and "--frame no-such-frame" in err and len(err.strip().splitlines()) == 1
    upper = tmp_path / "upper"
    upper.mkdir()
    for e in exports:
        (upper / f"{e.frame}.EXR").write_bytes((d / "engine" / f"{e.frame}.exr").read_bytes())
    (upper / "stray-frame.exr").write_bytes(one.read_bytes())
    code, out, err = run_cli(["check", str(upper), "--exports", str(d / "exports"), "--thresholds", str(t)])
    assert code == 0, out + err
    assert "stray-frame.exr match no export frame" in err


def test_export_refuses_roughness_with_roughness_values(tmp_path):
    code, out, err = run_cli(["export", "spheres", "--roughness", "0.1", "--roughness-values", "0.05",
                              "--res", "8x6", "-o", str(tmp_path / "x")])
    assert code == 2 and "--roughness and --roughness-values" in err and len(err.strip().splitlines()) == 1


def test_written_exrs_have_the_umasks_mode(tmp_path):
    import os
    from ssct_drjit.base.exr import _umask, write_exr
    p = write_exr(tmp_path / "a.exr", {"R": np.ones((4, 4))})
    assert os.stat(p).st_mode & 0o777 == 0o666 & ~_umask()


def test_camera_json_carries_fov_y_and_intrinsics_that_reproduce_the_projection(exported):
    import math
    d, exports = exported
    cam = json.loads((exports[0].path / "camera.json").read_text())
    P, k = np.array(cam["projection"]), cam["intrinsics"]
    assert math.isclose(P[1][1], 1.0 / math.tan(math.radians(cam["fov_y_deg"]) / 2), rel_tol=1e-9)
    # a view-space point projects to the pixel the intrinsics give
    p = np.array([0.3, -0.2, 2.0, 1.0])
    clip = P @ p
    u = (clip[0] / clip[3] + 1) / 2 * cam["width"]
    v = (1 - clip[1] / clip[3]) / 2 * cam["height"]
    assert math.isclose(u, k["cx"] - k["fx"] * p[0] / p[2], abs_tol=1e-9)
    assert math.isclose(v, k["cy"] - k["fy"] * p[1] / p[2], abs_tol=1e-9)


def test_frame_names_and_keys_tell_frames_apart():
    from ssct_drjit.pipeline import FrameSpec
    own = FrameSpec(scene="room.xml", res=(8, 6))
    assert exchange.frame_id(own) == "room-own-8x6"
    assert exchange.frame_id(FrameSpec(scene="spheres", roughness=0.1, res=(8, 6))) == "spheres-a0.1-8x6"
    a = FrameSpec(scene="spheres", roughness=0.1, res=(8, 6))
    b = FrameSpec(scene="spheres", roughness=0.2, res=(8, 6))
    assert a.key != b.key                                     # the manifest's frame_key


def test_record_over_several_runs_widens_thresholds_by_their_spread(exported, tmp_path):
    """Issue 50: a stochastic implementation's baseline over seeds: the thresholds take its
    spread where it is above the suite's pooled one, and keep the mean as the baseline."""
    d, exports = exported
    runs = []
    for k, scale in enumerate((1.0, 1.25, 0.8)):
        r = tmp_path / f"run{k}"
        r.mkdir()
        for e in exports:
            write_test_exr(r / f"{e.frame}.exr", exchange.read_test_image(d / "engine" / f"{e.frame}.exr", e) * scale)
        runs.append(str(r))
    one, many = tmp_path / "one.toml", tmp_path / "many.toml"
    assert run_cli(["thresholds", "record", runs[0], "--exports", str(d / "exports"), "-o", str(one)])[0] == 0
    code, out, err = run_cli(["thresholds", "record", *runs, "--exports", str(d / "exports"), "-o", str(many)])
    assert code == 0, err
    meta, entries = gate.load(many)
    assert meta["runs"] == 3 and all(e["runs"] == 3 for e in entries)
    by_one = {(t["frame"], t["metric"], t["mask"]): t for t in gate.load(one)[1]}
    wider = 0
    for t in entries:
        assert t["run_rel_sd"] > 0
        if t["run_rel_sd"] > gate.POOLED_REL_SD[t["metric"]]:
            assert t["threshold"] >= t["baseline"] * (1 + gate.SIGMAS * t["run_rel_sd"]) * 0.999
            o = by_one[(t["frame"], t["metric"], t["mask"])]
            wider += (t["threshold"] - t["baseline"]) / t["baseline"] > (o["threshold"] - o["baseline"]) / o["baseline"]
    assert wider > 0


def test_the_standard_set_is_versioned_and_covers_every_content_class():
    from ssct_drjit.scenes import content_class
    from ssct_drjit.scenes.content import CONTENT_CLASSES
    specs = exchange.STANDARD.specs()
    idx = exchange.standard_index(specs)
    assert idx["name"] == "ssct-standard" and idx["version"] >= 1 and idx["res"] == [256, 192]
    assert len({f["frame"] for f in idx["frames"]}) == len(specs)
    classes = [content_class(s.scene) for s in specs]
    assert all(classes.count(c) >= 2 for c in CONTENT_CLASSES)
    assert all(s.reference.target_rel_error == 0.03 and s.res == (256, 192) for s in specs)


def test_export_standard_refuses_a_scene_beside_it(tmp_path):
    code, out, err = run_cli(["export", "spheres", "--standard", "-o", str(tmp_path / "x")])
    assert code == 2 and "--standard" in err and len(err.strip().splitlines()) == 1
