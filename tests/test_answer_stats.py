"""report.stats: paired verdicts, the median ratio's bootstrap interval and the Wilcoxon test,
and the README's answer blocks built on them (unconverged frames left out and counted)."""
import numpy as np
import pandas as pd

from ssct_drjit.report import stats


def test_paired_verdict_needs_the_difference_beyond_both_standard_errors():
    assert stats.paired_verdict(1.0, 0.01, 1.1, 0.01, ("G", "M")) == "G"
    assert stats.paired_verdict(1.1, 0.01, 1.0, 0.01, ("G", "M")) == "M"
    assert stats.paired_verdict(1.0, 0.03, 1.1, 0.03, ("G", "M")) == "undecided"     # 0.1 < 1.96 x 0.06
    assert stats.paired_verdict(float("nan"), 0.0, 1.0, 0.0) == "-"


def test_across_decides_only_when_the_interval_excludes_one():
    rng = np.random.default_rng(3)
    b = rng.uniform(1, 2, 12)
    better = stats.across(0.8 * b * rng.uniform(0.95, 1.05, 12), b, ("G", "M"))
    assert better.answer == "G" and better.high < 1 and better.n == 12 and better.p < 0.05
    worse = stats.across(1.3 * b, b, ("G", "M"))
    assert worse.answer == "M" and worse.low > 1
    mixed = stats.across(b * np.r_[[0.8] * 6, [1.2] * 6], b, ("G", "M"))
    assert mixed.answer == "undecided" and mixed.low < 1 < mixed.high
    assert stats.across([0.5, 0.5], [1, 1]).answer == "undecided"        # too few frames
    assert stats.across([], []).n == 0
    # reproducible: the bootstrap's seed is fixed
    assert stats.across(0.8 * b, b) == stats.across(0.8 * b, b)


def _filters_table(converged):
    rows = []
    for i, scene in enumerate(["a", "b", "c", "d", "e"]):
        for f, v in (("mip", 1.0 + 0.1 * i), ("gaussian", 0.7 + 0.1 * i)):
            rows.append({"scene": scene, "roughness": 0.1, "filter": f, "metric": "relmse", "mask": "glossy",
                         "cone_mapping": "ggx-energy", "method": "ssct", "march": "growing", "value": v,
                         "noise_floor": 1e-4, "budget_screen_relmse": 0.0, "budget_march_relmse": 0.0,
                         "budget_cone_relmse": v, "budget_fade_relmse": 0.0, "budget_total_relmse": v,
                         "budget_exact_noise_floor": 1e-5, "budget_cone_relmse_se": 0.01,
                         "budget_total_relmse_se": 0.01, "reference_converged": converged(scene),
                         "reference_noise": 0.02, "code_version": "t"})
    return pd.DataFrame(rows)


def test_filter_verdicts_mark_unconverged_frames_and_judge_by_z():
    from ssct_drjit.report.answers import filter_verdicts
    v = filter_verdicts(_filters_table(lambda s: s != "e"))
    assert list(v.converged) == [True, True, True, True, False]
    assert set(v.cone) == {"Gaussian"}
    v2 = filter_verdicts(_filters_table(lambda s: None))      # no record: not known to converge
    assert not v2.converged.any()


def test_answer_leaves_out_and_counts_unconverged_frames(tmp_path, monkeypatch):
    from ssct_drjit.report import answers as docs
    tables = {"filters": _filters_table(lambda s: s not in ("d", "e"))}
    monkeypatch.setattr(docs, "_rows", lambda root, report: tables[report])
    monkeypatch.setattr(docs, "_methods_answer", lambda root: [])
    text = docs.answer(tmp_path)
    row = next(line for line in text.splitlines() if line.startswith("| 0.1 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1:3] == ["3", "2"]                           # 3 frames kept, 2 left out
    # three frames, all to the Gaussian: the exact Wilcoxon p is 0.25, so still undecided
    assert cells[4:6] == ["0.25", "undecided"]
    assert "3 of 5 (2 left out)" in text
