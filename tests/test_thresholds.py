"""CI metric thresholds (tests/thresholds.toml): one test per entry, plus a guard on the reference.

Each entry is measured exactly as `ssct thresholds update` measured its baseline
(`ssct_drjit.ci.thresholds.measure_case`), on the committed inputs it measured it on
(tests/data/threshold_inputs.npz: GBuffer, probe and the reference of every baseline seed; no
Mitsuba call, `no_mitsuba` makes every render fail). A failing entry writes
the SSCT image, the reference, the error and the HDR-FLIP map as EXRs to
artifacts/thresholds/<case>/ and names them in the message.
"""
import os
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

import ssct_drjit

mi = ssct_drjit.use_variant()

from ssct_drjit.ci import thresholds as th  # noqa: E402
from ssct_drjit.base.exr import write_exr  # noqa: E402
from ssct_drjit.measure.metrics import flip_map  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "artifacts" / "thresholds"
THRESHOLDS = ROOT / th.REPO_FILE
META, ENTRIES = th.load(THRESHOLDS)


# the reference fields added after the file's settings were recorded (issue 25; issue 48's
# `estimator`), at the values that reproduce the reference before them
PRE_ISSUE_25 = {"adaptive": False, "sampler": "independent", "direct_samples": 1, "estimator": "direct"}


def test_thresholds_file_covers_every_case_and_matches_the_ci_settings():
    """The file is not stale: every built-in scene x filter x bucket has an entry, and it was
    measured with the settings the CI run uses."""
    want = {c.id for c in th.cases()}
    have = [th.entry_case(e).id for e in ENTRIES]
    assert len(have) == len(set(have)), "duplicate entries"
    assert set(have) == want, (sorted(want - set(have)), sorted(set(have) - want))
    assert META["res"] == f"{th.CI_RES[0]}x{th.CI_RES[1]}"
    assert META["gbuffer_spp"] == th.gbuffer_settings().direct_spp and META["mask"] == th.MASK
    from dataclasses import asdict
    # a file from before a ReferenceParams field existed was measured with its value's equivalent
    # (the CI_REFERENCE comment); every recorded field must match
    params = asdict(th.reference_params())
    assert META["reference"] == {k: params[k] for k in META["reference"]}, (META["reference"], params)
    assert set(params) - set(META["reference"]) <= set(PRE_ISSUE_25), set(params) - set(META["reference"])
    assert all(params[k] == v for k, v in PRE_ISSUE_25.items() if k not in META["reference"])
    assert len(META["seeds"]) >= 2 and th.reference_params().seed in META["seeds"]
    for e in ENTRIES:
        for m in th.METRICS:
            assert f"{th._key(m)}_baseline" in e and f"{th._key(m)}_sd" in e, e
    for e in ENTRIES:
        assert e["roughness"] == th.BUCKETS.get(e["bucket"]), e


def _write_artifacts(m, case_id) -> list[Path]:
    out = ARTIFACTS / case_id
    test, ref = m["result"].reflection, m["reference"].radiance
    err = np.abs(test.astype(np.float64) - ref)
    rgb = lambda a: {c: a[..., i] for i, c in enumerate("RGB")}  # noqa: E731
    return [write_exr(out / "ssct.exr", {**rgb(test), "confidence": m["result"].confidence}),
            write_exr(out / "reference.exr", {**rgb(ref), **{f"variance.{c}": m["reference"].variance[..., i]
                                                             for i, c in enumerate("RGB")}}),
            write_exr(out / "error.exr", rgb(err)),
            write_exr(out / "flip.exr", {"Y": flip_map(m["base"] + test, m["base"] + ref).astype(np.float32)})]


LOOP_MODE = os.environ.get("SSCT_TEST_LOOP_MODE", "symbolic")
REPORT = ARTIFACTS / "summary.md"
_REPORT_ROWS: list[str] = []


@pytest.fixture(scope="module", autouse=True)
def _summary():
    """artifacts/thresholds/summary.md: every case better or worse than its baseline."""
    yield
    if _REPORT_ROWS:
        REPORT.parent.mkdir(parents=True, exist_ok=True)
        REPORT.write_text(f"# Threshold cases, reference seed {th.ci_seed()}, loop mode {LOOP_MODE}\n\n"
                          "| case | metric | value | baseline (mean over seeds) | sd | threshold | verdict |\n"
                          "|---|---|---|---|---|---|---|\n" + "\n".join(_REPORT_ROWS) + "\n")


