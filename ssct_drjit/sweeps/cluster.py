"""Sweeps on a Dask cluster: the plan of `sweeps` run as one task per frame (GBuffer +
reference, the expensive part) and one per configuration's scoring, which depends on its
frame's task.

- `workers=N`: a `dask.distributed.LocalCluster` of N worker processes on this machine, each
  with one task at a time and cores/N Dr.Jit threads.
- `scheduler=ADDRESS`: an existing cluster (`dask scheduler`, then `dask worker ADDRESS` on
  each machine; see the README).

Each worker selects its Mitsuba variant itself (`variant`, else its own $SSCT_VARIANT or the
default). Workers that share a filesystem share the reference cache (`cache_dir`); a scoring
task receives the frame, reference included, from its frame task's result, so no worker
needs the cache. The client writes each configuration's rows atomically as its task finishes,
so a sweep that is interrupted (Ctrl-C, a lost client) resumes without losing or duplicating
rows, and a worker that dies has its tasks rerun elsewhere by the scheduler.
"""
from __future__ import annotations

import os
from pathlib import Path

from ..errors import SSCTError
from .rows import plan, prepare_outdir, write_rows
from .score import score_config
from .units import code_version, frame_spec, prepare_group

# A scoring task is small next to its frame; frames go first so every worker has work early.
FRAME_PRIORITY = 10


def _worker_setup(variant: str | None, threads: int | None) -> None:
    """On the worker, before any task: its variant and Dr.Jit thread count (idempotent). The
    pre-filter builds are traced, not replayed (`prefilter.registry.FREEZE_BUILDS`): a worker
    frees arrays from its event-loop thread while a task records, and with recorded builds a
    test sweep hung on one configuration in 2 of 8 loaded test runs; rows from workers carry
    the traced builds' time."""
    from ..prefilter import registry
    from ..variant import use_variant
    registry.FREEZE_BUILDS = False
    use_variant(variant)
    if threads:
        import drjit as dr
        if dr.thread_count() != threads:
            dr.set_thread_count(int(threads))


def prepare_task(sweep, spec, cache_dir, variant, threads):
    _worker_setup(variant, threads)
    return prepare_group(sweep, spec, cache_dir=cache_dir, variant=variant)


def score_task(frame, config, sweep_name, metrics, masks, version, charge_frame, variant, threads):
    _worker_setup(variant, threads)
    return score_config(frame, config, sweep_name, metrics, masks, version, charge_frame)


def local_threads(workers: int) -> int:
    """Dr.Jit threads per worker of a local cluster: the cores shared out."""
    return max(1, (os.cpu_count() or 1) // int(workers))


def _client(workers: int | None, scheduler: str | None, dashboard: bool):
    """(client, cluster or None, Dr.Jit threads per worker or None)."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise SSCTError("--workers/--scheduler need Dask: pip install 'dask[distributed]'") from None
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as e:
            raise SSCTError(f"--scheduler {scheduler}: cannot reach a Dask scheduler there ({e})") from None
        return client, None, None
    threads = local_threads(workers)
    cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                           dashboard_address=":0" if dashboard else None, silence_logs=40)
    return Client(cluster), cluster, threads


class _DeferredInterrupt:
    """SIGINT while the cluster starts is held until it is up (a Ctrl-C inside Dask's start-up
    can be lost, or leave a half-started cluster whose exit handler prints a traceback), then
    raised; once armed, Ctrl-C raises KeyboardInterrupt at once. Main thread only."""

    def __init__(self):
        import signal
        import threading
        self.pending, self.armed, self.previous = False, False, None
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGINT, self._handle)

    def _handle(self, signum, frame):
        if self.armed:
            raise KeyboardInterrupt
        self.pending = True

    def arm(self) -> None:
        self.armed = True
        if self.pending:
            raise KeyboardInterrupt

    def restore(self) -> None:
        import signal
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)


def distributed_sweep(sweep, outdir, cache_dir=None, progress: bool = True, limit: int | None = None,
                      workers: int | None = None, scheduler: str | None = None, dashboard: bool = False,
                      variant: str | None = None, client=None, threads: int | None = None) -> int:
    """Run the sweep's missing configurations on Dask; returns how many were written.
    `client`: an open `dask.distributed.Client` to use (left open; bench/ reads its task
    stream), with `threads` Dr.Jit threads per worker."""
    from tqdm import tqdm
    if client is None and scheduler is None and (workers is None or int(workers) < 1):
        raise SSCTError(f"--workers: must be >= 1, got {workers}")
    out = prepare_outdir(sweep, outdir)
    todo = plan(sweep, out, limit)
    if not todo:
        return 0
    cache = None if cache_dir is None else str(Path(cache_dir).resolve())
    version = code_version()
    own = client is None
    cluster = None
    interrupts = _DeferredInterrupt()
    try:
        if own:
            client, cluster, threads = _client(workers, scheduler, dashboard)
    except BaseException:
        interrupts.restore()
        raise
    written = 0
    try:
        interrupts.arm()
        from dask.distributed import as_completed
        if dashboard:
            print(f"Dask dashboard: {client.dashboard_link}", flush=True)
        frames, left, owner = {}, {}, {}
        for c, _ in todo:
            spec = frame_spec(sweep, c)
            if spec not in frames:
                frames[spec] = client.submit(prepare_task, sweep, spec, cache, variant, threads,
                                             key=f"frame-{spec.key}", priority=FRAME_PRIORITY,
                                             retries=1)
            left[spec] = left.get(spec, 0) + 1
        futures = []
        for c, first in todo:
            spec = frame_spec(sweep, c)
            f = client.submit(score_task, frames[spec], c, sweep.name, sweep.metrics, sweep.masks,
                              version, first, variant, threads, key=f"score-{c.config_id}", retries=1)
            owner[f.key] = (c, spec)
            futures.append(f)
        bar = tqdm(total=len(futures), desc=f"sweep {sweep.name} on Dask", unit="config",
                   disable=not progress)
        for f in as_completed(futures):
            c, spec = owner[f.key]
            write_rows(out, c, f.result())
            written += 1
            left[spec] -= 1
            if left[spec] == 0:
                frames.pop(spec).release()     # the frame's memory goes once its configurations are done
            bar.set_postfix_str(f"{Path(c.scene).stem} a={c.roughness} {c.filter}/{c.cone_mapping}")
            bar.update()
            f.release()
        bar.close()
    finally:
        interrupts.restore()
        if own:
            client.close()
            if cluster is not None:
                cluster.close()
    return written
