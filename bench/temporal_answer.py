"""The seed's temporal claim at a glance: per scene (rows) and alpha (columns), SSCT's Gaussian /
MIP temporal-error ratio and which filter changes closer to the truth
(`report.temporal.filter_verdict`), over glossy and discontinuity pixels, from a path sweep's
rows (issue 27: the committed reports/temporal).

    python bench/temporal_answer.py [--report reports/temporal] [-o bench/results/temporal_answer.md]

A cell reads `0.84x G`: the Gaussian's temporal error is 0.84x MIP's and the Gaussian is closer
to the truth (G), MIP is (M), the two are equal (=, under 5% of the larger error above the floor)
or the difference is within the references' noise (~); `!` after it: a reference of the path did
not reach its target noise (counted apart).
"""
from __future__ import annotations

from pathlib import Path

from _common import ROOT, emit, parser

MARK = {"Gaussian": "G", "MIP": "M", "equal": "=", "within the noise": "~", "-": "-"}


def matrix(df, mask: str) -> str:
    from ssct_drjit.reference.status import base_verdict
    from ssct_drjit.report.temporal import ssct_filter_pairs
    pairs = {(p["scene"], p["roughness"]): p for p in ssct_filter_pairs(df, mask)}
    alphas = sorted({r for _, r in pairs if r == r})
    lines = [f"Over {mask} pixels:", "", "| scene | " + " | ".join(f"alpha {a:g}" for a in alphas) + " |",
             "|---|" + "---|" * len(alphas)]
    counts = {a: {} for a in alphas}
    for scene in sorted({s for s, _ in pairs}):
        cells = []
        for a in alphas:
            p = pairs.get((scene, a))
            if p is None or not (p["mip"] == p["mip"] and p["gauss"] == p["gauss"]):
                cells.append("-")
                continue
            v = "unconverged" if p.get("unconverged") else p["verdict"]
            counts[a][v] = counts[a].get(v, 0) + 1
            cells.append(f"{p['gauss'] / p['mip']:.2f}x {MARK[base_verdict(p['verdict'])]}"
                         + ("!" if p.get("unconverged") else ""))
        lines.append(f"| {scene} | " + " | ".join(cells) + " |")
    lines.append("| G / M / = / ~ | " + " | ".join(
        " / ".join(str(counts[a].get(k, 0)) for k in ("Gaussian", "MIP", "equal", "within the noise"))
        for a in alphas) + " |")
    if any(c.get("unconverged") for c in counts.values()):
        lines.append("| on an unconverged reference (!) | " + " | ".join(str(counts[a].get("unconverged", 0))
                                                                  for a in alphas) + " |")
    return "\n".join(lines)


def main(argv=None):
    import pandas as pd
    ap = parser(__doc__, output=None)
    ap.add_argument("--report", default=str(ROOT / "reports" / "temporal"))
    args = ap.parse_args(argv)
    df = pd.read_parquet(Path(args.report) / "results.parquet")
    text = ("SSCT's Gaussian / MIP temporal error per scene and alpha; G: the Gaussian changes closer to the "
            "truth, M: MIP, =: equal (under 5% of the larger error above the floor), ~: within the references' "
            "noise.\n\n" + matrix(df, "glossy") + "\n\n" + matrix(df, "discontinuity"))
    emit("temporal_answer", text, args.output, argv)


if __name__ == "__main__":
    main()
