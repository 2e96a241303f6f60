"""The filters sweep in this process against a local Dask cluster, and what a bigger cluster
would take at 512x384.

    python bench/dask_sweep.py [--config bench/configs/filters.toml] [--res 128x96]
                               [--frames 8] [--workers 2] [-o bench/results]

A subset of the sweep (`--frames` frames spread over its scenes and roughness values, all of
their configurations, at `--res`) runs twice from empty reference caches: in this process,
then on a `LocalCluster` of `--workers` processes (started before the clock; Dr.Jit's kernel
cache on disk warmed first by the same subset at 16x12). Reported: each run's wall time, its
reference phase (in-process: the frames' GBuffer + reference seconds added up; on Dask: from
the first frame task's start to the last one's end, from Dask's task stream) and whether the
rows are identical. Then, from the per-task times Dask measured, scaled by the pixel count to
512x384, a list-scheduling estimate of the whole sweep on 1, 8 and 64 workers.
Writes <out>/dask_sweep.md and dask_sweep.json.
"""
from __future__ import annotations

import heapq
import json
import os
import platform
import tempfile
from dataclasses import replace
from pathlib import Path

import pandas as pd

from _common import RESULTS, ROOT, parser
from ssct_drjit.base.timing import timed
from ssct_drjit.base.variant import use_variant
from ssct_drjit.sweeps import build_table, load_config, run_sweep
from ssct_drjit.sweeps.cluster import distributed_sweep, local_threads


def subset(sweep, res, frames: int):
    """Every configuration of `frames` groups spread over the sweep (scene i, the i-th
    roughness value cycling), at `res`."""
    groups = list(dict.fromkeys(c.group for c in sweep.configs))
    scenes = list(dict.fromkeys(g[0] for g in groups))
    rough = list(dict.fromkeys(g[1] for g in groups if g[1] is not None))
    chosen = []
    for i in range(frames):
        s = scenes[i % len(scenes)]
        want = rough[(i * 3) % len(rough)] if rough else None
        cands = [g for g in groups if g[0] == s and g not in chosen]
        pick = next((g for g in cands if g[1] == want), cands[0] if cands else None)
        if pick is not None:
            chosen.append(pick)
    configs = [replace(c, res=res) for c in sweep.configs if c.group in chosen]
    return replace(sweep, configs=configs), len(chosen), len(groups)


def schedule(frame_s: list[float], score_s: list[list[float]], workers: int) -> float:
    """Makespan of a greedy list schedule: frames first (longest first), each configuration
    once its frame is done, on `workers` identical workers."""
    free = [0.0] * workers
    heapq.heapify(free)
    ready = []
    for i in sorted(range(len(frame_s)), key=lambda i: -frame_s[i]):
        t = heapq.heappop(free)
        heapq.heappush(free, t + frame_s[i])
        ready += [(t + frame_s[i], s) for s in score_s[i]]
    end = 0.0
    for at, s in sorted(ready):
        t = max(heapq.heappop(free), at)
        heapq.heappush(free, t + s)
        end = max(end, t + s)
    return max(end, max(free))


