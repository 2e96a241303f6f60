"""The pre-filter builds are traced once, then `dr.freeze`d per static shape
(`prefilter.levels.frozen_build`): a replay on new planes gives bitwise what the traced build
gives, for every filter, both depth filters and both precisions; a new shape or level count
records its own function; a replay launches the build's kernels and no memset per opaque
constant; the Hi-Z min pyramid is built the same way."""
import numpy as np
import pytest

pytest.importorskip("mitsuba")

from ssct_drjit import use_variant  # noqa: E402

use_variant()

import drjit as dr  # noqa: E402

from ssct_drjit.base.jit_types import jit_types  # noqa: E402
from ssct_drjit.prefilter import PREFILTERS  # noqa: E402
from ssct_drjit.prefilter import registry as R  # noqa: E402


def _planes(seed, h, w, T):
    rng = np.random.default_rng(seed)
    d = rng.uniform(1, 5, h * w).astype(T.numpy)
    d[rng.random(h * w) < 0.1] = np.inf                       # sky
    d[: w * (h // 2)] *= 3.0                                  # a depth step: the edge filter acts
    return {"depth": [T.Float(d)],
            "normal": [T.Float(rng.uniform(-1, 1, h * w).astype(T.numpy)) for _ in range(3)],
            "direct": [T.Float(rng.uniform(0, 2, h * w).astype(T.numpy)) for _ in range(3)]}


def _build(planes, h, w, method, levels, precision, depth_filter, frozen, monkeypatch):
    monkeypatch.setattr(R, "FREEZE_BUILDS", frozen)
    p = R.prefilter_device(planes, h, w, method, levels, precision, depth_filter)
    return {n: np.array(a) for n, a in p.atlas.items()}


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("depth_filter", ["plain", "edge"])
@pytest.mark.parametrize("method", list(PREFILTERS))
def test_a_replayed_build_is_bitwise_the_traced_one(method, depth_filter, precision, monkeypatch):
    T = jit_types(precision)
    h, w = 23, 37
    R._FROZEN.clear()
    for seed in (1, 2, 3, 4):                # 1 traces, 2 records, 3 and 4 replay on new planes
        planes = _planes(seed, h, w, T)
        traced = _build(planes, h, w, method, None, precision, depth_filter, False, monkeypatch)
        replayed = _build(planes, h, w, method, None, precision, depth_filter, True, monkeypatch)
        assert traced.keys() == replayed.keys()
        for n in traced:
            assert np.array_equal(traced[n], replayed[n], equal_nan=True), (seed, n)
    assert len(R._FROZEN) == 1


def test_another_shape_or_level_count_records_its_own(monkeypatch):
    T = jit_types("float32")
    R._FROZEN.clear()
    for (h, w, levels) in ((16, 24, None), (16, 24, 3), (20, 24, None)):
        planes = _planes(0, h, w, T)
        a = _build(planes, h, w, "gaussian-pyramid", levels, "float32", "plain", True, monkeypatch)
        b = _build(planes, h, w, "gaussian-pyramid", levels, "float32", "plain", False, monkeypatch)
        assert all(np.array_equal(a[n], b[n]) for n in a)
    assert len(R._FROZEN) == 3


def test_a_replay_sets_no_constants(monkeypatch):
    """Opaque scalars made inside a recording are memsets at every replay (the pyramid's
    ~650 per frame at 160x120, each a kernel-history entry): they are the recording's inputs."""
    T = jit_types("float32")
    h, w = 40, 52
    R._FROZEN.clear()
    for seed in (1, 2):
        _build(_planes(seed, h, w, T), h, w, "gaussian-pyramid", None, "float32", "plain", True, monkeypatch)
    planes = _planes(3, h, w, T)
    dr.eval(planes)
    with dr.scoped_set_flag(dr.JitFlag.KernelHistory):
        dr.kernel_history_clear()
        _build(planes, h, w, "gaussian-pyramid", None, "float32", "plain", True, monkeypatch)
        hist = dr.kernel_history()
    tiny = [x for x in hist if x["type"] == dr.KernelType.Memset and x.get("size") == 1]
    assert [x for x in hist if x["type"] == dr.KernelType.JIT], "the replay launched no kernel"
    assert len(tiny) <= 2, f"{len(tiny)} one-element memsets in a replayed build"


def test_the_min_pyramid_replay_is_bitwise_the_traced_one(monkeypatch):
    from ssct_drjit.trace import hiz
    T = jit_types("float32")
    h, w = 23, 37
    hiz._FROZEN.clear()
    for seed in (1, 2, 3):
        d = _planes(seed, h, w, T)["depth"][0]
        monkeypatch.setattr(R, "FREEZE_BUILDS", False)
        traced = np.array(hiz.min_pyramid(d, h, w).atlas)
        monkeypatch.setattr(R, "FREEZE_BUILDS", True)
        replayed = np.array(hiz.min_pyramid(d, h, w).atlas)
        assert np.array_equal(traced, replayed), seed
    assert len(hiz._FROZEN) == 1
