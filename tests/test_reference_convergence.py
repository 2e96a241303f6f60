"""A reference that stopped at its spp cap above its target noise is flagged (issue 38, item 4):
summary.json, the run page and stderr of `ssct run`, sweep rows, report and gate verdicts."""
import json
import os
import xml.etree.ElementTree as ET
from types import SimpleNamespace

import pandas as pd
import pytest

from ssct_drjit.reference import status as R

UNCONVERGED_INFO = {"noise_level": 0.0735, "target_rel_error": 0.05, "converged": False, "spp": 4096,
                    "spp_mean": 4096.0, "glossy_pixels": 100, "params": {"spp_max": 4096, "target_rel_error": 0.05}}
CONVERGED_INFO = {**UNCONVERGED_INFO, "noise_level": 0.049, "converged": True, "spp": 1024}
LINE = "reference did not converge: noise 0.0735 > target 0.05 at the spp cap 4096; raise --spp-max or the target"
# a reference forced unconverged / converged at 16x12: cap 8 spp against a 1e-4 target, or a target of 0.9
UNCONVERGED_FLAGS = ["--target-rel-error", "0.0001", "--spp-max", "8", "--spp-batch", "4", "--min-batches", "2"]
CONVERGED_FLAGS = ["--target-rel-error", "0.9", "--spp-max", "64", "--spp-batch", "4", "--min-batches", "2"]
RUN = ["run", "spheres", "--res", "16x12", "--spp", "2", "--albedo-spp", "4", "--full-spp", "0"]


def test_status_and_the_warning_line():
    st = R.status(UNCONVERGED_INFO)
    assert st == {"noise_level": 0.0735, "target": 0.05, "spp": 4096, "spp_mean": 4096.0, "spp_cap": 4096,
                  "converged": False}
    assert R.warning(st) == LINE
    assert R.warning(R.status(CONVERGED_INFO)) is None
    assert R.status({})["converged"] is None and R.warning(R.status({})) is None      # no record: unknown
    old = {k: v for k, v in UNCONVERGED_INFO.items() if k != "converged"}             # from noise and target
    assert R.status(old)["converged"] is False
    assert R.status({**UNCONVERGED_INFO, "glossy_pixels": 0, "noise_level": None})["converged"] is True
    both = R.combined([R.status(CONVERGED_INFO), st])
    assert both["converged"] is False and both["noise_level"] == 0.0735
    assert R.warning(both).startswith("1 of 2 references did not converge: noise 0.0735")
    assert R.combined([R.status(CONVERGED_INFO), R.status({})])["converged"] is None
    assert R.mark("Gaussian", True) == "Gaussian (reference unconverged)" and R.mark("MIP", False) == "MIP"


def _summary(info):
    st = R.status(info)
    return {"scene": "s", "res": [16, 12], "glossy_pixels": 10, "overrides": {}, "reference": st,
            "warnings": [w for w in (R.warning(st),) if w], "timings": {}}


def _metric_rows():
    return [{"filter": f, "mask": "glossy", "metric": "relmse", "value": v, "noise_floor": 0.001, "pixels": 10}
            for f, v in (("mip", 0.2), ("gaussian", 0.1))]


@pytest.mark.parametrize("info,warned", [(UNCONVERGED_INFO, True), (CONVERGED_INFO, False)])
def test_run_page_warns_near_the_top_only_when_unconverged(tmp_path, info, warned):
    from ssct_drjit.report import scene_page
    page = scene_page(tmp_path, _summary(info), {}, _metric_rows()).read_text()
    assert (LINE.replace(">", "&gt;") in page) == warned
    if warned:
        assert page.index("did not converge") < page.index("glossy pixels")       # right under the title
    assert ("gaussian (reference unconverged)" in page) == warned                 # the winner says so
    assert page.count("<tr class=win>") == 2                # in the verdict and in the table


def test_run_prints_the_warning_to_stderr(monkeypatch, capsys, tmp_path):
    """`ssct run`'s last stderr line is the summary's warning (not only a progress bar's)."""
    import ssct_drjit.runpage as runpage
    from ssct_drjit.cli import main
    for info, warned in ((UNCONVERGED_INFO, True), (CONVERGED_INFO, False)):
        monkeypatch.setattr(runpage, "run_scene", lambda *a, _i=info, **k: (
            tmp_path / "index.html", {**_summary(_i), "metrics": [], "timings": {}}))
        assert main([*RUN, "-o", str(tmp_path / "o")]) == 0
        err = capsys.readouterr().err
        assert (err.strip().splitlines()[-1:] == [f"ssct: warning: {LINE}"]) == warned, err
        assert ("did not converge" in err) == warned