def _verdict(value, base, sd) -> str:
    """better / worse than the baseline by more than 2 sd of the seed spread, else same."""
    if value < base - 2 * sd - 1e-12:
        return "better"
    if value > base + 2 * sd + 1e-12:
        return "worse"
    return "same"


def test_committed_inputs_cover_every_entry_and_are_the_ones_measured():
    from ssct_drjit.ci import case_inputs
    inputs = th.inputs_file()
    case_inputs.check_covers(inputs, [th.entry_case(e) for e in ENTRIES], th.CI_RES, META["seeds"])
    meta, _ = case_inputs.load(inputs)
    assert META["inputs"] == {"file": inputs.name, "cpu": meta["cpu"], "date": meta["date"]}, \
        "thresholds.toml was measured on other inputs: rerun `ssct thresholds update`"
    assert os.path.getsize(inputs) < 8 * 2 ** 20


@pytest.mark.parametrize("entry", ENTRIES, ids=[th.entry_case(e).id for e in ENTRIES])
def test_threshold(entry, no_mitsuba):
    case = th.entry_case(entry)
    m = th.measure_case(case, seed=th.ci_seed(), mode=LOOP_MODE)
    for name, value in m["values"].items():
        k = th._key(name)
        _REPORT_ROWS.append(f"| {case.id} | {name} | {value:.5g} | {entry[k + '_baseline']:.5g} | "
                            f"{entry[k + '_sd']:.3g} | {entry[k]:.5g} | "
                            f"{_verdict(value, entry[k + '_baseline'], entry[k + '_sd'])} |")
    over = {name: (value, entry[th._key(name)]) for name, value in m["values"].items()
            if not value <= entry[th._key(name)]}
    if over:
        paths = _write_artifacts(m, case.id)
        detail = ", ".join(f"{k} {v:.5g} > {t:.5g}" for k, (v, t) in over.items())
        pytest.fail(f"{case.id}: {detail}; wrote " + ", ".join(str(p) for p in paths))


# --------------------------------------------------------------------------- the reference itself


def z_test(a, va, b, vb, dof, alpha=0.01):
    """Per-pixel two-sided test of mean a == mean b (variances of the means va, vb) with a
    Sidak-corrected family-wise significance alpha. Returns (min p, per-test significance, n)."""
    var = va + vb
    tested = var > 0
    # zero variance on both sides (delta lobes, black pixels): the values must agree exactly
    assert np.array_equal(a[~tested], b[~tested])
    t = (a[tested] - b[tested]) / np.sqrt(var[tested])
    p = 2 * stats.t.sf(np.abs(t), dof)
    n = int(tested.sum())
    return float(p.min()), 1 - (1 - alpha) ** (1 / max(n, 1)), n


@pytest.mark.slow       # reference renders / Dask infrastructure: `make test-all` (CI) runs it
def test_reference_agrees_with_itself_at_another_seed():
    """mirror-wall at GGX alpha 0.3, 16 batches of 32 samples, seeds 1 and 2.

    Why this is sound: the batch means' spread is the per-pixel variance estimate. GGX sends
    ~alpha^2 of its samples below the horizon (weight 0); at alpha = 0.3 that is ~9%, about 3
    samples in every 32-sample batch, so each batch mean sees those events and is close to
    normal (at alpha 0.02 a batch would almost never see one and the spread would
    underestimate the variance). With 16 batches per side the variance estimates carry 15
    degrees of freedom each; a t-distribution with dof = 15 (the smaller side's, conservative
    against Welch's ~30) accounts for that. Sidak over every tested pixel and channel (valid
    under independence and positive dependence). The same test must reject a 50% bias
    (per-pixel relative noise is ~11% per side at 512 spp, so smaller biases hide per pixel)."""
    from ssct_drjit.gbuffer import render_gbuffer
    from ssct_drjit.reference import ReferenceParams, render_reference
    from ssct_drjit.scenes import load_scene
    loaded = load_scene("mirror-wall", roughness=0.3)
    g = render_gbuffer(loaded, *th.CI_RES, direct_spp=1, albedo_spp=1)
    refs = [render_reference(loaded, g, ReferenceParams(spp_batch=32, min_batches=16, spp_max=512,
                                                        target_rel_error=1e-9, full_spp=0, seed=s))
            for s in (1, 2)]
    assert all(r.info["batches"] == 16 for r in refs)
    a, b = refs
    m = g.glossy_mask
    assert m.sum() > 100
    p_min, per_test, n = z_test(a.radiance[m], a.variance[m], b.radiance[m], b.variance[m], dof=15)
    assert n > 100
    assert p_min >= per_test, f"reference differs from itself beyond its noise: min p {p_min:.3g} < {per_test:.3g}"
    p_bias, per_test, _ = z_test(1.5 * a.radiance[m], 2.25 * a.variance[m], b.radiance[m], b.variance[m], dof=15)
    assert p_bias < per_test, "the test cannot see a 50% bias"


