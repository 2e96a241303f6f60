"""Dask sweeps run again and again beside CPU load: every run must end, with exit 0, every row,
and no task error, re-run, memory pause, lost worker or stall in its summary.

    python bench/dask_stress.py [--runs 20] [--hogs 2] [--config bench/configs/tiny.toml]
                                [--workers 2] [--timeout 300] [-o bench/results]

Each run is `ssct sweep CONFIG --workers N` from an empty reference cache (the workers render
every GBuffer and reference, and free each frame once its configurations are scored), while
`--hogs` processes spin on the CPU. A run that outlives `--timeout` is a stall. Writes
<out>/dask_stress.md and .json; tests/test_dask_stress.py runs a few of these (slow test).
"""
from __future__ import annotations

import json
import multiprocessing
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import RESULTS, ROOT, command, cpu, parser

CLEAN = "Dask: 0 task errors, 0 re-runs, 0 memory pauses, 0 workers lost, 0 stalls"


def _spin():
    while True:
        pass


def one_run(config: Path, work: Path, workers: int, timeout: float, dump: Path | None = None) -> dict:
    """One sweep in a fresh folder and cache: exit code, wall seconds, rows, its Dask lines; a
    stalled run's stderr, with every process's stacks, goes to `dump`."""
    env = {**os.environ, "SSCT_CACHE_DIR": str(work / "cache"), "CI": "1", "SSCT_STACKS_ON_SIGUSR1": "1"}
    cmd = [sys.executable, "-m", "ssct_drjit.cli", "sweep", str(config), "-o", str(work / "out"),
           "--workers", str(workers)]
    t0 = time.perf_counter()
    # its own process group: a stalled run's Dask workers are asked for their stacks, then
    # killed with it, and leave no load behind for the next run
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                         start_new_session=True)
    try:
        _, err = p.communicate(timeout=timeout)
        rc = p.returncode
    except subprocess.TimeoutExpired:
        import signal
        os.killpg(p.pid, signal.SIGUSR1)          # every process of the run prints its threads' stacks
        time.sleep(3)
        os.killpg(p.pid, signal.SIGKILL)
        _, err = p.communicate()
        rc = "stalled"
        if dump:
            dump.parent.mkdir(parents=True, exist_ok=True)
            dump.write_text(err or "")
    wall = time.perf_counter() - t0
    lines = [ln for ln in err.splitlines() if ln.startswith("ssct: Dask:")]
    rows = len(list((work / "out" / "rows").glob("*.json")))
    summary = next((ln[len("ssct: "):] for ln in reversed(lines) if re.match(r"ssct: Dask: \d+ task errors", ln)), None)
    tail = [ln for ln in err.splitlines() if ln.strip()][-3:]
    return {"rc": rc, "wall_s": round(wall, 1), "rows": rows, "summary": summary,
            "incidents": [ln for ln in lines if ln[len("ssct: "):] != summary],
            "ok": rc == 0 and summary == CLEAN, "stderr_tail": tail if rc != 0 else []}


def stress(runs: int, hogs: int, config: Path, workers: int, timeout: float, say=print,
           dump_dir: Path | None = None) -> list[dict]:
    """`runs` sweeps beside `hogs` spinning processes; one dict per run (`one_run`; a stalled
    run's stacks in `dump_dir`/stall-run<i>.txt)."""
    spinners = [multiprocessing.Process(target=_spin, daemon=True) for _ in range(hogs)]
    for p in spinners:
        p.start()
    out = []
    try:
        with tempfile.TemporaryDirectory(prefix="dask-stress-") as tmp:
            for i in range(runs):
                r = one_run(config, Path(tmp) / f"run{i}", workers, timeout,
                            dump=None if dump_dir is None else Path(dump_dir) / f"stall-run{i + 1}.txt")
                say(f"run {i + 1}/{runs}: rc {r['rc']}, {r['wall_s']} s, {r['rows']} row files, "
                    f"{r['summary']}" + "".join(f"\n  {ln}" for ln in r["incidents"] + r["stderr_tail"]))
                out.append(r)
    finally:
        for p in spinners:
            p.kill()
    return out


def main(argv=None) -> None:
    from ssct_drjit.base.timing import load_1min, load_phrase
    ap = parser(__doc__, paragraph=True)
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--hogs", type=int, default=2)
    ap.add_argument("--config", type=Path, default=ROOT / "bench" / "configs" / "tiny.toml")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=300.0)
    ap.add_argument("-o", "--output", type=Path, default=RESULTS)       # last: the JSON's "args" keep their order
    a = ap.parse_args(argv)
    load0 = load_1min()
    t0 = time.time()
    results = stress(a.runs, a.hogs, a.config, a.workers, a.timeout)
    ok = sum(r["ok"] for r in results)
    walls = sorted(r["wall_s"] for r in results)
    md = [f"`{command('dask_stress', argv)}`",
          f"on {cpu()}, {os.cpu_count()} cores; {load_phrase(load0)}, beside {a.hogs} "
          f"spinning processes; {time.time() - t0:.0f} s in all.", "",
          f"**{ok} of {len(results)} runs clean** (exit 0, every row file, `{CLEAN}`); "
          f"wall per run: median {walls[len(walls) // 2]:.0f} s, max {walls[-1]:.0f} s (limit {a.timeout:.0f} s).", "",
          "| run | exit | wall (s) | row files | Dask summary | incidents |", "|---|---|---|---|---|---|"]
    md += [f"| {i + 1} | {r['rc']} | {r['wall_s']} | {r['rows']} | {r['summary']} | "
           f"{'; '.join(r['incidents'] + r['stderr_tail']) or '-'} |" for i, r in enumerate(results)]
    a.output.mkdir(parents=True, exist_ok=True)
    (a.output / "dask_stress.md").write_text("\n".join(md) + "\n")
    (a.output / "dask_stress.json").write_text(json.dumps({"args": vars(a) | {"config": str(a.config.relative_to(ROOT)) if a.config.is_relative_to(ROOT) else a.config.name, "output": None},
                                                           "load_before": load0, "runs": results}, indent=1) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
