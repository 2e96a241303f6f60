"""The timing harness (ssct_drjit/base/timing.py): wall >= kernels >= 0, host = wall - kernels,
first and warm calls, interleaved rounds, medians, and the load header. Tiny kernels only."""
import os

import pytest

from ssct_drjit.base import timing as T


def test_a_timed_call_splits_wall_into_kernels_and_host():
    import drjit as dr
    import ssct_drjit
    ssct_drjit.use_variant()
    Float = dr.llvm.Float
    x = Float(list(range(1000)))
    def run():
        dr.eval(dr.sqrt(x) + 1.0)
        return "done"
    t = T.timed(run)
    assert t.result == "done"
    assert t.wall_s >= t.kernel_s >= 0.0 and t.kernels >= 1
    assert t.host_s == pytest.approx(t.wall_s - t.kernel_s)
    first, runs = T.warm(lambda: dr.eval(dr.sqrt(x) * 2.0), 3)
    assert len(runs) == 3 and all(r.wall_s >= r.kernel_s >= 0.0 for r in [first, *runs])
    assert min(r.wall_s for r in runs) <= T.median(runs) <= max(r.wall_s for r in runs)


def test_wall_only_timing_needs_no_device():
    t = T.timed(lambda: sum(range(1000)), kernels=False, sync=False)
    assert t.result == 499500 and t.wall_s >= 0.0 and t.kernel_s == 0.0 and t.host_s == t.wall_s
    runs = T.repeat(lambda: None, 3, kernels=False, sync=False)
    assert len(runs) == 3 and all(r.kernel_s == 0.0 and r.kernels == 0 and r.result is None for r in runs)


def test_interleaved_rounds_and_medians():
    calls = []
    firsts, runs = T.interleaved({"a": lambda: calls.append("a") or 1.0, "b": lambda: calls.append("b") or 2.0}, 2)
    assert calls == ["a", "b", "a", "b", "a", "b"] and firsts == {"a": 1.0, "b": 2.0}
    assert runs == {"a": [1.0, 1.0], "b": [2.0, 2.0]}
    m = T.median_timings([{"wall_s": 1.0, "n": 3}, {"wall_s": 3.0, "n": 4}, {"wall_s": 2.0, "n": 5}])
    assert m == {"wall_s": 2.0}                        # float entries only
    assert T.median([{"wall_s": 1.0}, {"wall_s": 5.0}]) == 3.0


def test_the_load_header_names_the_command_cpu_cores_and_load(monkeypatch):
    h = T.load_header("python bench/x.py --res 8x6", "Some CPU", 0.5, 0.75)
    assert h == f"`python bench/x.py --res 8x6`: Some CPU, {os.cpu_count()} cores; load average before 0.50, after 0.75 (1 min)"
    assert T.load_phrase(1.0) == "load average before 1.00 (1 min)"
    assert T.load_phrase(1.0, "each run 0.50") == "load average before 1.00, after each run 0.50 (1 min)"
    monkeypatch.setattr(os, "getloadavg", lambda: (0.25, 0.5, 0.75))
    assert T.load_1min() == 0.25                       # the 1-minute one of the three
