"""Golden outputs (tests/golden.npz): the tracer's reflection, confidence, hits and steps per CI
case at 64x48, traced on the committed inputs (tests/data/golden_inputs.npz: no Mitsuba call,
`no_mitsuba` makes every render fail), against the stored ones within tolerances measured from
float32 noise (`ssct_drjit.ci.golden`). Run alone: `pytest tests/test_golden.py` (or `-m golden`).

A failing case writes golden_new.exr, golden_old.exr and golden_diff.exr (with the flipped
pixels) to artifacts/thresholds/<case>/ and names them. `ssct thresholds update` rewrites the
file and prints which cases changed and by how much."""
import os
from pathlib import Path

import pytest

import ssct_drjit

mi = ssct_drjit.use_variant()

from ssct_drjit.ci import golden  # noqa: E402

pytestmark = pytest.mark.golden
ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "artifacts" / "thresholds"
GOLDEN_FILE = ROOT / golden.REPO_FILE
META, GOLDEN = golden.load(GOLDEN_FILE)
LOOP_MODE = os.environ.get("SSCT_TEST_LOOP_MODE", "symbolic")
CASES = golden.cases()
INPUTS = golden.inputs_file()


def test_golden_outputs_were_recorded_with_todays_defaults():
    """The golden outputs hold for the TraceParams defaults they were traced with; a changed
    default must be re-recorded (and explained) even where no case exercises it."""
    changed = golden.changed_defaults(META)
    assert not changed, ("TraceParams defaults changed since tests/golden.npz was recorded: "
                         + "; ".join(changed) + " (rerun `ssct thresholds update` and review)")


def test_golden_file_covers_every_case():
    assert set(GOLDEN) == {c.id for c in CASES}, sorted(set(GOLDEN) ^ {c.id for c in CASES})
    assert META["res"] == f"{golden.GOLDEN_RES[0]}x{golden.GOLDEN_RES[1]}"
    tol = META["tolerance"]
    assert set(tol["cases"]) == set(GOLDEN), "every case has its measured allowance"
    assert any(s.startswith("target ") for s in tol["sources"]), \
        "the allowances were measured across LLVM targets (ssct thresholds update --golden-only)"
    for cid, a in tol["cases"].items():
        assert a["flips"] >= golden.FLIP_FLOOR and a["ratio"] >= golden.RATIO_FLOOR, cid
        assert len(a["over"]) == len(golden.LEVELS) and min(a["over"]) >= golden.PX_FLOOR, cid
    assert os.path.getsize(GOLDEN_FILE) < 4 * 2 ** 20        # small enough for the repo


def test_committed_inputs_cover_every_case_and_are_the_ones_recorded():
    """tests/data/golden_inputs.npz holds every case's GBuffer (second layer, probe), small
    enough for the repository, and is the file the golden outputs were traced on."""
    from ssct_drjit.ci import case_inputs
    case_inputs.check_covers(INPUTS, CASES, golden.GOLDEN_RES)
    meta, store = case_inputs.load(INPUTS)
    assert META["inputs"] == {"file": INPUTS.name, "date": meta["date"], "cpu": meta["cpu"]}, \
        "golden.npz was traced on other inputs: rerun `ssct thresholds update`"
    assert os.path.getsize(INPUTS) < 4 * 2 ** 20
    for fid, fi in store.items():
        assert {"spec", "scene"} <= set(fi.keys) and fi.keys["scene"] == fi.gbuffer.scene["hash"], fid
        assert (fi.probe is not None) == ("probe" in fi.keys), fid


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_golden(case, no_mitsuba):
    if META.get("variant") and mi.variant() != META["variant"]:
        pytest.skip(f"golden outputs were recorded on {META['variant']}, this run is {mi.variant()}")
    new = golden.trace_case(case, mode=LOOP_MODE)
    d = golden.compare(case.id, new, GOLDEN[case.id], META["tolerance"])
    if not d.ok:
        paths = golden.write_artifacts(ARTIFACTS / case.id, new, GOLDEN[case.id])
        pytest.fail(d.line() + "; wrote " + ", ".join(str(p) for p in paths))


def test_compare_sees_a_two_percent_scale_and_a_moved_hit():
    """The comparison itself: 0.98 x the reflection fails, an identical copy passes, and hits
    moved by a pixel count as flips."""
    import numpy as np
    case = CASES[0]
    old = GOLDEN[case.id]
    assert golden.compare(case.id, {k: v.copy() for k, v in old.items()}, old, META["tolerance"]).ok
    scaled = {**old, "reflection": old["reflection"] * np.float32(0.98)}
    d = golden.compare(case.id, scaled, old, META["tolerance"])
    assert not d.ok and d.over > 0 and abs(d.mean_ratio - 0.98) < 1e-4
    # one pixel changed by 5% in the steadiest case: beyond its allowance at that level
    steady = min(CASES, key=lambda c: sum(META["tolerance"]["cases"][c.id]["over"]))
    old = GOLDEN[steady.id]
    allow = META["tolerance"]["cases"][steady.id]["over"][golden.LEVELS.index(1e-2)]
    lit = np.argwhere((old["confidence"] > 0) & (old["reflection"].max(-1) > 1e-3))[: allow + 1]
    bumped = old["reflection"].copy()
    bumped[lit[:, 0], lit[:, 1]] *= np.float32(1.05)
    d = golden.compare(steady.id, {**old, "reflection": bumped}, old, META["tolerance"])
    assert len(lit) == allow + 1 and not d.ok, d.line()
    hit = old["confidence"] > 0
    moved = {**old, "hit_u": np.where(hit, old["hit_u"] + 1.0, old["hit_u"]).astype(np.float32)}
    d = golden.compare(case.id, moved, old, META["tolerance"])
    assert d.flipped == int(hit.sum()) and (d.ok == (d.flipped <= d.max_flips))


def test_an_update_of_some_cases_keeps_the_others_outputs_and_allowances(tmp_path, monkeypatch):
    """`ssct thresholds update --golden-only --filter F` re-measures F's cases only: the other
    cases keep their outputs and their measured allowances (not the floors)."""
    import numpy as np
    a, b = CASES[0], CASES[1]
    path = tmp_path / "golden.npz"
    golden.save(path, {a.id: GOLDEN[a.id], b.id: GOLDEN[b.id]},
                {**META, "tolerance": {**META["tolerance"], "cases": {
                    a.id: META["tolerance"]["cases"][a.id], b.id: {"marker": 1}}}})
    one = {"max_rel": 0.5, "max_flips": 1, "max_over": [9, 0, 0, 0, 0], "max_ratio": 0.0, "cases_differing": 1}
    new_tol = {**META["tolerance"], "cases": {a.id: META["tolerance"]["cases"][a.id]},
               "measured": {"target x": one}}
    monkeypatch.setattr(golden, "measure_tolerance", lambda cl, inputs, progress: (new_tol, {a.id: GOLDEN[a.id]}))
    golden.update(path, case_list=[a], render=False)
    meta, out = golden.load(path)
    assert set(out) == {a.id, b.id}
    assert all(np.array_equal(out[b.id][k], GOLDEN[b.id][k]) for k in GOLDEN[b.id])
    assert meta["tolerance"]["cases"][b.id] == {"marker": 1}
    # the summary per source covers both sets (the old file's sources kept, the new one added)
    assert set(meta["tolerance"]["measured"]) == set(META["tolerance"]["measured"]) | {"target x"}
    assert meta["tolerance"]["measured"]["target x"] == one
    assert meta["tolerance"]["sources"] == sorted(meta["tolerance"]["measured"])