def _row(cid, scene, flt, value, converged=None):
    r = {"sweep": "t", "config_id": cid, "scene": scene, "roughness": 0.1, "width": 16, "height": 12, "filter": flt,
         "cone_mapping": "ggx-energy", "metric": "relmse", "value": value, "noise_floor": 0.001, "below_noise": False}
    for mask in ("onscreen", "offscreen"):
        yield {**r, "mask": mask} | ({} if converged is None else
                                     {"reference_converged": converged, "reference_noise": 0.07 if not converged else 0.01})


def test_old_and_new_row_files_make_one_table(tmp_path):
    """Row files without the columns (a sweep from before them, resumed) still load: unknown."""
    from ssct_drjit.sweeps import build_table
    (tmp_path / "rows").mkdir()
    for cid, conv in (("old", None), ("new", False), ("ok", True)):
        (tmp_path / "rows" / f"{cid}.json").write_text(json.dumps(list(_row(cid, "s", "mip", 0.1, conv))))
    df = pd.read_parquet(build_table(tmp_path))
    by = df.groupby("config_id").reference_converged.first()
    assert pd.isna(by["old"]) and by["new"] == False and by["ok"] == True     # noqa: E712
    assert df.reference_noise.isna().sum() == 2 and str(df.reference_converged.dtype) == "boolean"
    assert R.counts(df) == (6, 2, 2)


def test_report_verdicts_on_unconverged_references_say_so(tmp_path):
    from ssct_drjit.report import sweep_report
    from ssct_drjit.report.tables import filter_answer_md
    rows = [*_row("a", "bad", "mip", 0.2, False), *_row("b", "bad", "gaussian", 0.1, False),
            *_row("c", "good", "mip", 0.2, True), *_row("d", "good", "gaussian", 0.1, True)]
    md = filter_answer_md(pd.DataFrame(rows))
    assert "| bad | 0.1 | onscreen | 0.2 | 0.1 | 0.001 | Gaussian (reference unconverged) |" in md
    assert "| good | 0.1 | onscreen | 0.2 | 0.1 | 0.001 | Gaussian |" in md
    # per roughness: the good scene counts as Gaussian, the bad one apart
    assert "| 0.1 | onscreen | 0.2 | 0.1 | 1 | 0 | 1 | 2 |" in md and "on an unconverged reference" in md
    (tmp_path / "res").mkdir()
    pd.DataFrame(rows).to_parquet(tmp_path / "res" / "results.parquet")
    sweep_report(tmp_path / "res", tmp_path / "out", plots=False)
    readme = (tmp_path / "out" / "README.md").read_text()
    assert "References: 4 of 8 rows rest on a reference that stopped at its spp cap above its target noise" in readme
    assert "References: " in (tmp_path / "out" / "index.html").read_text()
    conv = [{**r, "reference_converged": True} for r in rows]
    pd.DataFrame(conv).to_parquet(tmp_path / "res" / "results.parquet")
    sweep_report(tmp_path / "res", tmp_path / "out", plots=False)
    readme = (tmp_path / "out" / "README.md").read_text()
    assert "References: 0 of 8 rows rest on" in readme and "unconverged" not in readme


def test_gate_results_on_an_unconverged_reference_say_so(tmp_path):
    from ssct_drjit.outside import gate
    res = [gate.Result("f1", "relmse", "glossy", 0.1, 0.2, False, "f1.exr", False),
           gate.Result("f2", "relmse", "glossy", 0.3, 0.2, False, "f2.exr", True)]
    assert res[0].state == "PASSED (reference unconverged)" and res[1].state == "FAILED"
    assert gate.summary(res) == "1 passed, 1 failed; 1 on an unconverged reference (f1)"
    gate.junit_xml(res, tmp_path / "j.xml")
    cases = ET.parse(tmp_path / "j.xml").getroot().find("testsuite").findall("testcase")
    assert cases[0].find("properties/property").get("value") == "unconverged" and cases[1].find("properties") is None
    exports = [SimpleNamespace(frame="f1", reference=SimpleNamespace(info=UNCONVERGED_INFO)),
               SimpleNamespace(frame="f2", reference=SimpleNamespace(info=CONVERGED_INFO))]
    assert gate.reference_warnings(exports) == [f"f1: {LINE}"]


SWEEP = dict(        # tests/sweep_configs.py's keywords
    metrics=["relmse"], masks=["onscreen", "offscreen"],
    grid={"roughness": [0.1], "filters": ["mip", "gaussian"], "res": ["16x12"]},
    gbuffer={"direct_spp": 2, "albedo_spp": 4},
    reference={"target_rel_error": 0.0001, "spp_max": 8, "spp_batch": 4, "min_batches": 2, "full_spp": 0})


