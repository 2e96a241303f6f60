"""Camera paths in sweeps (issue 27): a [path] section makes every configuration a path whose
rows hold the still metrics over its frames and the temporal ones, its video and curves are
written beside the row file before it, a killed path sweep resumes without loss, Dask gives the
same rows, and the report shows the videos and the temporal answer."""
import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from ssct_drjit import SSCTError
from ssct_drjit.sweeps import run_sweep
from ssct_drjit.sweeps import Config, load_config
from sweep_configs import write_sweep

ROOT = Path(__file__).resolve().parents[1]
PATH_TINY = ROOT / "bench" / "configs" / "path-tiny.toml"
TEMPORAL = ("temporal-relmse", "temporal-flip", "flicker")


def test_a_path_section_makes_paths_and_leaves_frame_ids_alone():
    sweep = load_config(PATH_TINY)
    assert len(sweep.configs) == 2
    assert all(dict(c.path) == {"motion": "drift", "frames": 4, "step_px": 0.5, "floor": "seeds"} for c in sweep.configs)
    assert len({c.group for c in sweep.configs}) == 1
    # a frame configuration's id is the one it had before paths existed (rows of committed sweeps stay valid)
    c = Config("spheres", 0.1, (64, 48), "mip", "ggx-energy", (("max_steps", 100),))
    import hashlib
    old = json.dumps(["spheres", 0.1, [64, 48], "mip", "ggx-energy", [["max_steps", 100]]], sort_keys=True)
    assert c.config_id == hashlib.sha256(old.encode()).hexdigest()[:16]
    assert Config(*c.__dict__.values()).config_id != sweep.configs[0].config_id


@pytest.mark.parametrize("section, match", [
    ({"motion": "wobble"}, r"\[path\] motion: unknown motion 'wobble'"),
    ({"frames": 1}, r"\[path\] frames: must be an integer"),
    ({"speed": 2}, r"unknown \[path\] key 'speed'"),
    ({"floor": "guess"}, r"\[path\] floor: unknown floor 'guess'"),
])
def test_bad_path_sections_are_named(tmp_path, section, match):
    with pytest.raises(SSCTError, match=match):
        load_config(write_sweep(tmp_path, path=section))


def _check_rows(df, sweep):
    expected = {(c.config_id, m, k) for c in sweep.configs for m in (*sweep.metrics, *TEMPORAL) for k in sweep.masks}
    assert len(df) == len(expected) and set(zip(df.config_id, df.metric, df["mask"])) == expected
    assert (df.path_motion == "drift").all() and (df.path_frames == 4).all() and (df.path_floor == "seeds").all()
    still = df[df.metric.isin(sweep.metrics)]
    assert (still.value_max >= still.value_p95).all() and (still.value_p95 >= still.value - 1e-12).all()
    t = df[df.metric == "temporal-relmse"]
    assert (t.noise_floor > 0).all() and (t.value > t.noise_floor).all()      # SSCT's change is no reference's
    assert (t.value_second_ref > t.noise_floor).all() and (t.value_second_ref < 3 * t.value).all()
    assert (df.gbuffer_s > 0).all()      # each run charged its path to its first configuration: here both ran apart


@pytest.mark.slow       # reference renders / Dask infrastructure: `make test-all` (CI) runs it
def test_a_path_sweep_resumes_and_writes_its_videos(tmp_path, mi):
    sweep = load_config(PATH_TINY)
    out = tmp_path / "out"
    run_sweep(sweep, out, cache_dir=tmp_path / "cache", progress=False, limit=1)
    first = {p.stem for p in (out / "rows").glob("*.json")}
    assert len(first) == 1 and {p.name for p in (out / "paths").iterdir()} == {f"{c}.{e}" for c in first for e in ("webp", "json")}
    run_sweep(sweep, out, cache_dir=tmp_path / "cache", progress=False)
    df = pd.read_parquet(out / "results.parquet")
    _check_rows(df, sweep)
    from PIL import Image
    for c in sweep.configs:
        with Image.open(out / "paths" / f"{c.config_id}.webp") as im:    # SSCT and the reference; error map below
            assert im.n_frames == 3 and im.size == (48 * 2, 36 * 2)
        curves = json.loads((out / "paths" / f"{c.config_id}.json").read_text())["series"]
        assert len(curves["glossy"]["relmse"]) == 4 and len(curves["glossy"]["temporal-relmse"]) == 4
    from ssct_drjit.report import sweep_report
    page = sweep_report(out, tmp_path / "rep").read_text()
    assert page.count('<img src="paths/') == 2 and "Temporal stability on camera paths" in page
    assert str(tmp_path) not in page
    readme = (tmp_path / "rep" / "README.md").read_text()
    assert "| mirror-wall | 0.1 | drift |" in readme and "Gaussian / MIP" in readme
    assert all((tmp_path / "rep" / "paths" / f"{c.config_id}.webp").is_file() for c in sweep.configs)
    # the report regenerates from its own folder (committed: no rows, no results/paths)
    sweep_report(tmp_path / "rep", tmp_path / "rep")
    assert (tmp_path / "rep" / "index.html").read_text().count('<img src="paths/') == 2
    # without videos: the curves and tables stay, the videos go from the report's folder too
    page = sweep_report(out, tmp_path / "rep", videos="none").read_text()
    assert '<img src="paths/' not in page and not list((tmp_path / "rep" / "paths").glob("*.webp"))
    assert "curves-mirror-wall" in page and "| mirror-wall | 0.1 | drift |" in (tmp_path / "rep" / "README.md").read_text()


