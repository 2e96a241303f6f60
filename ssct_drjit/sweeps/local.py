"""The local executor: every configuration of a sweep that has no row file yet, in this process,
one frame held at a time, then the table. With `workers` or `scheduler`, the same plan runs on a
Dask cluster instead (`cluster`).
"""
from __future__ import annotations

from pathlib import Path

from .config import Sweep
from .rows import FolderLock, build_table, plan, prepare_outdir, write_rows
from .score import score_config
from .units import code_version, frame_spec, prepare_group


def run_sweep(sweep: Sweep, outdir: str | Path, cache_dir=None, progress: bool = True,
              limit: int | None = None, workers: int | None = None, scheduler: str | None = None,
              dashboard: bool = False, variant: str | None = None) -> Path:
    """Run every configuration that has no row file yet, then (re)build the table.

    In this process by default; on a Dask `LocalCluster` of `workers` processes, or on the
    cluster whose scheduler is at `scheduler` (see `distributed_sweep`). `limit` stops after
    that many new configurations. Returns the Parquet path. One sweep per folder at a time
    (`rows.FolderLock`): a second one refuses.
    """
    from ..preflight import check_loads
    from ..scenes import BUILTIN
    from ..base.variant import use_variant
    files = [c.scene for c, _ in plan(sweep, outdir, limit) if c.scene not in BUILTIN]
    if files:                 # a Mitsuba file's errors before any bar, in this process
        use_variant(variant)
        check_loads(files)
    with FolderLock(outdir):
        if workers is not None or scheduler is not None:     # (built-ins only: Dr.Jit stays unloaded here)
            from .cluster import distributed_sweep
            distributed_sweep(sweep, outdir, cache_dir=cache_dir, progress=progress, limit=limit,
                              workers=workers, scheduler=scheduler, dashboard=dashboard, variant=variant)
            return build_table(outdir, sweep)
        return _in_process(sweep, outdir, cache_dir, progress, limit, variant)


def _in_process(sweep: Sweep, outdir, cache_dir, progress: bool, limit, variant) -> Path:
    from tqdm import tqdm
    from ..base.variant import use_variant
    use_variant(variant)
    out = prepare_outdir(sweep, outdir)
    todo = plan(sweep, out, limit)
    version = code_version()
    frame = None
    bar = tqdm(todo, desc=f"sweep {sweep.name}", unit="config", disable=not progress)
    for c, first in bar:
        bar.set_postfix_str(f"{Path(c.scene).stem} a={c.roughness} {c.filter}/{c.cone_mapping}")
        spec = frame_spec(sweep, c)
        if frame is None or frame.spec != spec:
            frame = prepare_group(sweep, spec, cache_dir=cache_dir, variant=variant)   # one frame (or path) held at a time
        write_rows(out, c, score_config(frame, c, sweep.name, sweep.metrics, sweep.masks, version, first))
    bar.close()
    return build_table(out, sweep)
