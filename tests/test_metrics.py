"""Metric registry: zero on identical images, known values, masks, clear errors on bad input."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from ssct_drjit import SSCTError
from ssct_drjit.base.exr import write_exr
from ssct_drjit.measure.metrics import (METRICS, RELMSE_EPS, SMAPE_EPS, evaluate, flip_map, metric,
                                standard_masks, tonemap)

RNG = np.random.default_rng(1)
IMG = RNG.uniform(0.05, 2.0, (16, 20, 3))


@pytest.mark.parametrize("name", list(METRICS))
def test_identical_images_are_perfect(name):
    row = metric(name, IMG, IMG.copy())
    expected = {"psnr": math.inf, "ssim": 1.0}.get(name, 0.0)
    assert row.value == pytest.approx(expected, abs=1e-9), row
    assert row.pixels == IMG.shape[0] * IMG.shape[1]


def test_known_values():
    ref = np.ones((8, 8, 3))
    assert metric("rmse", ref + 0.1, ref).value == pytest.approx(0.1)
    assert metric("relmse", ref * 1.1, ref).value == pytest.approx(0.01 / (1 + RELMSE_EPS))
    assert metric("smape", ref * 3, ref).value == pytest.approx(2 / (4 + SMAPE_EPS))
    black, white = np.zeros((8, 8, 3)), np.ones((8, 8, 3))
    half = white.copy()
    half[:4] = 0
    assert metric("psnr", half, black).value == pytest.approx(10 * math.log10(2))   # mse 0.5
    assert metric("ciede2000", white, black).value == pytest.approx(100, abs=1e-3)
    assert metric("flip-ldr", white, black).value > 0.9
    assert metric("ssim", white, black).value < 0.01


def test_tonemap_is_srgb():
    assert tonemap(np.array([0.0, 1.0, 4.0])).tolist() == pytest.approx([0.0, 1.0, 1.0])
    assert tonemap(np.array([0.18]))[0] == pytest.approx(0.4613561, abs=1e-6)
    assert tonemap(np.array([0.5]), exposure=1)[0] == pytest.approx(1.0)


def test_masks_select_pixels():
    test = IMG.copy()
    test[:, :10] += 1.0                     # error only in the left half
    left = np.zeros(IMG.shape[:2], bool)
    left[:, :10] = True
    rows = {r.mask: r for r in evaluate(test, IMG, {"left": left, "right": ~left}, ["rmse"])}
    assert rows["left"].value == pytest.approx(1.0) and rows["right"].value == 0.0
    assert rows["left"].pixels == left.sum()
    empty = evaluate(test, IMG, {"none": np.zeros_like(left)}, ["rmse"])[0]
    assert empty.pixels == 0 and math.isnan(empty.value)


def test_standard_masks_split_glossy_by_onscreen_share():
    glossy = np.array([[True, True, False]])
    masks = standard_masks(glossy, np.array([[0.9, 0.2, 1.0]]))
    assert masks["onscreen"].tolist() == [[True, False, False]]
    assert masks["offscreen"].tolist() == [[False, True, False]]
    assert masks["all"].all()


def test_noise_floor_is_reported_and_flags_errors_below_it():
    var = np.full(IMG.shape, 1e-2)
    noisy = IMG + 1e-3
    row = metric("rmse", noisy, IMG, variance=var)
    assert row.noise_floor == pytest.approx(0.1)
    assert row.below_noise
    assert not metric("rmse", IMG + 1.0, IMG, variance=var).below_noise
    floor = metric("relmse", noisy, IMG, variance=var).noise_floor
    assert floor == pytest.approx(np.mean(1e-2 / (IMG ** 2 + RELMSE_EPS)))


@pytest.mark.parametrize("name", list(METRICS))
def test_nan_input_is_a_clear_error(name):
    bad = IMG.copy()
    bad[3, 4, 1] = np.nan
    with pytest.raises(SSCTError, match="test image has 1 NaN/Inf pixel"):
        metric(name, bad, IMG)
    with pytest.raises(SSCTError, match="reference image has 1 NaN/Inf"):
        metric(name, IMG, bad)


def test_shape_mismatch_and_unknown_metric():
    with pytest.raises(SSCTError, match="must both be HxWx3"):
        metric("flip-hdr", IMG[:8], IMG)     # would otherwise reach flip's sys.exit
    with pytest.raises(SSCTError, match="unknown metric 'mse'"):
        metric("mse", IMG, IMG)


def test_flip_keeps_its_parameters_and_map():
    row = metric("flip-hdr", IMG * 1.2, IMG)
    assert {"ppd", "startExposure", "stopExposure", "tonemapper"} <= set(row.parameters)
    fmap = flip_map(IMG * 1.2, IMG)
    assert fmap.shape == IMG.shape[:2] and fmap.mean() == pytest.approx(row.value)


def test_cli_metrics_json(tmp_path):
    rgb = {c: IMG[..., i] for i, c in enumerate("RGB")}
    write_exr(tmp_path / "ref.exr", {**rgb, "glossy": np.ones(IMG.shape[:2]),
                                     "onscreen": np.ones(IMG.shape[:2])})
    write_exr(tmp_path / "test.exr", {c: v * 1.1 for c, v in rgb.items()})
    r = subprocess.run([sys.executable, "-m", "ssct_drjit.cli", "metrics", "test.exr", "ref.exr",
                        "--mask", "glossy", "--json"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    assert {row["metric"] for row in rows} == set(METRICS) and {row["mask"] for row in rows} == {"glossy"}
    bad = subprocess.run([sys.executable, "-m", "ssct_drjit.cli", "metrics", "test.exr", "nope.exr"],
                         cwd=tmp_path, capture_output=True, text=True)
    assert bad.returncode == 2 and "nope.exr: no such file" in bad.stderr


def test_base_moves_perceptual_metrics_to_the_composite():
    base = np.full(IMG.shape, 0.5)
    test = IMG * 1.1
    plain, comp = metric("flip-hdr", test, IMG), metric("flip-hdr", test, IMG, base=base)
    assert plain.parameters["image"] == "reflection" and comp.parameters["image"] == "composite"
    assert comp.value == pytest.approx(metric("flip-hdr", base + test, base + IMG).value)
    assert metric("relmse", test, IMG, base=base).value == metric("relmse", test, IMG).value
    with pytest.raises(SSCTError, match="base image"):
        metric("ssim", test, IMG, base=base[:4])


def test_evaluate_computes_each_map_once_and_reuses_the_floor_maps(monkeypatch):
    """One FLIP map per test image for all masks, the re-noised floor's map once per reference;
    the rows equal `metric`'s, mask by mask."""
    import flip_evaluator
    calls = []
    real = flip_evaluator.evaluate
    monkeypatch.setattr(flip_evaluator, "evaluate", lambda *a, **k: calls.append(1) or real(*a, **k))
    var, base = np.full(IMG.shape, 1e-2), np.full(IMG.shape, 0.3)
    masks = {"left": np.zeros(IMG.shape[:2], bool), "all": None, "empty": np.zeros(IMG.shape[:2], bool)}
    masks["left"][:, :10] = True
    cache = {}
    rows = evaluate(IMG * 1.2, IMG, masks, ["flip-hdr", "relmse"], variance=var, base=base, floor_maps=cache)
    assert len(calls) == 2 and len(cache) == 1          # the test's map and the floor's, for 3 masks
    again = evaluate(IMG * 0.9, IMG, masks, ["flip-hdr"], variance=var, base=base, floor_maps=cache)
    assert len(calls) == 3                               # the floor came from the cache
    assert [(r.mask, r.metric) for r in rows] == [(k, m) for k in masks for m in ("flip-hdr", "relmse")]
    for r in rows + again:
        if r.mask == "empty":
            assert r.pixels == 0 and math.isnan(r.value)
            continue
        test = IMG * (1.2 if r in rows else 0.9)
        one = metric(r.metric, test, IMG, masks[r.mask], r.mask, variance=var, base=base)
        assert (r.value, r.noise_floor, r.pixels) == (one.value, one.noise_floor, one.pixels)


def test_every_metric_is_declared_once_and_the_sets_come_from_the_records():
    """A metric is one `Metric` record: its better direction, perceptual flag, headline and
    default place; METRICS, HIGHER_IS_BETTER, PERCEPTUAL, HEADLINE_METRICS and DEFAULT_METRICS
    are read from the records (pipeline's default is the same tuple)."""
    from ssct_drjit.measure import metrics as M
    from ssct_drjit.pipeline import DEFAULT_METRICS
    names = [m.name for m in M.METRIC_RECORDS]
    assert len(names) == len(set(names)) and list(M.METRICS) == names
    assert M.HIGHER_IS_BETTER == {m.name for m in M.METRIC_RECORDS if m.higher_is_better} == {"psnr", "ssim"}
    assert M.HEADLINE_METRICS == ("relmse", "flip-hdr")
    assert DEFAULT_METRICS is M.DEFAULT_METRICS and set(DEFAULT_METRICS) == set(names)
    assert DEFAULT_METRICS[:2] == M.HEADLINE_METRICS
    assert all(m.help for m in M.METRIC_RECORDS)
