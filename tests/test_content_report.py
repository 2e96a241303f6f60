"""The per-content filter answer (report.tables.content_answer_md) and the scene contact sheet."""
import numpy as np
import pandas as pd
import pytest

from ssct_drjit.report.tables import content_answer_md


def _rows(content, scene, alpha, filt, part, dist, total):
    base = dict(metric="relmse", mask="glossy", cone_mapping="ggx-energy", method="ssct", march="growing",
                fallback="none", layers=1, depth_filter="plain", content=content, scene=scene,
                roughness=alpha, filter=filt, budget_cone_relmse=part, budget_cone_vs_exact_relmse=dist,
                budget_total_relmse=total, budget_exact_noise_floor=1e-5, noise_floor=1e-5,
                budget_screen_relmse=0.0, budget_march_relmse=0.0, budget_fade_relmse=0.0,
                reference_converged=True)
    return base


def test_content_answer_gives_each_class_its_median_ratio_and_says_whether_it_moves():
    rows = []
    for scene, content, g in (("a", "flat", 1.0), ("b", "flat", 0.98), ("c", "textured", 0.6), ("d", "textured", 0.7)):
        rows.append(_rows(content, scene, 0.1, "mip", 0.02, 0.04, 0.1))
        rows.append(_rows(content, scene, 0.1, "gaussian", 0.02 * g, 0.04 * g, 0.1 * g))
    md = content_answer_md(pd.DataFrame(rows))
    assert "| flat | 0.1 | gaussian | 2 | 0.990 | 0.990 | 0.990 |" in md
    assert "| textured | 0.1 | gaussian | 2 | 0.650 | 0.650 | 0.650 |" in md
    # two frames a class: no interval, so the rows cannot tell (issue 49: an answer is a statistic)
    assert "cannot tell whether the answer moves" in md
    assert content_answer_md(pd.DataFrame(rows).drop(columns=["content"])) == ""


def test_the_content_answer_moves_only_when_class_intervals_part_and_leaves_unconverged_frames_out():
    rng = np.random.default_rng(4)
    rows = []
    for content, centre in (("flat", 0.99), ("textured", 0.6)):
        for k in range(6):
            g = centre + rng.uniform(-0.02, 0.02)
            rows.append(_rows(content, f"{content}{k}", 0.1, "mip", 0.02, 0.04, 0.1))
            rows.append(_rows(content, f"{content}{k}", 0.1, "gaussian", 0.02 * g, 0.04 * g, 0.1 * g))
    md = content_answer_md(pd.DataFrame(rows))
    assert "The answer moves with content: the intervals of flat and textured do not overlap." in md
    assert "(0 left out)" in md
    rows[-1]["reference_converged"] = False                      # one textured frame's reference missed
    md = content_answer_md(pd.DataFrame(rows))
    assert "(1 left out)" in md
    # the table's medians too: textured over its 5 converged scenes, the pair left out is counted
    assert "| textured | 0.1 | gaussian | 5 |" in md and "(1 (frame, filter) pair left out)" in md
    same = [r for r in rows if r["content"] == "flat"] + [dict(r, content="textured", scene=r["scene"] + "x")
                                                           for r in rows if r["content"] == "flat"]
    assert "cannot tell whether the answer moves" in content_answer_md(pd.DataFrame(same))


@pytest.mark.slow       # two scenes rendered: `make test-all` (CI) runs it
def test_contact_sheet_tiles_each_scene_with_its_label(mi, tmp_path):
    from ssct_drjit.report.scene_sheet import COLUMNS, contact_sheet, library_md
    sheet, skipped = contact_sheet((32, 24), names=["spheres", "gallery"])
    assert sheet.shape == (24, 32 * COLUMNS, 3) and sheet.dtype == np.uint8 and not skipped
    assert sheet[:, :64].std() > 10 and sheet[:, 64:].max() == 0      # two tiles, the rest blank
    md = library_md("scenes.png", (32, 24), [])
    assert "| gallery | textured | content |" in md and "CC0" in md and "/work" not in md


def test_the_budget_plot_leaves_out_frames_on_unconverged_references(tmp_path):
    """The budget figure's medians over scenes are those of the converged frames alone (as if the
    others were not swept), and the figure says how many it left out (reports/content: 2)."""
    from pathlib import Path

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ssct_drjit.reference.status import unconverged
    from ssct_drjit.report.plots import budget_ratio_plot
    df = pd.read_parquet(Path(__file__).resolve().parents[1] / "reports" / "content" / "results.parquet")
    bad = unconverged(df)
    assert bad.any()
    frames = set(map(tuple, df[bad][["scene", "roughness"]].drop_duplicates().values))

    def drawn(rows, name):
        plt.close("all")
        budget_ratio_plot(rows, tmp_path / name)
        fig = plt.figure(plt.get_fignums()[-1])
        lines = [ln.get_ydata() for ax in fig.axes for ln in ax.lines if ln.get_label() == "median over scenes"]
        return lines, [t.get_text() for t in fig.texts]

    with_bad, said = drawn(df, "a")
    without, none = drawn(df[~df.set_index(["scene", "roughness"]).index.isin(frames)], "b")
    assert len(with_bad) == 3 and all(np.array_equal(a, b, equal_nan=True) for a, b in zip(with_bad, without))
    assert said == [f"{len(frames)} frames (scene, alpha) on a reference that missed its target left out"] and none == []
