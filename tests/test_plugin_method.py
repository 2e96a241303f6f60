"""A tracing method outside the package (tests/plugins/mirror_hit.py: the mirror ray's hit, its
level-0 colour) runs through `ssct trace`, `ssct run`, a sweep and its report, with no change to
the package: `ssct --methods FILE` (or $SSCT_METHODS) is all it takes."""
import json
from pathlib import Path

import numpy as np
import pytest

import ssct_drjit

mi = ssct_drjit.use_variant()

import cli_helpers  # noqa: E402
from sweep_configs import write_sweep  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = ROOT / "tests" / "plugins" / "mirror_hit.py"


def cli(*argv, env=None):
    r = cli_helpers.run_cli("--methods", str(PLUGIN), *argv, cwd=ROOT, env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return r


@pytest.fixture()
def registered(monkeypatch):
    from ssct_drjit.trace import methods
    monkeypatch.setenv(methods.ENV_VAR, str(PLUGIN))
    return methods.get("mirror-hit")


def test_the_plugin_is_the_built_in_cone_at_zero_angle(registered):
    """Traced in-process, the plug-in equals SSCT with max_cone_angle 0 (its declaration: no
    cone, so level 0 only)."""
    from scene_cache import builtin_gbuffer
    from ssct_drjit.trace import TraceParams, trace
    g = builtin_gbuffer("spheres", 48, 36, 0.1)
    a = trace(g, TraceParams(method="mirror-hit"))
    b = trace(g, TraceParams(max_cone_angle=0.0))
    assert a.levels == 1 and registered.reads_cones is False
    np.testing.assert_allclose(a.reflection, b.reflection, rtol=1e-5, atol=1e-7)
    assert (a.hit == b.hit).all() and a.hit.sum() > 100


def test_unknown_and_broken_plugins_are_one_line_errors(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("NAME = 'bad'\n")
    for spec, want in ((str(bad), "lacks HELP, label, lanes"), (str(tmp_path / "none.py"), "no such file"),
                       ("no_such_module_xyz", "cannot import method module")):
        r = cli_helpers.run_cli("--methods", spec, "methods", cwd=ROOT)
        cli_helpers.assert_one_line_error(r, want)
    r = cli_helpers.run_cli("trace", "x.exr", "--method", "mirror-hit", "-o", str(tmp_path / "o"), cwd=ROOT)
    assert r.returncode == 2 and "unknown method 'mirror-hit'" in r.stderr and "SSCT_METHODS" in r.stderr


def test_the_plugin_runs_through_trace_run_sweep_and_report(tmp_path):
    r = cli("methods")
    assert "mirror-hit" in r.stdout and str(PLUGIN) in r.stdout
    cli("gbuffer", "spheres", "--res", "32x24", "--spp", "4", "--albedo-spp", "8", "-o", str(tmp_path / "g.exr"))
    r = cli("trace", str(tmp_path / "g.exr"), "--method", "mirror-hit", "-o", str(tmp_path / "t"))
    assert "Mirror hit" in r.stdout and (tmp_path / "t" / "reflection.exr").is_file()
    r = cli("run", "spheres", "--res", "32x24", "--spp", "4", "--albedo-spp", "8", "--target-rel-error", "0.2",
            "--spp-max", "256", "--method", "mirror-hit", "-o", str(tmp_path / "run"))
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["params"]["method"] == "mirror-hit" and [r["filter"] for r in summary["runs"]] == ["mip", "gaussian", "gaussian-pyramid"]
    import tomllib
    tiny = tomllib.loads((ROOT / "bench" / "configs" / "tiny.toml").read_text())      # tiny.toml on one scene, both methods
    cfg = write_sweep(tmp_path, filename="plugin.toml", **{**tiny, "name": "plugin", "grid": {**tiny["grid"], "scenes": ["spheres"]},
                                                          "quality": {"method": ["ssct", "mirror-hit"], **tiny["quality"]}})
    cli("sweep", str(cfg), "-o", str(tmp_path / "res"))
    import pandas as pd
    df = pd.read_parquet(tmp_path / "res" / "results.parquet")
    # the plug-in reads no cones: one configuration per roughness (not one per filter); SSCT two
    per = df[(df.metric == "relmse") & (df["mask"] == "glossy")].groupby("method").size().to_dict()
    assert per == {"mirror-hit": 2, "ssct": 4}, per
    cli("report", str(tmp_path / "res"), "-o", str(tmp_path / "rep"))
    page = (tmp_path / "rep" / "index.html").read_text()
    assert "Mirror hit" in page          # its own label, from its declaration
