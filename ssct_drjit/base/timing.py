"""The one timing harness: a call's wall clock, the time Dr.Jit's kernel history says its kernels
ran (kernels), host time = wall - kernels, first and warm calls, interleaved rounds, medians, and
the load header of a results file. Seconds throughout; Dr.Jit is imported inside the functions
that use it, so importing this module is light (bench scripts and numpy-only timings)."""
from __future__ import annotations

import os
import statistics
import time
from dataclasses import dataclass
from typing import Any, Callable


def kernel_stats(history) -> dict:
    """Kernels launched, their execution time and the JIT's compile and codegen time (seconds),
    from a `dr.kernel_history()` list."""
    import drjit as dr
    kernels = compiled = 0
    exec_ms = compile_ms = codegen_ms = 0.0
    jit = dr.KernelType.JIT
    for h in history:               # one pass: a small frame has ~300 entries (memsets included)
        exec_ms += h.get("execution_time", 0.0)
        if h.get("type") == jit:
            kernels += 1
            compile_ms += h.get("backend_time", 0.0)
            codegen_ms += h.get("codegen_time", 0.0)
            compiled += not h.get("cache_hit", 0)
    return {"kernels": kernels, "kernel_exec_s": exec_ms / 1e3, "jit_compile_s": compile_ms / 1e3,
            "jit_codegen_s": codegen_ms / 1e3, "kernels_compiled": compiled}


@dataclass
class Timed:
    """One timed call: wall clock, its kernels' execution time and the JIT's compile + codegen
    time (0 when kernels were not recorded), kernels launched, and what the call returned."""
    wall_s: float
    kernel_s: float = 0.0
    compile_s: float = 0.0
    kernels: int = 0
    result: Any = None

    @property
    def host_s(self) -> float:
        """Wall time outside the kernels (Python, tracing, launches, copies), seconds."""
        return self.wall_s - self.kernel_s


def timed(fn: Callable[[], Any], *, kernels: bool = True, sync: bool = True) -> Timed:
    """Time `fn()`: the wall clock to its end (with `sync`, after a Dr.Jit device sync) and, with
    `kernels`, its kernel history (recorded, then fetched after the clock stops). `kernels=False`
    times the wall clock only (host work, or where the history's cost must stay out). Not for
    calls that clear the history themselves (`trace`: read its `timings`)."""
    if not kernels:
        t0 = time.perf_counter()
        out = fn()
        if sync:
            import drjit as dr
            dr.sync_thread()
        return Timed(time.perf_counter() - t0, result=out)
    import drjit as dr
    with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
        dr.kernel_history_clear()
        t0 = time.perf_counter()
        out = fn()
        dr.sync_thread()
        wall = time.perf_counter() - t0
        k = kernel_stats(dr.kernel_history())
    return Timed(wall, k["kernel_exec_s"], k["jit_compile_s"] + k["jit_codegen_s"], k["kernels"], out)


def repeat(fn: Callable[[], Any], n: int, **kw) -> list[Timed]:
    """`n` timed calls of `fn` (`timed`'s keywords)."""
    return [timed(fn, **kw) for _ in range(int(n))]


def warm(fn: Callable[[], Any], repeats: int, **kw) -> tuple[Timed, list[Timed]]:
    """The first call of `fn` (recording, compile) and `repeats` warm calls, each timed."""
    return timed(fn, **kw), repeat(fn, repeats, **kw)


def median(runs, key: str = "wall_s") -> float:
    """Median of `key` over `Timed`s or dicts."""
    return statistics.median(r[key] if isinstance(r, dict) else getattr(r, key) for r in runs)


def median_timings(timings: list[dict]) -> dict:
    """Per float entry of the first dict (e.g. `TraceResult.timings`), its median over all."""
    return {k: float(statistics.median(t[k] for t in timings)) for k, v in timings[0].items()
            if isinstance(v, float)}


def interleaved(calls: dict, rounds: int, first: bool = True) -> tuple[dict, dict]:
    """Each of `calls` (name -> fn()) once (the first calls, with `first`), then `rounds` rounds
    of each once, so the machine's drift falls on all alike. Returns (name -> first result,
    name -> list of the rounds' results)."""
    firsts = {k: fn() for k, fn in calls.items()} if first else {}
    runs = {k: [] for k in calls}
    for _ in range(int(rounds)):
        for k, fn in calls.items():
            runs[k].append(fn())
    return firsts, runs


def load_1min() -> float:
    """The 1-minute load average."""
    return os.getloadavg()[0]


def load_phrase(before: float, after: float | str | None = None) -> str:
    """'load average before 0.52, after 0.61 (1 min)' (without `after`: '... before 0.52 (1 min)';
    a text `after` stands as it is: 'after each run 0.6, 0.7')."""
    tail = "" if after is None else f", after {after}" if isinstance(after, str) else f", after {after:.2f}"
    return f"load average before {before:.2f}{tail} (1 min)"


def load_header(command: str, cpu: str, before: float, after: float | str | None = None, sep: str = ":",
                cores: str = "") -> str:
    """A results file's first line: '`COMMAND`: CPU, N cores; load average before B, after A
    (1 min)'; `cores` is added after the core count (', 2 Dr.Jit threads')."""
    return f"`{command}`{sep} {cpu}, {os.cpu_count()} cores{cores}; {load_phrase(before, after)}"


STACKS_ENV = "SSCT_STACKS_ON_SIGUSR1"     # set: SIGUSR1 makes a process print every thread's stack


def stacks_on_signal() -> None:
    """With $SSCT_STACKS_ON_SIGUSR1 set, SIGUSR1 prints every thread's Python stack to stderr
    (faulthandler) instead of ending the process: how a stalled sweep and its Dask workers say
    where they wait (bench/dask_stress.py sends it before it kills a stalled run)."""
    import faulthandler
    import signal
    if os.environ.get(STACKS_ENV) and hasattr(signal, "SIGUSR1"):
        faulthandler.register(signal.SIGUSR1, all_threads=True)
