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

Workers run one task at a time, and no Dr.Jit or Mitsuba object outlives its task: a frame
task returns plain arrays (its scene is dropped on the task thread), and each task collects
its garbage before it returns (`_run`), so Dask's event-loop thread never destroys one while a
kernel runs. What the workers report (errors, re-runs, memory pauses, lost workers, stalls) is
said as it happens and summed up at the end (`watch`).
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ..base.errors import SSCTError
from .rows import plan, prepare_outdir, write_rows
from .score import score_config
from .units import code_version, frame_spec, prepare_group
from .watch import Incidents, Watch

# A scoring task is small next to its frame; frames go first so every worker has work early.
FRAME_PRIORITY = 10


def _worker_setup(variant: str | None, threads: int | None) -> None:
    """On the worker, before any task: its variant and Dr.Jit thread count (idempotent), and
    Python's automatic garbage collection off, so that no cycle holding a Dr.Jit or Mitsuba
    object is collected on the worker's event-loop thread (each task collects on its own
    thread as it ends: `_run`). The pre-filter builds are traced, not replayed
    (`prefilter.registry.FREEZE_BUILDS`): recorded builds were where frees from the event loop
    first showed, and rows from workers keep the traced builds' time."""
    import gc
    from ..prefilter import registry
    from ..base.variant import use_variant
    from ..base.timing import stacks_on_signal
    registry.FREEZE_BUILDS = False
    gc.disable()
    stacks_on_signal()
    use_variant(variant)
    if threads:
        import drjit as dr
        if dr.thread_count() != threads:
            dr.set_thread_count(int(threads))


def live_objects(obj, where: str = "result", seen: set | None = None) -> list[str]:
    """Where `obj` holds a Dr.Jit or Mitsuba object (its fields, items and values, walked):
    what a worker keeps after its task returns must be plain data, or it is destroyed on
    whichever thread Dask releases it (a scene freed on the event loop deadlocked a worker)."""
    seen = set() if seen is None else seen
    if id(obj) in seen or obj is None or isinstance(obj, (str, bytes, int, float, bool)):
        return []
    seen.add(id(obj))
    module = type(obj).__module__ or ""
    if module.split(".")[0] in ("drjit", "mitsuba"):
        return [f"{where}: {module}.{type(obj).__name__}"]
    import numpy as np
    if isinstance(obj, np.ndarray):
        return [] if obj.dtype != object else live_objects(list(obj.flat), where, seen)
    if isinstance(obj, dict):
        items = [(f"{where}[{k!r}]", v) for k, v in obj.items()]
    elif isinstance(obj, (list, tuple, set, frozenset)):
        items = [(f"{where}[{i}]", v) for i, v in enumerate(obj)]
    elif hasattr(obj, "__dict__") and module.split(".")[0] == "ssct_drjit":
        items = [(f"{where}.{k}", v) for k, v in vars(obj).items()]
    else:
        return []
    return [hit for name, v in items for hit in live_objects(v, name, seen)]


def _plain_frame(prepared):
    """A prepared frame or path without its live Mitsuba scenes (`Frame.loaded`), which the
    scoring does not use; raises if anything else live is left."""
    for fr in getattr(prepared, "frames", None) or [prepared]:
        fr.loaded = None
    live = live_objects(prepared)
    if live:
        raise RuntimeError("a frame task's result holds live objects: " + "; ".join(live[:3]))
    return prepared


def _run(fn, *args):
    """One task on its worker's task thread: its events for the client's Watch, and every Dr.Jit
    and Mitsuba object it made released here, before Dask takes the result (the locals of a
    failed task's frames are cleared, then the cycles collected)."""
    import gc
    import traceback
    from .watch import one_line, task_event
    t0 = time.perf_counter()
    task_event("start")
    try:
        out = fn(*args)
        task_event("done", s=time.perf_counter() - t0)
        return out
    except BaseException as e:
        task_event("error", error=one_line(e))
        traceback.clear_frames(e.__traceback__)
        raise
    finally:
        gc.collect()


def _prepare(sweep, spec, cache_dir, variant, threads):
    _worker_setup(variant, threads)
    return _plain_frame(prepare_group(sweep, spec, cache_dir=cache_dir, variant=variant))