def test_path_rows_and_verdicts_read_every_reference_of_the_path():
    from ssct_drjit.report.temporal import path_verdicts
    from ssct_drjit.sweeps import path_reference_columns
    ref = lambda info: SimpleNamespace(reference=SimpleNamespace(info=info))    # noqa: E731
    prepared = SimpleNamespace(frames=[ref(CONVERGED_INFO), ref(CONVERGED_INFO)],
                               second=[SimpleNamespace(info=CONVERGED_INFO), SimpleNamespace(info=UNCONVERGED_INFO)])
    assert path_reference_columns(prepared) == {"reference_converged": False, "reference_noise": 0.0735}
    prepared.second = None
    assert path_reference_columns(prepared) == {"reference_converged": True, "reference_noise": 0.049}
    t = {"mean": 0.1, "noise_floor": 0.001}
    summary = {"mip": {"glossy": {"temporal-relmse": t}}, "gaussian": {"glossy": {"temporal-relmse": {**t, "mean": 0.05}}}}
    assert path_verdicts(summary) == {"glossy": "Gaussian"}
    assert path_verdicts(summary, True) == {"glossy": "Gaussian (reference unconverged)"}


def test_sweep_rows_carry_the_reference_columns_and_resume(tmp_path, mi):
    """A reference forced unconverged: every row says so; a row file written before the columns
    (its config done) is not run again, and reads as unknown."""
    from ssct_drjit.report.tables import filter_answer_md
    from ssct_drjit.sweeps import run_sweep
    from ssct_drjit.sweeps import load_config
    from sweep_configs import write_sweep
    sweep = load_config(write_sweep(tmp_path, **SWEEP))
    out = tmp_path / "r"
    df = pd.read_parquet(run_sweep(sweep, out, cache_dir=tmp_path / "cache", progress=False, limit=1))
    assert len(df) and (df.reference_converged == False).all() and (df.reference_noise > 0.0001).all()  # noqa: E712
    first = out / "rows" / f"{sweep.configs[0].config_id}.json"
    old = [{k: v for k, v in r.items() if k not in R.COLUMNS} for r in json.loads(first.read_text())]
    first.write_text(json.dumps(old))
    df = pd.read_parquet(run_sweep(sweep, out, cache_dir=tmp_path / "cache", progress=False))
    by = df.groupby("config_id").reference_converged.first()
    assert pd.isna(by[sweep.configs[0].config_id]) and by[sweep.configs[1].config_id] == False  # noqa: E712
    assert json.loads(first.read_text()) == old                            # resumed: not run again
    assert R.counts(df) == (4, 2, 2)
    assert "unconverged" in filter_answer_md(df)


@pytest.mark.slow       # two `ssct run`s at 16x12 (~15 s each)
@pytest.mark.parametrize("flags,warned", [(UNCONVERGED_FLAGS, True), (CONVERGED_FLAGS, False)])
def test_run_of_a_forced_unconverged_reference(tmp_path, flags, warned):
    from cli_helpers import run_cli
    r = run_cli(*RUN, *flags, "-o", "OUT", cwd=tmp_path, env={**os.environ, "CI": "1"})
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "OUT" / "summary.json").read_text())
    ref = s["reference"]
    assert ref["converged"] is (not warned) and {"noise_level", "target", "spp", "spp_cap"} <= set(ref)
    page = (tmp_path / "OUT" / "index.html").read_text()
    if warned:
        assert ref["spp"] == ref["spp_cap"] == 8 and ref["target"] == 0.0001 and ref["noise_level"] > 0.0001
        line = f"reference did not converge: noise {ref['noise_level']:.3g} > target 0.0001 at the spp cap 8; " \
               "raise --spp-max or the target"
        assert s["warnings"] == [line] and r.stderr.strip().splitlines()[-1] == f"ssct: warning: {line}"
        assert line.replace(">", "&gt;") in page
    else:
        assert s["warnings"] == [] and "did not converge" not in r.stderr + page


def test_reference_command_warns_on_stderr(tmp_path, capsys, mi):
    """`ssct reference` at 16x12 forced unconverged: the line on stderr."""
    from ssct_drjit.cli import main
    assert main(["reference", "spheres", "--res", "16x12", "--full-spp", "0", *UNCONVERGED_FLAGS, "--cache-dir",
                 str(tmp_path / "cache"), "-o", str(tmp_path / "ref")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("ssct: warning: reference did not converge: noise ") and \
        err[-1].endswith("> target 0.0001 at the spp cap 8; raise --spp-max or the target"), err
    assert json.loads((tmp_path / "ref" / "reference.json").read_text())["converged"] is False
