"""bench/run_time_vs_error.py measures and redraws: the Pareto bench on the tiny sweep (8
configurations at 24x18, Mitsuba at 1..64 spp) writes one row per configuration and mask and
per spp, its plots and summary, and `--replot` redraws them from the table alone. No timing is
asserted (bench/ measures, tests only check it runs: its measuring path once broke unnoticed)."""
import sys
from pathlib import Path

import pytest

pytest.importorskip("mitsuba")

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_the_pareto_bench_measures_and_replots(tmp_path, monkeypatch):
    import pandas as pd
    monkeypatch.syspath_prepend(str(ROOT / "bench"))
    sys.modules.pop("run_time_vs_error", None)
    import run_time_vs_error as bench
    out = tmp_path / "pareto"
    bench.main(["--config", str(ROOT / "bench" / "configs" / "tiny.toml"), "--repeats", "1", "-o", str(out)])
    df = pd.read_csv(out / "pareto.csv")
    frames = 2 * 2                                     # scenes x roughness
    assert len(df) == frames * (2 + len(bench.MC_SPP)) * len(bench.MASKS)   # 2 filters per frame
    assert df.time_s.gt(0).all() and df.relmse.notna().all()
    assert {"lanes", "kernel_s", "series", "load_1min", "machine"} <= set(df.columns)
    assert "load average (1 min) at each frame's start" in (out / "summary.md").read_text()
    plots = sorted(p.name for p in out.glob("*.png"))
    assert len(plots) == frames and (out / "summary.md").is_file()
    for p in out.glob("*.png"):
        p.unlink()
    bench.main(["--replot", "-o", str(out)])
    assert len(list(out.glob("*.png"))) == frames


@pytest.mark.slow
def test_the_pareto_recheck_times_each_configuration_per_round(tmp_path, monkeypatch):
    """bench/pareto_recheck.py: one row per round and configuration, with the machine and load."""
    monkeypatch.syspath_prepend(str(ROOT / "bench"))
    sys.modules.pop("pareto_recheck", None)
    import pareto_recheck
    out = tmp_path / "recheck.md"
    pareto_recheck.main(["--config", str(ROOT / "bench" / "configs" / "tiny.toml"), "--scene", "spheres",
                         "--alpha", "0.2", "--rounds", "2", "--warm", "1", "-o", str(out)])
    text = out.read_text()
    assert "load average before" in text
    rows = [line for line in text.splitlines() if line.startswith("| 1 |") or line.startswith("| 2 |")]
    assert len(rows) == 4 and all(float(r.split("|")[3]) > 0 for r in rows)
