"""Timing a trace: wall time and Dr.Jit kernel history per stage, and the one-line summary the
CLI prints (kernel statistics and warm-frame medians: the harness, `base.timing`)."""
from __future__ import annotations

import contextlib
import gc
import time

import drjit as dr


class StageClock:
    """Wall time and kernel history per stage; each stage ends with a device sync (`lap`)."""

    def __init__(self):
        self.t = time.perf_counter()
        self.wall, self.kern, self.marks = {}, {}, {}
        self.history = []
        self.history_s = 0.0          # wall time spent fetching the kernel history (the measuring's own cost)
        dr.kernel_history_clear()

    def _fetch(self) -> list:
        t0 = time.perf_counter()
        h = dr.kernel_history()
        dr.kernel_history_clear()
        self.history_s += time.perf_counter() - t0
        self.history += h
        return h

    def lap(self, name):
        dr.sync_thread()
        now = time.perf_counter()
        self.wall[name] = self.wall.get(name, 0.0) + now - self.t
        h = self._fetch()
        self.kern[name] = self.kern.get(name, 0.0) + sum(x.get("execution_time", 0.0) for x in h) / 1e3
        self.t = time.perf_counter()

    def mark(self, name, *xs):
        """Evaluate a phase's results inside a stage and charge its kernels to `name` (profiling)."""
        dr.eval(*xs)
        dr.sync_thread()
        h = self._fetch()
        self.marks[name] = self.marks.get(name, 0.0) + sum(x.get("execution_time", 0.0) for x in h) / 1e3


def timing_line(first: dict, warm: dict | None) -> str:
    """'first call 0.81 s (compile 0.70 s); warm frame 21.3 ms = 1.4x its kernels (15.2 ms): ...'."""
    s = f"first call {first['wall_s']:.3f} s (compile {first['compile_s']:.3f} s)"
    if warm:
        parts = ", ".join(f"{k[:-2]} {1e3 * warm[k]:.1f}" for k in
                          ("upload_s", "mask_s", "prefilter_s", "trace_s", "readback_s") if k in warm)
        ratio = warm["wall_s"] / warm["kernel_exec_s"] if warm["kernel_exec_s"] > 0 else float("inf")
        s += (f"; warm frame {1e3 * warm['wall_s']:.1f} ms = {ratio:.2f}x its kernels "
              f"({1e3 * warm['kernel_exec_s']:.1f} ms; ms per stage: {parts})")
    return s


@contextlib.contextmanager
def no_gc():
    """Python's cyclic garbage collector off while a method kernel is recorded: a collection
    there frees other objects' Dr.Jit variables (Mitsuba plugins in reference cycles, e.g. an
    earlier reference's integrator) in the middle of a frozen function's recording, and Dr.Jit
    aborts. The garbage is collected at the next collection after the phase."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()
