"""Sweeps: config validation, shared GBuffers/references, and a killed sweep resumes exactly."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ssct_drjit import SSCTError
from ssct_drjit.trace import TraceParams
from ssct_drjit.sweeps import run_sweep
from ssct_drjit.sweeps import load_config
from sweep_configs import write_sweep

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "bench" / "configs" / "tiny.toml"


def test_shipped_configs_parse():
    tiny = load_config(TINY)
    assert len(tiny.configs) == 8 and len({c.config_id for c in tiny.configs}) == 8


def test_filters_config_parses():
    """bench/configs/filters.toml needs nothing outside the repo (Veach's plates are built in)."""
    full = load_config(ROOT / "bench" / "configs" / "filters.toml")
    scenes = {Path(c.scene).name for c in full.configs}
    assert {"spheres", "cbox-glossy", "corridor", "mirror-wall", "occluders", "look-down",
            "roughness-map", "veach-plates"} <= scenes
    assert {c.filter for c in full.configs} == {"mip", "gaussian"}
    # a scene without roughness keys runs once, at its own roughness, not once per grid value
    rmap = [c for c in full.configs if c.scene == "roughness-map"]
    assert rmap and {c.roughness for c in rmap} == {None}
    assert len(rmap) == len({(c.filter, c.cone_mapping, c.quality) for c in rmap})
    assert {dict(c.quality)["march"] for c in full.configs} == {"seed", "hiz"}     # the march axis as spelt
    assert {TraceParams(**dict(c.quality)).march for c in full.configs} == {"growing", "hiz"}   # and as read


def test_layers_config_gives_every_frame_two_layers(tmp_path):
    """bench/configs/layers.toml: layers and depth_filter are [quality] axes (row columns); every
    frame has its second layer, so 1- and 2-layer configurations share frame, reference and
    masks; without a [gbuffer] layers key a sweep with a 2-layer configuration adds it too."""
    from ssct_drjit.sweeps import frame_spec
    sw = load_config(ROOT / "bench" / "configs" / "layers.toml")
    assert {(dict(c.quality)["layers"], dict(c.quality)["depth_filter"]) for c in sw.configs} == {
        (1, "plain"), (1, "edge"), (2, "plain"), (2, "edge")}
    assert {frame_spec(sw, c).gbuffer.layers for c in sw.configs} == {2}
    sw = load_config(write_sweep(tmp_path, quality={"layers": [1, 2]}))
    specs = {frame_spec(sw, c) for c in sw.configs}
    assert len(specs) == 1 and specs.pop().gbuffer.layers == 2
    p = write_sweep(tmp_path)
    assert frame_spec(load_config(p), load_config(p).configs[0]).gbuffer.layers == 1


@pytest.mark.parametrize("config,match", [
    (dict(version=2), "'version' must be 1"),
    (dict(grid={"scenes": ["nope"]}), "scene 'nope'"),
    (dict(grid={"filters": ["box"]}), "unknown filter 'box'"),
    (dict(quality={"growth": 0.5}), "growth"),
    (dict(reference={"spp": 4}), "unknown \\[reference\\] key 'spp'"),
    ("version = 1\n[grid\n", "not valid TOML"),         # TOML that does not parse: no builder writes it
    (dict(grid={"roughnes": [0.1]}), "unknown \\[grid\\] key 'roughnes'"),
    (dict(quality={"march": "linear"}), "march"),
    (dict(grid={"roughness": [1.5]}), r"roughness \(or 'scene'\): must lie in"),
    (dict(quality={"layers": 3}), "layers: must be 1 or 2"),
    (dict(quality={"depth_filter": "bilateral"}), "depth_filter"),
    (dict(gbuffer={"layers": 3}), "layers must be 1 or 2"),
])
def test_bad_configs(tmp_path, config, match):
    """`config`: the builder's keywords (tests/sweep_configs.py), or the text itself."""
    p = tmp_path / "s.toml"
    if isinstance(config, str):
        p.write_text(config)
    else:
        write_sweep(tmp_path, **config)
    with pytest.raises(SSCTError, match=match):
        load_config(p)


def _key(df):
    return list(zip(df.config_id, df.metric, df["mask"]))


@pytest.mark.slow       # reference renders / Dask infrastructure: `make test-all` (CI) runs it
def test_killed_sweep_resumes_without_loss_or_duplicates(tmp_path):
    out = tmp_path / "results"
    env = {**os.environ, "SSCT_CACHE_DIR": str(tmp_path / "cache"), "CI": "1"}
    cmd = [sys.executable, "-m", "ssct_drjit.cli", "sweep", str(TINY), "-o", str(out)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    rows = out / "rows"
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if rows.is_dir() and len(list(rows.glob("*.json"))) >= 2:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "sweep finished before it could be killed: " + proc.stderr.read().decode()
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    partial = len(list(rows.glob("*.json")))
    assert 2 <= partial < 8
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert f"{partial} already done" in r.stdout
    df = pd.read_parquet(out / "results.parquet")
    sweep = load_config(TINY)
    expected = {(c.config_id, m, k) for c in sweep.configs for m in sweep.metrics for k in sweep.masks}
    assert len(df) == len(expected) and set(_key(df)) == expected        # no loss, no duplicate
    assert df.value.notna().any() and (df.reference_spp > 0).all()
    csv = pd.read_csv(out / "results.csv")
    assert len(csv) == len(df)
    # a third run computes nothing
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert "8 already done" in r.stdout


@pytest.mark.slow       # reference renders / Dask infrastructure: `make test-all` (CI) runs it
def test_groups_share_gbuffer_and_reference(tmp_path, mi):
    sweep = load_config(TINY)
    sweep.configs = [c for c in sweep.configs if c.scene == "mirror-wall" and c.roughness == 0.05]
    run_sweep(sweep, tmp_path / "r", cache_dir=tmp_path / "cache", progress=False)
    df = pd.read_parquet(tmp_path / "r" / "results.parquet")
    per_config = df.groupby("config_id").first()
    assert len(per_config) == 2
    # the GBuffer and reference are made (and charged) once for the group
    assert (per_config.gbuffer_s > 0).sum() == 1 and (per_config.reference_s > 0).sum() == 1
    assert len(list((tmp_path / "cache").rglob("reference.exr"))) == 1


def test_rows_carry_the_error_budget(tmp_path, mi):
    """Every row of a budget mask carries the parts (budget.py) and they add up to the total;
    R2 is made once per frame, so both filters' rows share its screen and march parts."""
    sweep = load_config(TINY)
    sweep.configs = [c for c in sweep.configs if c.scene == "mirror-wall" and c.roughness == 0.05]
    run_sweep(sweep, tmp_path / "r", progress=False)
    df = pd.read_parquet(tmp_path / "r" / "results.parquet")
    g = df[df["mask"] == "glossy"]
    assert len(g) and g["budget_exact_rays"].min() >= 64
    for form in ("relmse", "energy"):
        parts = sum(g[f"budget_{p}_{form}"] for p in ("screen", "march", "cone", "fade"))
        assert np.allclose(parts, g[f"budget_total_{form}"], rtol=1e-9, atol=1e-12)
    rel = g[g.metric == "relmse"]
    assert np.allclose(rel["budget_total_relmse"], rel["value"], rtol=1e-9)
    assert rel["budget_march_relmse"].nunique() == 1 and rel["budget_screen_relmse"].nunique() == 1
    # R3's distance to R2, beside the part (a difference of totals that can go negative)
    assert (g["budget_cone_vs_exact_relmse"] > 0).all()
    assert not np.allclose(g["budget_cone_vs_exact_relmse"], g["budget_cone_relmse"])
    from ssct_drjit.report import sweep_report
    sweep_report(tmp_path / "r", tmp_path / "rep")
    readme = (tmp_path / "rep" / "README.md").read_text()
    assert "Where the error comes from" in readme and "on the cone part" in readme
    assert (tmp_path / "rep" / "plots" / "budget_ratio.png").is_file()


@pytest.mark.slow       # reference renders / Dask infrastructure: `make test-all` (CI) runs it
def test_report_from_a_sweep(tmp_path, mi):
    import subprocess
    sweep = load_config(TINY)
    sweep.configs = [c for c in sweep.configs if c.scene == "mirror-wall"]
    run_sweep(sweep, tmp_path / "r", cache_dir=tmp_path / "cache", progress=False)
    r = subprocess.run([sys.executable, "-m", "ssct_drjit.cli", "report", str(tmp_path / "r"),
                        "-o", str(tmp_path / "rep")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    page = (tmp_path / "rep" / "index.html").read_text()
    assert "mirror-wall" in page and "lower is better" in page
    plots = sorted(p.name for p in (tmp_path / "rep" / "plots").iterdir())
    assert plots == ["budget_ratio.png", "mirror-wall-flip-hdr.png", "mirror-wall-relmse.png"]
    for p in plots:
        assert f'plots/{p}' in page
    missing = subprocess.run([sys.executable, "-m", "ssct_drjit.cli", "report", str(tmp_path / "nope"),
                              "-o", str(tmp_path / "rep2")], capture_output=True, text=True)
    assert missing.returncode == 2 and "no results table" in missing.stderr


def test_report_keeps_swept_keys_apart(tmp_path):
    """A key swept over two values (march) gets its own table column and plot line; a scene
    without an alpha axis (roughness-map) gets its own bar plot. Nothing is averaged away."""
    import pandas as pd
    from ssct_drjit.report import summary_table, swept_keys, sweep_report
    rows = []
    for scene, alphas in (("spheres", [0.05, 0.2]), ("roughness-map", [float("nan")])):
        for a in alphas:
            for march, v in (("seed", 0.1), ("hiz", 0.3)):
                for flt in ("mip", "gaussian"):
                    rows.append({"sweep": "t", "scene": scene, "roughness": a, "filter": flt,
                                 "cone_mapping": "ggx-energy", "march": march, "max_steps": 100,
                                 "metric": "relmse", "mask": "glossy", "value": v + (flt == "mip") * 0.01,
                                 "noise_floor": 0.001, "below_noise": False})
    df = pd.DataFrame(rows)
    df["config_id"] = df.scene + df["filter"] + df.march + df.roughness.astype(str)
    assert swept_keys(df) == ["march"]                 # max_steps has one value: not a facet
    table = summary_table(df, metrics=("relmse",))
    assert "<th>march</th>" in table and table.count("<tr>") == 1 + 4
    (tmp_path / "res").mkdir()
    df.to_parquet(tmp_path / "res" / "results.parquet")
    sweep_report(tmp_path / "res", tmp_path / "out", metrics=("relmse",))
    assert (tmp_path / "out" / "plots" / "roughness-map-relmse.png").is_file()
    assert (tmp_path / "out" / "plots" / "spheres-relmse.png").is_file()


def test_the_summary_leaves_out_rows_on_unconverged_references():
    """The Summary's means leave out a frame whose reference missed its target and count it."""
    import pandas as pd
    from ssct_drjit.report import summary_table
    rows = [{"scene": "spheres", "roughness": a, "filter": flt, "cone_mapping": "ggx-energy",
             "metric": "relmse", "mask": "glossy", "value": v, "reference_converged": a != 0.5,
             "config_id": f"{flt}{a}"}
            for a, vals in ((0.1, (0.2, 0.1)), (0.5, (50.0, 90.0))) for flt, v in zip(("mip", "gaussian"), vals)]
    table = summary_table(pd.DataFrame(rows), metrics=("relmse",))
    assert "<td>mip</td><td>ggx-energy</td><td>0.2</td>" in table, table
    assert "<td>gaussian</td><td>ggx-energy</td><td><b>0.1</b></td>" in table, table
    assert "missed its target, left out: 2<" in table, table
    every = summary_table(pd.DataFrame(rows).assign(reference_converged=False), metrics=("relmse",))
    assert "every one of 4 rows" in every, every


def test_a_report_of_a_resumed_sweep_names_every_code_version(tmp_path):
    """Rows of a sweep resumed under newer code: the README's rows line and the page name every
    code version, not the first row's."""
    import pandas as pd
    from ssct_drjit.report import sweep_report
    df = pd.read_csv(ROOT / "tests" / "data" / "report_rows.csv")
    df.loc[df.scene == "occluders", "code_version"] = "0.1.0+abc1234"
    (tmp_path / "res").mkdir()
    df.to_csv(tmp_path / "res" / "results.csv", index=False)
    sweep_report(tmp_path / "res", tmp_path / "out", plots=False)
    md = (tmp_path / "out" / "README.md").read_text()
    assert "rows at 128x96; code 0.1.0+65e870f-dirty, 0.1.0+abc1234. " in md, md[:600]
    assert "code 0.1.0+65e870f-dirty, 0.1.0+abc1234" in (tmp_path / "out" / "index.html").read_text()


def test_report_regenerates_from_a_committed_results_table(tmp_path):
    """A small real results table (tests/data/report_rows.csv: 3 scenes, 2 marches) gives the
    full report: README.md with per-roughness and per-scene tables per march and noise-floor
    verdicts, results.csv, plots and the page."""
    import shutil
    from ssct_drjit.report import sweep_report
    src = tmp_path / "res"
    src.mkdir()
    shutil.copy(ROOT / "tests" / "data" / "report_rows.csv", src / "results.csv")
    sweep_report(src, tmp_path / "out")
    md = (tmp_path / "out" / "README.md").read_text()
    assert "### march = hiz" in md and "### march = growing" in md     # the rows spell it "seed"
    assert "| alpha | mask | MIP | Gaussian |" in md and "| scene | alpha | mask |" in md
    # every per-scene row ends in a verdict; mirror-wall's filters differ by more than the noise
    scene_rows = [ln for ln in md.splitlines() if ln.startswith(("| mirror-wall", "| occluders", "| roughness-map"))]
    assert scene_rows and all(ln.rstrip(" |").rsplit("| ", 1)[-1] in ("MIP", "Gaussian", "within the noise")
                              for ln in scene_rows), scene_rows
    assert {"MIP", "Gaussian"} & {ln.rstrip(" |").rsplit("| ", 1)[-1] for ln in scene_rows}
    for name in ("index.html", "results.csv", "plots/mirror-wall-relmse.png", "plots/roughness-map-relmse.png"):
        assert (tmp_path / "out" / name).is_file(), name


# --------------------------------------------------------------------------- Dask


TIMING_COLUMNS = {"reference_cached", "prefilter_shared", "code_version", "load_1m"}   # load_1m: the machine's, when scored


def _same_rows(a: pd.DataFrame, b: pd.DataFrame) -> None:
    """Every non-timing column equal, metric values bitwise (NaN == NaN)."""
    key = ["config_id", "metric", "mask"]
    a = a.sort_values(key).reset_index(drop=True)
    b = b.sort_values(key).reset_index(drop=True)
    assert list(a[key].itertuples(index=False)) == list(b[key].itertuples(index=False))
    cols = [c for c in a.columns if not c.endswith("_s") and c not in TIMING_COLUMNS]
    assert "value" in cols and "noise_floor" in cols and "hit_pixels" in cols
    for c in cols:
        x, y = a[c], b[c]
        same = (x == y) | (x.isna() & y.isna())
        assert same.all(), f"column {c} differs: {x[~same].head(3).tolist()} vs {y[~same].head(3).tolist()}"
    # bitwise, not just ==: the float64 bit patterns of every metric value
    assert a["value"].to_numpy().tobytes() == b["value"].to_numpy().tobytes()


def _dask_env(tmp_path, cache):
    return {**os.environ, "SSCT_CACHE_DIR": str(tmp_path / cache), "CI": "1"}


@pytest.mark.slow       # reference renders / Dask infrastructure: `make test-all` (CI) runs it
def test_dask_sweep_gives_the_same_rows_as_in_process(tmp_path, mi):
    """tiny.toml in this process and on a LocalCluster of 2 workers, each with its own empty
    reference cache (so the workers render GBuffers and references themselves)."""
    run_sweep(load_config(TINY), tmp_path / "local", cache_dir=tmp_path / "cache-local", progress=False)
    cmd = [sys.executable, "-m", "ssct_drjit.cli", "sweep", str(TINY), "-o", str(tmp_path / "dask"),
           "--workers", "2"]
    r = subprocess.run(cmd, env=_dask_env(tmp_path, "cache-dask"), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "on 2 local Dask workers" in r.stdout and "8/8 configurations done" in r.stdout
    assert "ssct: Dask: 0 task errors, 0 re-runs, 0 memory pauses, 0 workers lost, 0 stalls" in r.stderr, r.stderr
    local = pd.read_parquet(tmp_path / "local" / "results.parquet")
    dask = pd.read_parquet(tmp_path / "dask" / "results.parquet")
    assert len(local) == 8 * 3 * 3 and not local.reference_cached.any() and not dask.reference_cached.any()
    _same_rows(local, dask)
    # the frame's GBuffer and reference times are charged once per group on Dask too
    per_config = dask.groupby("config_id").first()
    assert (per_config.reference_s > 0).sum() == 4


def _workers_of(pid):
    """The sweep's Dask worker processes (children that have exited meanwhile are left out:
    a zombie or vanished child has no command line to read)."""
    import psutil
    try:
        kids = psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []
    workers = []
    for k in kids:
        try:
            cmd = " ".join(k.cmdline())
        except (psutil.NoSuchProcess, psutil.ZombieProcess, psutil.AccessDenied):
            continue
        if "spawn_main" in cmd and "resource_tracker" not in cmd:
            workers.append(k)
    return workers


def _start_and_wait(tmp_path, cmd, env, rows_wanted=1):
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    rows = tmp_path / "out" / "rows"
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if rows.is_dir() and len(list(rows.glob("*.json"))) >= rows_wanted:
            break
        time.sleep(0.02)
    assert proc.poll() is None, "sweep ended before the fault: " + proc.stderr.read().decode()
    return proc, rows


@pytest.mark.slow       # reference renders / Dask infrastructure: `make test-all` (CI) runs it
def test_a_killed_worker_costs_no_row(tmp_path):
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "ssct_drjit.cli", "sweep", str(TINY), "-o", str(out), "--workers", "2"]
    proc, rows = _start_and_wait(tmp_path, cmd, _dask_env(tmp_path, "cache"))
    workers = _workers_of(proc.pid)
    assert len(workers) == 2, [w.cmdline() for w in workers]
    before = len(list(rows.glob("*.json")))
    workers[0].kill()                                   # SIGKILL by PID, mid-sweep
    assert before < 8
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr.decode()
    assert "left the cluster" in stderr.decode() and "1 workers lost" in stderr.decode(), stderr.decode()
    df = pd.read_parquet(out / "results.parquet")
    sweep = load_config(TINY)
    expected = {(c.config_id, m, k) for c in sweep.configs for m in sweep.metrics for k in sweep.masks}
    assert len(df) == len(expected) and set(_key(df)) == expected        # every row, none twice


@pytest.mark.slow       # reference renders / Dask infrastructure: `make test-all` (CI) runs it
def test_interrupted_dask_sweep_resumes(tmp_path):
    """Ctrl-C once the cluster's workers are up (tasks running): exit 130, no half-written row
    file, and the same command resumes with exactly the missing configurations."""
    out = tmp_path / "out"
    env = _dask_env(tmp_path, "cache")
    cmd = [sys.executable, "-m", "ssct_drjit.cli", "sweep", str(TINY), "-o", str(out), "--workers", "2"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None and not _workers_of(proc.pid):
        time.sleep(0.02)
    assert proc.poll() is None, "sweep ended before the workers were up: " + proc.stderr.read().decode()
    proc.send_signal(signal.SIGINT)                     # Ctrl-C
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "interrupted" in stderr.decode(), stderr.decode()
    assert "Traceback" not in stderr.decode(), stderr.decode()
    rows = out / "rows"
    partial = len(list(rows.glob("*.json")))
    assert partial < 8 and not list(rows.glob(".*tmp*"))          # no half-written row file
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert f"{partial} already done" in r.stdout
    df = pd.read_parquet(out / "results.parquet")
    assert len(df) == 8 * 3 * 3 and not df.duplicated(["config_id", "metric", "mask"]).any()


@pytest.mark.slow       # Dask infrastructure (10 s): `make test-all` (CI) runs it
def test_sweep_on_an_existing_cluster(tmp_path, mi):
    """docs/sweeps.md's commands: `dask scheduler`, `dask worker ADDRESS`, `ssct sweep --scheduler`."""
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    env = _dask_env(tmp_path, "cache")
    dask_cli = [sys.executable, "-m", "dask"]
    sched = subprocess.Popen(dask_cli + ["scheduler", "--host", "127.0.0.1", "--port", str(port),
                                         "--no-dashboard"], env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    worker = subprocess.Popen(dask_cli + ["worker", address, "--nthreads", "1", "--no-dashboard"],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        sweep = load_config(TINY)
        sweep.configs = [c for c in sweep.configs if c.scene == "mirror-wall"]
        from ssct_drjit.sweeps.cluster import distributed_sweep
        deadline = time.time() + 60
        while True:             # the scheduler takes a moment to listen
            try:
                n = distributed_sweep(sweep, tmp_path / "out", progress=False, scheduler=address,
                                      cache_dir=tmp_path / "cache")
                break
            except SSCTError:
                if time.time() > deadline:
                    raise
                time.sleep(1)
        assert n.written == 4 and n.incidents.clean, n.incidents
        assert len(list((tmp_path / "out" / "rows").glob("*.json"))) == 4
    finally:
        for p in (worker, sched):
            p.terminate()
            p.wait(timeout=30)


def test_sweep_cluster_arguments_are_checked(tmp_path):
    from cli_helpers import assert_one_line_error, run_cli
    r = run_cli("sweep", str(TINY), "-o", str(tmp_path / "o"), "--workers", "2", "--scheduler", "tcp://x:1",
                cwd=tmp_path)
    assert_one_line_error(r, "--workers and --scheduler")
    r = run_cli("sweep", str(TINY), "-o", str(tmp_path / "o2"), "--workers", "0", cwd=tmp_path)
    assert_one_line_error(r, "--workers: must be >= 1")


@pytest.mark.slow       # Dask infrastructure (7 s): `make test-all` (CI) runs it
def test_dashboard_address_is_printed(tmp_path):
    cmd = [sys.executable, "-m", "ssct_drjit.cli", "sweep", str(TINY), "-o", str(tmp_path / "o"),
           "--workers", "1", "--limit", "1", "--dashboard"]
    r = subprocess.run(cmd, env=_dask_env(tmp_path, "cache"), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "Dask dashboard: http://" in r.stdout and "1/8 configurations done" in r.stdout


@pytest.mark.parametrize("name", ["filters", "methods", "layers", "cone-variants", "filters-512", "temporal", "content", "standard"])
def test_committed_report_matches_its_table(tmp_path, name):
    """reports/NAME/README.md is what `ssct report` writes from the committed results.parquet."""
    from ssct_drjit.report import sweep_report
    committed = ROOT / "reports" / name
    sweep_report(committed, tmp_path / "rep", plots=False)      # the plots are not compared
    assert (tmp_path / "rep" / "README.md").read_text() == (committed / "README.md").read_text()
    assert len(pd.read_csv(tmp_path / "rep" / "results.csv")) == len(pd.read_parquet(committed / "results.parquet"))