@pytest.mark.slow       # ~95 s: renders the references of 3 seeds x 4 frames into an empty cache
def test_update_command_writes_a_readable_file_atomically(tmp_path):
    """`ssct thresholds update` through the CLI's own parser."""
    from ssct_drjit.cli import build_parser
    parser = build_parser()
    out = tmp_path / "t.toml"
    args = parser.parse_args(["thresholds", "update", "-o", str(out), "--scene", "mirror-wall",
                              "--filter", "mip", "--sigmas", "2", "--seeds", "0", "1", "2", "--no-golden",
                              "--inputs", str(tmp_path / "data")])
    assert args.func(args) == 0
    meta, entries = th.load(out)
    assert [th.entry_case(e).id for e in entries] == [f"mirror-wall-{b}-mip{m}" for b in th.BUCKETS
                                                      for m in ("", "-hiz")] + [
        "mirror-wall-medium-mip-probe", "mirror-wall-medium-mip-sssr", "mirror-wall-medium-mip-edge",
        "mirror-wall-medium-mip-layers2"]
    assert meta["sigmas"] == 2 and meta["seeds"] == [0, 1, 2] and meta["code_version"]
    for e in entries:        # threshold = mean + 2 sd + noise floor, rounded up
        for m in th.METRICS:
            k = th._key(m)
            assert e[k] >= e[f"{k}_baseline"] + 2 * e[f"{k}_sd"] and e[f"{k}_sd"] >= 0
    head = out.read_text().splitlines()[:4]
    assert head[1].startswith("# Written by: ssct thresholds update --sigmas 2")
    assert "Date:" in head[2] and "code version:" in head[2]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data", "t.toml"]      # no temporary left
    assert sorted(p.name for p in (tmp_path / "data").iterdir()) == ["threshold_inputs.npz"]
    committed = {th.entry_case(e).id: e for e in ENTRIES}
    for e in entries:      # the same measurement as the committed baseline, over fewer seeds
        c = committed[th.entry_case(e).id]
        assert abs(e["relmse_baseline"] - c["relmse_baseline"]) <= 3 * c["relmse_sd"] + 1e-9


def test_an_update_of_one_scene_keeps_the_other_entries(tmp_path):
    """`ssct thresholds update --scene S --keep-inputs`: S's entries are measured again on the
    committed inputs, every other entry stays as it was."""
    out = tmp_path / "t.toml"
    out.write_text(THRESHOLDS.read_text())
    th.update(out, scenes=["mirror-wall"], filters=["mip"], render=False, targets=[])
    _, entries = th.load(out)
    new = {th.entry_case(e).id: e for e in entries}
    old = {th.entry_case(e).id: e for e in ENTRIES}
    assert set(new) == set(old)
    redone = {c.id for c in th.cases(["mirror-wall"], ["mip"])}
    for cid, e in new.items():
        if cid not in redone:
            assert e == old[cid], cid
        else:       # the same inputs, seeds and code: the same baseline, within what another LLVM target moves it
            rel = 2 * old[cid]["relmse_targets"] + 1e-6
            assert e["relmse_baseline"] == pytest.approx(old[cid]["relmse_baseline"], rel=rel), cid
