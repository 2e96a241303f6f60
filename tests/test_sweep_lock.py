"""One sweep per results folder: a second sweep refuses with one line while the first runs, a
lock left by a dead process is taken over, and the table's two files are written through names
no other writer shares."""
from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import pandas as pd
import pytest

from ssct_drjit.base.errors import SSCTError
from ssct_drjit.sweeps.rows import LOCK, FolderLock, build_table

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "bench" / "configs" / "tiny.toml"


def test_a_second_sweep_on_a_held_folder_refuses(tmp_path):
    from cli_helpers import run_cli
    out = tmp_path / "out"
    with FolderLock(out):
        holder = json.loads((out / LOCK).read_text())
        assert holder["pid"] > 0 and holder["host"]
        r = run_cli("sweep", str(TINY), "-o", str(out), "--limit", "1", cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "another sweep is writing this folder" in lines[0], r.stderr
    assert f"pid {holder['pid']}" in lines[0]
    assert not (out / "rows").exists() or not list((out / "rows").iterdir())
    assert not (out / LOCK).exists()            # released by its holder


def test_in_one_process_the_lock_is_exclusive_and_released_on_error(tmp_path):
    with FolderLock(tmp_path):
        with pytest.raises(SSCTError, match="another sweep"):
            with FolderLock(tmp_path):
                pass
    with pytest.raises(ZeroDivisionError):
        with FolderLock(tmp_path):
            1 / 0
    assert not (tmp_path / LOCK).exists()


def test_a_dead_holders_lock_is_taken_over(tmp_path):
    import socket
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()                                      # a pid that no longer runs
    (tmp_path / LOCK).write_text(json.dumps({"host": socket.gethostname(), "pid": p.pid, "started": "x"}))
    with FolderLock(tmp_path) as lock:
        assert json.loads(lock.path.read_text())["pid"] != p.pid
    # another machine's lock cannot be checked: it holds
    (tmp_path / LOCK).write_text(json.dumps({"host": "elsewhere.invalid", "pid": p.pid}))
    with pytest.raises(SSCTError, match="on elsewhere.invalid"):
        with FolderLock(tmp_path):
            pass


def test_tables_built_at_once_never_collide_and_agree(tmp_path):
    rows = tmp_path / "rows"
    rows.mkdir()
    for i in range(40):
        (rows / f"c{i}.json").write_text(json.dumps([{"config_id": f"c{i}", "metric": "m", "mask": "k",
                                                      "value": float(i)}]))
    errors = []

    def build():
        try:
            for _ in range(10):
                build_table(tmp_path)
        except Exception as e:       # noqa: BLE001 - any failure of a writer is the bug
            errors.append(e)
    threads = [threading.Thread(target=build) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    pq, csv = pd.read_parquet(tmp_path / "results.parquet"), pd.read_csv(tmp_path / "results.csv")
    assert len(pq) == len(csv) == 40 and sorted(pq.config_id) == sorted(csv.config_id)
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]
