"""Preflight (issue 28): bad or oversized input fails before any stage with one line naming
what is wrong (exit 2), pages name file scenes without a machine path, and `ssct sweep
--dry-run` states the plan and its cost."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ssct_drjit import SSCTError, use_variant

mi = use_variant()

from ssct_drjit import preflight  # noqa: E402
from ssct_drjit.sweeps import dry_run, load_config  # noqa: E402
from sweep_configs import GRID, write_sweep  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _ssct(*args, cwd=None):
    env = {**os.environ, "CI": ""}          # progress bars on: they must not start
    return subprocess.run([sys.executable, "-m", "ssct_drjit.cli", *args], capture_output=True, text=True,
                          cwd=cwd or ROOT, env=env, timeout=120)


def _one_line_error(r, pattern: str):
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr                # no traceback, no progress bar before it
    assert pattern in lines[0], lines[0]
    return lines[0]


def test_an_oversized_resolution_names_the_limit(tmp_path):
    line = _one_line_error(_ssct("run", "spheres", "--res", "20000x20000", "-o", str(tmp_path / "o")),
                           "--res '20000x20000': 400000000 pixels, more than the 268435456")
    assert "must be >= 1" not in line
    assert not (tmp_path / "o").exists()


def test_a_frame_that_does_not_fit_names_the_stage_and_the_memory(tmp_path):
    line = _one_line_error(_ssct("run", "spheres", "--res", "16000x16000", "-o", str(tmp_path / "o")),
                           "--res 16000x16000: ~")
    assert "GiB for the Gaussian stack, this machine has" in line
    assert not (tmp_path / "o").exists()


def test_an_unknown_scene_fails_before_any_progress_bar(tmp_path):
    _one_line_error(_ssct("run", "nosuchscene", "-o", str(tmp_path / "o")), "unknown scene 'nosuchscene'")
    _one_line_error(_ssct("run", str(tmp_path / "missing.xml"), "-o", str(tmp_path / "o")), "no such scene file")
    assert not (tmp_path / "o").exists()


def test_a_misspelled_sweep_section_is_named(tmp_path):
    cfg = write_sweep(tmp_path, grid=None, gridd=GRID)
    with pytest.raises(SSCTError, match=r"unknown section \[gridd\] \(known: version, name"):
        load_config(cfg)
    _one_line_error(_ssct("sweep", str(cfg), "-o", str(tmp_path / "o")), "unknown section [gridd]")
    assert not (tmp_path / "o").exists()


def test_an_unknown_mask_is_named_not_dropped(tmp_path):
    cfg = write_sweep(tmp_path, masks=["glossy", "glosy"])
    with pytest.raises(SSCTError, match=r"unknown mask 'glosy' \(choose from all, glossy, onscreen, offscreen, discontinuity\)"):
        load_config(cfg)


def test_a_sweep_whose_frame_does_not_fit_is_refused_at_load(tmp_path):
    cfg = write_sweep(tmp_path, grid={"filters": ["gaussian"], "res": ["16000x16000"]})
    with pytest.raises(SSCTError, match=r"\[grid\] res 16000x16000: ~\d+ GiB for the Gaussian stack"):
        load_config(cfg)


def test_memory_estimate_orders_the_pre_filters_and_counts_layers():
    est = preflight.memory_estimate((512, 384), ("mip", "gaussian", "gaussian-pyramid"))
    assert est["prefilter mip"] < est["prefilter gaussian-pyramid"] < est["prefilter gaussian"]
    two = preflight.memory_estimate((512, 384), ("mip",), layers=2)
    assert two["gbuffer"] > est["gbuffer"] and two["prefilter mip"] == 2 * est["prefilter mip"]
    with pytest.raises(SSCTError, match="^--res 512x384: ~1.3 GiB for a reference batch, this machine has 0.0 GiB$"):
        preflight.check_memory((512, 384), available=1)


def test_pages_name_a_file_scene_without_a_machine_path(tmp_path, monkeypatch):
    scene = tmp_path / "sub" / "room.xml"
    monkeypatch.chdir(tmp_path)
    assert preflight.scene_label(str(scene)) == os.path.join("sub", "room.xml")
    monkeypatch.chdir(ROOT)
    assert preflight.scene_label(str(scene)) == "room.xml"
    assert preflight.scene_label("spheres") == "spheres"


@pytest.mark.slow       # a dry run's calibration frame (68 s): `make test-all` (CI) runs it
def test_dry_run_states_the_plan_and_writes_nothing(tmp_path):
    """tiny.toml: the plan, cached references and a finite estimate from the calibration frames,
    nothing in the results folder; after the run, nothing left to run. (How long the dry runs
    take and how close the estimate comes: bench/dry_run.py, not a timed assert.)"""
    from ssct_drjit.sweeps import run_sweep
    sweep = load_config(ROOT / "bench" / "configs" / "tiny.toml")
    text = dry_run(sweep, tmp_path / "out", cache_dir=tmp_path / "calibration")
    assert not (tmp_path / "out").exists()            # a dry run writes nothing to the results folder
    assert text.splitlines()[0] == f"sweep tiny: 8 configurations, 0 done in {tmp_path / 'out'}, 8 to run on 4 frames"
    assert "references: 0 of 4 cached" in text and "memory: ~" in text
    est = text.split("total ")[1].split(" in this process")[0]
    assert float(est.split()[0]) > 0 and est.split()[1] in ("s", "min", "h")
    assert "rates from 1 calibration frame" in text      # tiny's 24x18 is below both calibration sizes
    run_sweep(sweep, tmp_path / "out", cache_dir=tmp_path / "cache", progress=False)
    again = dry_run(sweep, tmp_path / "out", cache_dir=tmp_path / "cache")
    assert again.splitlines()[0].endswith("8 done in " + str(tmp_path / "out") + ", 0 to run on 0 frames")


@pytest.mark.slow       # a sweep and a dry run (10 s): `make test-all` (CI) runs it
def test_dry_run_of_a_resumed_sweep_takes_the_rates_of_its_rows(tmp_path):
    from ssct_drjit.sweeps import run_sweep
    sweep = load_config(ROOT / "bench" / "configs" / "tiny.toml")
    run_sweep(sweep, tmp_path / "out", cache_dir=tmp_path / "cache", progress=False, limit=4)
    text = dry_run(sweep, tmp_path / "out", cache_dir=tmp_path / "cache", calibrate=False)
    assert "4 done" in text and "4 to run" in text
    assert "rates from 4 earlier rows" in text and "lower bound" not in text


def test_dry_run_from_the_cli_prints_without_running(tmp_path):
    r = _ssct("sweep", "bench/configs/filters.toml", "-o", str(tmp_path / "o"), "--dry-run", "--no-calibrate")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("sweep filters: 400 configurations, 0 done")
    assert "references:" in r.stdout and not (tmp_path / "o").exists()


@pytest.mark.slow
def test_the_run_page_names_a_file_scene_by_its_relative_path(tmp_path):
    """`ssct run box.xml` in the scene's folder: the page and summary.json say box.xml, and no
    page names the folder (a path of this machine)."""
    from test_layers import BOX_MIRROR_XML
    glossy = BOX_MIRROR_XML.replace('<bsdf type="conductor"><string name="material" value="none"/></bsdf>',
                                    '<bsdf type="roughconductor"><string name="material" value="none"/>'
                                    '<float name="alpha" value="0.1"/></bsdf>')
    (tmp_path / "box.xml").write_text(glossy)
    r = _ssct("run", "box.xml", "--res", "32x24", "--spp-max", "256", "--target-rel-error", "0.2", "-o", "out",
              "--cache-dir", str(tmp_path / "cache"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["scene"] == "box.xml"
    page = (tmp_path / "out" / "index.html").read_text()
    assert "box.xml" in page and str(tmp_path) not in page
