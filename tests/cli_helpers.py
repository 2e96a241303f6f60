"""Running `ssct` as a user does (a subprocess), and the one-line error contract."""
import subprocess
import sys


def run_cli(*args, cwd, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "ssct_drjit.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def assert_one_line_error(result, match, folder=None):
    """Exit status 2, one line on stderr containing `match`, no traceback, nothing written."""
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0] and "Traceback" not in result.stderr, result.stderr
    if folder is not None:
        assert list(folder.iterdir()) == [], "a failed command left files behind"


TRACE_FILES = ("reflection.exr", "composite.exr", "reflection.png", "composite.png")
REFLECTION_CHANNELS = {"R", "G", "B", "confidence", "hit.u", "hit.v", "steps"}


def assert_wrote_gbuffer(result, folder, name, W, H, layers):
    """`ssct gbuffer ... -o name` in `folder` succeeded, and wrote what its line says: a WxH
    GBuffer of `layers` layer(s), finite where a surface is, with the glossy pixels it counts.
    Returns the GBuffer."""
    import numpy as np
    from ssct_drjit.gbuffer import load_gbuffer
    assert result.returncode == 0, result.stderr
    g = load_gbuffer(folder / name)
    assert (g.width, g.height, g.layers) == (W, H, layers)
    glossy = int(g.glossy_mask.sum())
    assert glossy > 0
    assert f"wrote {name}  ({W}x{H}, {layers} layer(s), {glossy} glossy pixels" in result.stdout, result.stdout
    s = g.surface_mask
    assert not np.isnan(g.depth).any()
    for k in ("normal", "direct", "glossy_albedo", "roughness"):
        assert np.isfinite(g.layer(k)[s]).all(), k
    return g


def assert_wrote_trace(result, folder, out, W, H):
    """`ssct trace ... -o out` in `folder` succeeded, named the files it wrote, and they hold
    finite WxH outputs whose hits are the count it printed. Returns (reflection.exr's
    channels, the trace parameters its header records)."""
    import json
    import numpy as np
    from ssct_drjit.base.exr import read_exr
    assert result.returncode == 0, result.stderr
    assert "wrote " + ", ".join(f"{out}/{f}" for f in TRACE_FILES) in result.stdout, result.stdout
    assert sorted(p.name for p in (folder / out).iterdir()) == sorted(TRACE_FILES)
    ch, header = read_exr(folder / out / "reflection.exr")
    comp, _ = read_exr(folder / out / "composite.exr")
    assert set(ch) == REFLECTION_CHANNELS and set(comp) == {"R", "G", "B"}
    for c in (*ch.values(), *comp.values()):
        assert c.shape == (H, W) and np.isfinite(c).all()
    assert ((ch["confidence"] >= 0) & (ch["confidence"] <= 1)).all()
    hits = int((ch["confidence"] > 0).sum())
    line = result.stdout
    assert f"glossy pixels of {W}x{H} with " in line and f", {hits} with a screen-space hit" in line, line
    return ch, json.loads(header["ssct.trace.params"])
