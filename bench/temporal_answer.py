"""The seed's temporal claim at a glance: per scene (rows) and alpha (columns), SSCT's Gaussian /
MIP temporal-error ratio and which filter changes closer to the truth
(`report.temporal.filter_verdict`), over glossy and discontinuity pixels, from a path sweep's
rows (issue 27: the committed reports/temporal).

    python bench/temporal_answer.py [--report reports/temporal] [-o bench/results/temporal_answer.md]

A cell reads `0.84x G`: the Gaussian's temporal error is 0.84x MIP's and the Gaussian is closer
to the truth (G), MIP is (M), the two are equal (=, under 5% of the larger error above the floor)
or the difference is within the references' noise (~).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from sweep_tables import emit  # noqa: E402

MARK = {"Gaussian": "G", "MIP": "M", "equal": "=", "within the noise": "~", "-": "-"}


def matrix(df, mask: str) -> str:
    from ssct_drjit.report.temporal import filter_verdict
    d = df[(df.metric == "temporal-relmse") & (df["mask"] == mask) & (df.method == "ssct")]
    alphas = sorted(d.roughness.dropna().unique())
    lines = [f"Over {mask} pixels:", "", "| scene | " + " | ".join(f"alpha {a:g}" for a in alphas) + " |",
             "|---|" + "---|" * len(alphas)]
    counts = {a: {} for a in alphas}
    for scene, g in d.groupby("scene"):
        cells = []
        for a in alphas:
            x = g[g.roughness == a].set_index("filter")
            if not {"mip", "gaussian"} <= set(x.index):
                cells.append("-")
                continue
            m, gs = x.loc["mip"], x.loc["gaussian"]
            second = "value_second_ref" in x
            v = filter_verdict(m.value, gs.value, max(m.noise_floor, gs.noise_floor),
                               m.value_second_ref if second else float("nan"),
                               gs.value_second_ref if second else float("nan"))
            counts[a][v] = counts[a].get(v, 0) + 1
            cells.append(f"{gs.value / m.value:.2f}x {MARK[v]}")
        lines.append(f"| {scene} | " + " | ".join(cells) + " |")
    lines.append("| G / M / = / ~ | " + " | ".join(
        " / ".join(str(counts[a].get(k, 0)) for k in ("Gaussian", "MIP", "equal", "within the noise"))
        for a in alphas) + " |")
    return "\n".join(lines)


def main(argv=None):
    import pandas as pd
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--report", default=str(ROOT / "reports" / "temporal"))
    ap.add_argument("-o", "--output", default=None)
    args = ap.parse_args(argv)
    df = pd.read_parquet(Path(args.report) / "results.parquet")
    text = ("SSCT's Gaussian / MIP temporal error per scene and alpha; G: the Gaussian changes closer to the "
            "truth, M: MIP, =: equal (under 5% of the larger error above the floor), ~: within the references' "
            "noise.\n\n" + matrix(df, "glossy") + "\n\n" + matrix(df, "discontinuity"))
    emit("temporal_answer", text, args.output, argv)


if __name__ == "__main__":
    main()
