"""Issue 52's deadlock: Dask sweeps from empty caches, run again and again beside CPU load, each
ending cleanly (bench/dask_stress.py; `python bench/dask_stress.py --runs 20` for more)."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))


@pytest.mark.slow       # about 5 sweeps of 30-60 s: `make test-all` (CI) runs it
def test_dask_sweeps_beside_cpu_load_end_cleanly(mi, tmp_path):
    import dask_stress
    runs = dask_stress.stress(runs=5, hogs=2, config=ROOT / "bench" / "configs" / "tiny.toml",
                              workers=2, timeout=300, say=lambda line: None, dump_dir=tmp_path)
    bad = [f"run {i + 1}: rc {r['rc']}, {r['summary']}: {r['incidents'] + r['stderr_tail']}"
           for i, r in enumerate(runs) if not r["ok"] or r["rows"] != 8]
    # a stalled run's processes printed their threads' stacks before it was killed: show where they waited
    stacks = "".join(f"\n--- {p.name} (last 80 lines)\n" + "\n".join(p.read_text().splitlines()[-80:])
                     for p in sorted(tmp_path.glob("stall-run*.txt")))
    assert not bad, "\n".join(bad) + stacks