def main(argv=None):
    ap = parser(__doc__, paragraph=True, res=(128, 96), output=str(RESULTS))
    ap.add_argument("--config", default=str(ROOT / "bench" / "configs" / "filters.toml"))
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    w, h = args.res
    use_variant()
    sweep, n_frames, n_groups = subset(load_config(args.config), (w, h), args.frames)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="dask-sweep-"))
    os.environ["CI"] = "1"

    # warm Dr.Jit's on-disk kernel cache for both runs (kernels do not depend on the size)
    warm, _, _ = subset(sweep, (16, 12), args.frames)
    run_sweep(warm, work / "warm", cache_dir=work / "cache-warm", progress=False)
    local_wall = timed(lambda: run_sweep(sweep, work / "local", cache_dir=work / "cache-local", progress=False),
                       kernels=False, sync=False).wall_s
    local = pd.read_parquet(work / "local" / "results.parquet")
    per_cfg = local.groupby("config_id").first()
    local_ref = float((per_cfg.gbuffer_s + per_cfg.reference_s).sum())

    from dask.distributed import Client, LocalCluster, get_task_stream
    threads = local_threads(args.workers)
    cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=40)
    client = Client(cluster)
    client.wait_for_workers(args.workers)
    with get_task_stream(client) as ts:
        dask_wall = timed(lambda: distributed_sweep(sweep, work / "dask", cache_dir=work / "cache-dask", progress=False,
                                                    client=client, threads=threads), kernels=False, sync=False).wall_s
    stream = ts.data
    client.close()
    cluster.close()
    dask = pd.read_parquet(build_table(work / "dask", sweep))

    def span(prefix):
        rows = [(s["startstops"][0]["start"], s["startstops"][-1]["stop"]) for s in stream
                if str(s["key"]).startswith(prefix) and s.get("startstops")]
        return min(a for a, _ in rows), max(b for _, b in rows), rows
    f0, f1, frame_rows = span("frame-")
    _, _, score_rows = span("score-")
    dask_ref = f1 - f0
    key = ["config_id", "metric", "mask"]
    a, b = local.sort_values(key).reset_index(drop=True), dask.sort_values(key).reset_index(drop=True)
    identical = len(a) == len(b) and a["value"].to_numpy().tobytes() == b["value"].to_numpy().tobytes()

    # the estimate: this subset's task times, scaled to 512x384, repeated to the sweep's size
    scale = (512 * 384) / (w * h)
    frame_s = [(b - a) * scale for a, b in frame_rows]
    per_frame = len(sweep.configs) / max(1, n_frames)
    score_each = [(b - a) * scale for a, b in score_rows]
    mean_score = sum(score_each) / max(1, len(score_each))
    reps = n_groups / max(1, n_frames)
    full_frames = [frame_s[i % len(frame_s)] for i in range(n_groups)]
    full_scores = [[mean_score] * round(per_frame) for _ in range(n_groups)]
    est = {n: schedule(full_frames, full_scores, n) for n in (1, 8, 64)}

    head = (f"`python bench/dask_sweep.py --config {Path(args.config).relative_to(ROOT) if Path(args.config).is_relative_to(ROOT) else args.config} "
            f"--res {w}x{h} --frames {args.frames} --workers {args.workers}`, {platform.machine()}, "
            f"{os.cpu_count()} cores")
    lines = [head, "",
             f"Subset: {n_frames} of the sweep's {n_groups} frames, {len(sweep.configs)} configurations, "
             f"{w}x{h}, empty reference caches.", "",
             "| run | wall (s) | reference phase (s) | speed-up, whole | speed-up, reference phase |",
             "|---|---|---|---|---|",
             f"| in-process | {local_wall:.1f} | {local_ref:.1f} | 1 | 1 |",
             f"| {args.workers} Dask workers ({threads} Dr.Jit thread(s) each) | {dask_wall:.1f} | {dask_ref:.1f} | "
             f"{local_wall / dask_wall:.2f}x | {local_ref / dask_ref:.2f}x |", "",
             f"Rows identical (every metric value bitwise): {identical}.", "",
             f"Estimate of the whole sweep at 512x384 ({n_groups} frames, {len(sweep.configs) / n_frames * n_groups:.0f} "
             f"configurations; task times of this run x{scale:.0f} pixels, frames repeated x{reps:.1f}; a greedy "
             f"schedule, transfers and worker start-up not counted):", "",
             "| workers | estimated wall |", "|---|---|"]
    for n, t in est.items():
        lines.append(f"| {n} | {t / 3600:.2f} h ({t / 60:.0f} min) |")
    text = "\n".join(lines) + "\n"
    print(text)
    (out / "dask_sweep.md").write_text(text)
    (out / "dask_sweep.json").write_text(json.dumps({
        "command": head, "local_wall_s": local_wall, "local_reference_s": local_ref,
        "dask_wall_s": dask_wall, "dask_reference_s": dask_ref, "identical": identical,
        "frame_task_s": [b - a for a, b in frame_rows], "score_task_s": [b - a for a, b in score_rows],
        "estimate_512x384_s": est}, indent=1))


if __name__ == "__main__":
    main()