@pytest.mark.slow       # reference renders / Dask infrastructure: `make test-all` (CI) runs it
def test_a_path_sweep_on_dask_gives_the_same_rows(tmp_path, mi):
    from test_sweep import _same_rows
    sweep = load_config(PATH_TINY)
    run_sweep(sweep, tmp_path / "local", cache_dir=tmp_path / "cache", progress=False)
    cmd = [sys.executable, "-m", "ssct_drjit.cli", "sweep", str(PATH_TINY), "-o", str(tmp_path / "dask"),
           "--workers", "1", "--cache-dir", str(tmp_path / "cache-dask")]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env={**__import__("os").environ, "CI": "1"})
    assert r.returncode == 0, r.stderr
    _same_rows(pd.read_parquet(tmp_path / "local" / "results.parquet"), pd.read_parquet(tmp_path / "dask" / "results.parquet"))
    assert sorted(p.name for p in (tmp_path / "dask" / "paths").iterdir()) == \
        sorted(p.name for p in (tmp_path / "local" / "paths").iterdir())


def test_a_path_sweeps_dry_run_counts_its_frames(tmp_path):
    from ssct_drjit.sweeps import dry_run
    text = dry_run(load_config(PATH_TINY), tmp_path / "none", calibrate=False)
    assert "2 to run on 1 paths (4 frames)" in text and "of 8 cached" in text


def test_a_path_that_cannot_fit_is_refused_before_it_runs(tmp_path):
    p = write_sweep(tmp_path, grid={"res": ["2048x1536"]}, path={"frames": 1000})
    with pytest.raises(SSCTError, match=r"res 2048x1536 with \[path\] frames: ~\d+ GiB for .* a camera path's other frames"):
        load_config(p)
    from cli_helpers import assert_one_line_error, run_cli
    r = run_cli("path", "spheres", "--res", "2048x1536", "--frames", "1000", "-o", "p", cwd=tmp_path)
    assert_one_line_error(r, "a camera path's other frames")
    assert not (tmp_path / "p").exists()


def _row_file(rows_dir, name, **row):
    rows_dir.mkdir(parents=True, exist_ok=True)
    (rows_dir / f"{name}.json").write_text(json.dumps([{"width": 10, "height": 10, **row}]))


def test_dry_run_rates_from_path_rows_are_per_frame(tmp_path):
    """A path row holds its frames' sums: its rates are per frame (references: per reference
    rendered, two a frame with floor 'seeds'), as a still frame's row gives them; a path whose
    references came partly from the cache does not set the reference rate; rows of another
    config in the folder (a staged sweep's) give the rates too."""
    from ssct_drjit.sweeps.estimate import _row_rates, dry_run
    rows = tmp_path / "out" / "rows"
    path = {"path_frames": 4, "path_floor": "seeds", "config_s": 40.0, "gbuffer_s": 8.0,
            "reference_s": 16.0, "reference_cached": False, "path_references_cached": 0}
    _row_file(rows, "a", **path)
    _row_file(rows, "b", **{**path, "reference_s": 1.0, "path_references_cached": 3})
    rates = _row_rates(tmp_path / "out")
    assert rates["score"] == (0.0, pytest.approx(0.1)) and rates["gbuffer"] == (0.0, pytest.approx(0.02))
    assert rates["reference"] == (0.0, pytest.approx(0.02))     # 16 s / 8 references / 100 px; "b" left out
    (rows / "b.json").unlink()
    _row_file(rows, "c", config_s=10.0, gbuffer_s=2.0, reference_s=2.0, reference_cached=False)
    assert _row_rates(tmp_path / "out")["score"] == (0.0, pytest.approx(0.1))
    text = dry_run(load_config(PATH_TINY), tmp_path / "out", calibrate=False)
    assert "0 done" in text and "rates from 2 earlier rows" in text


@pytest.mark.slow       # a path's references (28 s): `make test-all` (CI) runs it
def test_a_path_sweeps_calibration_scores_a_short_path_without_the_budget(tmp_path, monkeypatch):
    """With no earlier rows a path sweep calibrates on short paths of its motion, scored as its
    rows are (a still frame's error budget is no part of a path's task), and writes nothing."""
    from ssct_drjit import sweeps
    from ssct_drjit.sweeps import score
    calls = []
    real = score.score_path_config
    monkeypatch.setattr(score, "budget_columns", lambda *a, **k: pytest.fail("a path ran the budget"))
    monkeypatch.setattr(score, "score_path_config", lambda p, *a, **k: calls.append(len(p.frames)) or real(p, *a, **k))
    text = sweeps.dry_run(load_config(PATH_TINY), tmp_path / "none", cache_dir=tmp_path / "cache")
    assert calls == [sweeps.CALIBRATION_PATH_FRAMES] * 2 and "rates from 2 calibration frames" in text
    est = text.split("total ")[1].split(" in this process")[0]
    assert float(est.split()[0]) > 0 and not (tmp_path / "none").exists()