def _score(frame, config, sweep_name, metrics, masks, version, charge_frame, variant, threads):
    _worker_setup(variant, threads)
    return score_config(frame, config, sweep_name, metrics, masks, version, charge_frame)


def prepare_task(*args):
    """Dask task: a group's prepared frame or path (`units.prepare_group`), as plain data."""
    return _run(_prepare, *args)


def score_task(*args):
    """Dask task: one configuration's rows and files (`score.score_config`)."""
    return _run(_score, *args)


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
    # without --dashboard the scheduler's HTTP server (health, metrics) still starts: on a free
    # local port, not Dask's 8787, which a second sweep would find taken
    cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                           dashboard_address=":0" if dashboard else None, silence_logs=40,
                           scheduler_kwargs=None if dashboard else {"dashboard_address": "127.0.0.1:0"})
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


@dataclass
class ClusterRun:
    """What `distributed_sweep` did: configurations written, and what the cluster reported."""
    written: int
    incidents: Incidents


def _check_workers(client, scheduler: str) -> None:
    """An existing cluster's workers must run one task at a time: a second task thread would
    free Dr.Jit objects beside the one running (see `_run`)."""
    info = client.scheduler_info(n_workers=-1)["workers"]
    many = sorted(f"{w.get('name', a)} ({w.get('nthreads')} threads)" for a, w in info.items()
                  if int(w.get("nthreads", 1)) > 1)
    if many:
        raise SSCTError(f"--scheduler {scheduler}: workers {', '.join(many[:3])} run several tasks at once; "
                        "start them with `dask worker ADDRESS --nthreads 1`")


def _say(line: str) -> None:
    from tqdm import tqdm
    tqdm.write(f"ssct: {line}", file=sys.stderr)


def distributed_sweep(sweep, outdir, cache_dir=None, progress: bool = True, limit: int | None = None,
                      workers: int | None = None, scheduler: str | None = None, dashboard: bool = False,
                      variant: str | None = None, client=None, threads: int | None = None,
                      stall_limits: dict | None = None, say=_say) -> ClusterRun:
    """Run the sweep's missing configurations on Dask. `client`: an open
    `dask.distributed.Client` to use (left open; bench/ reads its task stream), with `threads`
    Dr.Jit threads per worker. Task errors, re-runs, memory pauses, lost workers and stalled
    tasks (`watch.STALL_LIMITS`, or `stall_limits`) are said as they happen and summed up at
    the end."""
    from tqdm import tqdm
    if client is None and scheduler is None and (workers is None or int(workers) < 1):
        raise SSCTError(f"--workers: must be >= 1, got {workers}")
    out = prepare_outdir(sweep, outdir)
    todo = plan(sweep, out, limit)
    if not todo:
        return ClusterRun(0, Incidents())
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
        if scheduler is not None:
            _check_workers(client, scheduler)
        if dashboard:
            print(f"Dask dashboard: {client.dashboard_link}", flush=True)
        watch = Watch(client, say, stall_limits)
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
        pending = as_completed(futures)
        while not pending.is_empty():
            watch.poll()
            ready = pending.next_batch(block=False) if pending.has_ready() else []
            if not ready:
                time.sleep(0.2)
            for f in ready:
                c, spec = owner[f.key]
                write_rows(out, c, _result(f, watch))
                written += 1
                left[spec] -= 1
                if left[spec] == 0:
                    frames.pop(spec).release()     # the frame's memory goes once its configurations are done
                bar.set_postfix_str(f"{Path(c.scene).stem} a={c.roughness} {c.filter}/{c.cone_mapping}")
                bar.update()
                f.release()
        watch.poll()
        bar.close()
        say(watch.incidents.summary())
    finally:
        interrupts.restore()
        if own:
            client.close()
            if cluster is not None:
                cluster.close()
    return ClusterRun(written, watch.incidents)


def _result(f, watch):
    """A finished task's result; a task that failed on every try is one line."""
    if f.status != "error":
        return f.result()
    e = f.exception()
    if isinstance(e, SSCTError):
        raise SSCTError(str(e)) from None
    from .watch import one_line
    tries = watch.starts.get(f.key, 0)
    raise SSCTError(f"sweep: {f.key} failed on {tries} tr{'y' if tries == 1 else 'ies'} "
                    f"({watch.incidents.summary()}): {one_line(e)}") from None
